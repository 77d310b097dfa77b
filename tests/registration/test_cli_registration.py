"""End-to-end tests of ``iiir parts``, ``iiir scan`` and ``iiir register``."""

import json
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import run

from iiir.parts.library import load_part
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


@pytest.fixture(scope="module")
def cell_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cell") / "cell.json"
    assert run(["cell", "--twin", "--out", str(path)]) == 0
    return path


def test_scan_writes_points_and_truth(plate_scan):
    truth = json.loads(plate_scan.with_name("plate.truth.json").read_text())
    assert truth["part"] == "plate" and np.array(truth["model2scanner"]).shape == (4, 4)
    assert truth["placement"]["x_mm"] == 10.0 and truth["placement"]["y_mm"] == -5.0


@pytest.mark.parametrize("with_cell", [True, False])
def test_register_ok_exits_0_and_writes_the_documented_json(
    plate_scan, cell_file, tmp_path, capsys, with_cell
):
    """With the cell, the belt prior; without, the general method: both ok and right."""
    capsys.readouterr()
    out = tmp_path / "reg.json"
    cell = ["--cell", str(cell_file)] if with_cell else []
    assert run(["register", "plate", str(plate_scan), "--seed", "1", "--out", str(out), *cell]) == 0
    result = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == result
    for key in (
        "status",
        "model2scanner",
        "fitness",
        "inlier_rmse_mm",
        "candidates",
        "symmetries",
        "warnings",
    ):
        assert key in result
    assert result["status"] == "ok"
    assert result["method"] == ("prior" if with_cell else "general")
    truth = json.loads(plate_scan.with_name("plate.truth.json").read_text())
    model = Model.from_part(load_part("plate"))
    e = pose_errors(np.array(result["model2scanner"]), np.array(truth["model2scanner"]), model)
    assert e.rotation_deg < 0.6 and e.translation_mm < 0.6


def test_register_an_organized_cloud_leaves_its_nan_pixels_out(plate_scan, tmp_path):
    """The plate's scan written as an organized cloud, with every third row a pixel without a
    return (NaN throughout): registered as the scan itself is, the NaN rows counted."""
    import open3d as o3d

    pts = np.asarray(o3d.io.read_point_cloud(str(plate_scan)).points)
    rows = np.insert(pts, np.arange(0, len(pts), 3), np.nan, axis=0)
    organized = tmp_path / "organized.pcd"
    o3d.io.write_point_cloud(
        str(organized), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rows))
    )
    results = []
    for path in (plate_scan, organized):
        out = tmp_path / f"{path.stem}.json"
        assert run(["register", "plate", str(path), "--seed", "1", "--out", str(out)]) == 0
        results.append(json.loads(out.read_text()))
    assert results[1]["scan"]["points_nan"] == len(rows) - len(pts) > 0
    assert results[0]["scan"]["points_nan"] == 0
    assert results[1]["scan"]["points_given"] == len(pts)
    # the PCD holds single precision: the pose agrees to far below the noise, not to the bit
    np.testing.assert_allclose(results[1]["model2scanner"], results[0]["model2scanner"], atol=1e-3)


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


@pytest.mark.parametrize("method", ["prior", "fast", "general"])
def test_register_a_mesh_file_as_model(plate_scan, cell_file, tmp_path, method):
    from iiir.parts.library import PARTS_DIR

    out = tmp_path / "reg.json"
    mesh = PARTS_DIR / "plate" / "plate.ply"
    argv = ["register", str(mesh), str(plate_scan), "--method", method, "--out", str(out)]
    assert run([*argv, "--cell", str(cell_file)]) == 0
    status, e = _errors_against_truth(out, plate_scan)
    assert status == "ok" and e.rotation_deg < 0.6 and e.translation_mm < 0.6


@pytest.mark.parametrize("method", ["prior", "fast", "general"])
def test_register_a_point_cloud_without_normals_as_model(plate_scan, cell_file, tmp_path, method):
    """A bare XYZ model (no mesh, no normals): normals are estimated and the pose comes back."""
    xyz = tmp_path / "plate_model.xyz"
    np.savetxt(xyz, Model.from_part(load_part("plate")).points, fmt="%.4f")
    out = tmp_path / "reg.json"
    argv = ["register", str(xyz), str(plate_scan), "--method", method, "--out", str(out)]
    assert run([*argv, "--cell", str(cell_file)]) == 0
    status, e = _errors_against_truth(out, plate_scan)
    assert status == "ok" and e.rotation_deg < 0.8 and e.translation_mm < 0.8


@pytest.mark.parametrize(
    "model, scan_text, suffix, extra, message",
    [
        ("plate", None, ".ply", [], "not found"),
        ("plate", "1 2 3\n", ".txt", [], "unknown extension"),
        ("plate", "", ".xyz", [], "no points"),
        ("plate", "1 2 3\nnan 1 1\n", ".xyz", [], "NaN"),
        ("nosuchpart", "1 2 3\n", ".xyz", [], "unknown part"),
        ("plate", "1 2 3\n", ".xyz", ["--voxel", "-1"], "voxel"),
        ("plate", "1 2 3\n", ".xyz", ["--viewpoint", "1,2"], "--viewpoint"),
        ("plate", "1 2 3\n", ".xyz", ["--method", "prior"], "belt"),
        ("plate", "0 0 0.5\n0.01 0 0.5\n" * 10, ".xyz", [], "same units"),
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


def test_scan_outside_the_field_of_view_exits_2(tmp_path, capsys):
    out = tmp_path / "s.ply"
    assert run(["scan", "plate", "--x", "1e9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "outside the scanner's field of view" in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize(
    "viewpoint",
    ["1e308,1e308,1e308", "a,b,c", "nan,0,0", "0,0,nan;1,2,3", ";", "1,2,3,4"],
)
def test_register_viewpoint_garbage_names_the_option(plate_scan, tmp_path, capsys, viewpoint):
    capsys.readouterr()
    assert run(["register", "plate", str(plate_scan), "--viewpoint", viewpoint]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--viewpoint" in err and "Traceback" not in err


@pytest.mark.parametrize("text", ["[1, 2, 3]", "42", '"a string"', '{"model2scanner": "x"}'])
def test_registration_never_reads_the_truth_beside_a_scan(plate_scan, tmp_path, capsys, text):
    """``iiir register`` is a method: the twin's truth file beside a scan is not its input.
    Whatever lies there, the answer is the one without it; the twin's own reader refuses a
    malformed truth file in one line."""
    from iiir.twin.scanner import TwinScan

    scan = tmp_path / "s.ply"
    scan.write_bytes(plate_scan.read_bytes())
    capsys.readouterr()
    assert run(["register", "plate", str(scan)]) == 0
    alone = json.loads(capsys.readouterr().out)
    (tmp_path / "s.truth.json").write_text(text)
    assert run(["register", "plate", str(scan)]) == 0
    beside = json.loads(capsys.readouterr().out)
    assert beside["model2scanner"] == alone["model2scanner"]
    with pytest.raises(ValueError, match="truth file"):
        TwinScan.load(scan)


def test_open3d_warnings_go_into_the_json_not_stderr(tmp_path, capfd):
    """The paper's RANSAC warns of too few correspondences on this depth scan."""
    scan = tmp_path / "box.ply"
    assert run(["scan", "box", "--scanner", "depth", "--seed", "1", "--out", str(scan)]) == 0
    capfd.readouterr()
    code = run(["register", "box", str(scan), "--method", "paper"])
    out, err = capfd.readouterr()
    assert code in (0, 1) and err == ""
    result = json.loads(out)
    assert any("Open3D WARNING" in w for w in result["warnings"])


def test_register_a_depth_camera_scan(tmp_path):
    """Another scanner model, in its own camera frame, no cell: the general method."""
    scan = tmp_path / "bracket.ply"
    assert run(["scan", "bracket", "--scanner", "depth", "--seed", "3", "--out", str(scan)]) == 0
    out = tmp_path / "reg.json"
    assert run(["register", "bracket", str(scan), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    truth = json.loads(scan.with_name("bracket.truth.json").read_text())
    model = Model.from_part(load_part("bracket"))
    e = pose_errors(np.array(result["model2scanner"]), np.array(truth["model2scanner"]), model)
    assert result["method"] == "general" and e.rotation_deg < 1.0 and e.translation_mm < 2.0


def test_cell_twin_and_a_bad_cell(tmp_path, capsys):
    good = tmp_path / "cell.json"
    assert run(["cell", "--twin", "--out", str(good)]) == 0
    data = json.loads(good.read_text())
    assert {"scanner2robot", "belt", "scanner", "robot"} <= set(data)
    assert run(["cell", str(good)]) == 0
    for change, message in (
        ({"belt_speed": 3}, "unknown field belt_speed"),
        ({"belt": {**data["belt"], "speed_mm_s": -1}}, "speed_mm_s"),
        ({"belt": {**data["belt"], "direction_in_robot": [0, 0, 1]}}, "direction_in_robot"),
        ({"scanner2robot": [[1, 0], [0, 1]]}, "scanner2robot"),
    ):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**data, **change}))
        capsys.readouterr()
        assert run(["cell", str(bad)]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1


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
