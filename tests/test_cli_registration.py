"""End-to-end tests of ``iiir parts``, ``iiir scan`` and ``iiir register``."""

import json
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import run

from iiir.parts import load_part
from iiir.registration import Model, pose_errors


def test_parts_lists_the_library(capsys):
    assert run(["parts"]) == 0
    out = capsys.readouterr().out
    assert "plate" in out and "box" in out
    assert run(["parts", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= {"plate", "box"}


@pytest.fixture(scope="module")
def plate_scan(tmp_path_factory):
    path = tmp_path_factory.mktemp("scan") / "plate.ply"
    assert run(["scan", "plate", "--seed", "7", "--x", "10", "--y", "-5", "--out", str(path)]) == 0
    return path


def test_scan_writes_points_and_truth(plate_scan):
    truth = json.loads(plate_scan.with_name("plate.truth.json").read_text())
    assert truth["part"] == "plate" and np.array(truth["model2scanner"]).shape == (4, 4)
    assert truth["placement"]["x_mm"] == 10.0 and truth["placement"]["y_mm"] == -5.0


def test_register_ok_exits_0_and_writes_the_documented_json(plate_scan, tmp_path, capsys):
    capsys.readouterr()
    out = tmp_path / "reg.json"
    assert run(["register", "plate", str(plate_scan), "--seed", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == result
    for key in ("status", "model2scanner", "fitness", "inlier_rmse_mm", "candidates"):
        assert key in result
    assert result["status"] == "ok"
    truth = json.loads(plate_scan.with_name("plate.truth.json").read_text())
    model = Model.from_part(load_part("plate"))
    e = pose_errors(np.array(result["model2scanner"]), np.array(truth["model2scanner"]), model)
    assert e["rotation_deg"] < 0.6 and e["translation_mm"] < 0.6


def test_register_the_wrong_part_exits_1_with_json(plate_scan, tmp_path):
    out = tmp_path / "reg.json"
    assert run(["register", "housing", str(plate_scan), "--out", str(out)]) == 1
    assert json.loads(out.read_text())["status"] == "failed"


def _errors_against_truth(result_path, scan_path):
    result = json.loads(result_path.read_text())
    truth = json.loads(scan_path.with_name(scan_path.stem + ".truth.json").read_text())
    model = Model.from_part(load_part("plate"))
    e = pose_errors(np.array(result["model2scanner"]), np.array(truth["model2scanner"]), model)
    return result["status"], e


@pytest.mark.parametrize("method", ["prior", "fast"])
def test_register_a_mesh_file_as_model(plate_scan, tmp_path, method):
    from iiir.parts import PARTS_DIR

    out = tmp_path / "reg.json"
    mesh = PARTS_DIR / "plate" / "plate.ply"
    assert run(["register", str(mesh), str(plate_scan), "--method", method, "--out", str(out)]) == 0
    status, e = _errors_against_truth(out, plate_scan)
    assert status == "ok" and e["rotation_deg"] < 0.6 and e["translation_mm"] < 0.6


@pytest.mark.parametrize("method", ["prior", "fast"])
def test_register_a_point_cloud_without_normals_as_model(plate_scan, tmp_path, method):
    """A bare XYZ model (no mesh, no normals): normals are estimated and the pose comes back."""
    xyz = tmp_path / "plate_model.xyz"
    np.savetxt(xyz, Model.from_part(load_part("plate")).points, fmt="%.4f")
    out = tmp_path / "reg.json"
    assert run(["register", str(xyz), str(plate_scan), "--method", method, "--out", str(out)]) == 0
    status, e = _errors_against_truth(out, plate_scan)
    assert status == "ok" and e["rotation_deg"] < 0.8 and e["translation_mm"] < 0.8


@pytest.mark.parametrize(
    "model, scan_text, suffix, extra, message",
    [
        ("plate", None, ".ply", [], "not found"),
        ("plate", "1 2 3\n", ".txt", [], "unknown extension"),
        ("plate", "", ".xyz", [], "no points"),
        ("plate", "1 2 3\nnan 1 1\n", ".xyz", [], "NaN"),
        ("nosuchpart", "1 2 3\n", ".xyz", [], "unknown part"),
        ("plate", "1 2 3\n", ".xyz", ["--voxel", "-1"], "voxel"),
        ("plate", "1 2 3\n", ".xyz", ["--viewpoint", "1,2"], "viewpoint"),
    ],
)
def test_register_bad_input_exits_2(tmp_path, capsys, model, scan_text, suffix, extra, message):
    scan = tmp_path / f"scan{suffix}"
    if scan_text is not None:
        scan.write_text(scan_text)
    out = tmp_path / "reg.json"
    assert run(["register", model, str(scan), "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
    assert not out.exists()


def test_scan_bad_input_exits_2(tmp_path, capsys):
    assert run(["scan", "plate", "--out", str(tmp_path / "s.txt")]) == 2
    assert run(["scan", "nosuch", "--out", str(tmp_path / "s.ply")]) == 2
    err = capsys.readouterr().err
    assert "unknown part" in err and "Traceback" not in err


def test_console_script_help():
    for cmd in ("parts", "scan", "register"):
        proc = subprocess.run(
            [sys.executable, "-m", "iiir.cli", cmd, "--help"], capture_output=True, text=True
        )
        assert proc.returncode == 0 and "usage" in proc.stdout


def test_register_a_two_point_model_exits_2(plate_scan, tmp_path, capsys):
    xyz = tmp_path / "tiny.xyz"
    xyz.write_text("0 0 0\n1 0 0\n")
    capsys.readouterr()
    assert run(["register", str(xyz), str(plate_scan)]) == 2
    err = capsys.readouterr().err
    assert "needs a surface" in err and err.count("\n") == 1
