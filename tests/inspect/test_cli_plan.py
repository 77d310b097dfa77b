"""``iiir plan`` end to end: the documented JSON, exit statuses, bad input."""

import json

import numpy as np
import pytest
from cli_helpers import run

from iiir.inspect.calibration import Calibration, calibrate
from iiir.parts.library import PARTS_DIR
from iiir.twin.calibration import CalibrationTwin


def plan_cli(part, scan, cal, *extra):
    """Exit status of ``iiir plan`` of PART (None: ``--model FILE`` is in EXTRA)."""
    argv = ["plan", "--scan", str(scan), "--calibration", str(cal), *map(str, extra)]
    return run(argv if part is None else [*argv, "--part", part])


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("plan")
    p, q, _ = CalibrationTwin().simulate(100, seed=0)
    cal = d / "cal.json"
    calibrate(p, q, "weighted", n_boot=0).save(cal)
    scan = d / "plate.ply"
    assert run(["scan", "plate", "--seed", "2", "--out", str(scan)]) == 0
    box = d / "box.ply"
    assert run(["scan", "box", "--seed", "2", "--out", str(box)]) == 0
    return d, cal, scan, box


def test_plan_writes_the_documented_json(setup, capsys):
    d, cal, scan, _ = setup
    out = d / "plan.json"
    capsys.readouterr()
    code = plan_cli("plate", scan, cal, "--x-range", "-300,300", "--dt", "0.5", "--out", out)
    plan = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == plan
    assert code == 0 and plan["status"] == "ok"
    for key in (
        "target_in_robot",
        "normal_in_robot",
        "camera_in_robot",
        "t1",
        "t2",
        "speed_mm_s",
        "direction",
        "poses",
        "robot_window",
    ):
        assert key in plan
    # Eqs. (9)-(11) on the plan's own numbers
    cx = plan["camera_in_robot"][0]
    assert plan["t1"] == pytest.approx((-300.0 - cx) / 33.8)
    assert plan["t2"] == pytest.approx((300.0 - cx) / 33.8)
    np.testing.assert_allclose(
        plan["camera_in_robot"],
        np.array(plan["target_in_robot"]) + 250.0 * np.array(plan["normal_in_robot"]),  # Eq. (8)
    )
    first, last = plan["poses"][0], plan["poses"][-1]
    assert first["t"] == pytest.approx(plan["t1"]) and last["t"] <= plan["t2"] + 1e-9
    assert np.array(first["camera2robot"])[0, 3] == pytest.approx(-300.0)
    assert plan["robot_window"]["status"] == "ok"
    assert plan["speed_mm_s"] == 33.8 and plan["direction"] == [1.0, 0.0, 0.0]


def test_plan_of_a_symmetric_part_is_one_answer(setup, tmp_path):
    """The box's turns are its own symmetries: the plan goes ahead with the canonical pose."""
    d, cal, _, box = setup
    out = tmp_path / "plan.json"
    assert plan_cli("box", box, cal, "--out", out) == 0
    plan = json.loads(out.read_text())
    assert plan["status"] == "ok" and len(plan["registration"]["symmetries"]["turns"]) == 3


def test_plan_the_robot_cannot_follow_exits_1(setup, tmp_path):
    d, cal, scan, _ = setup
    far = Calibration.load(cal)
    T = far.scanner2robot.copy()
    T[1, 3] += 5000.0  # the belt 5 m to the side of the robot
    far_path = tmp_path / "far.json"
    Calibration(far.method, T, far.n, far.residuals_mm).save(far_path)
    out = tmp_path / "plan.json"
    assert plan_cli("plate", scan, far_path, "--out", out) == 1
    plan = json.loads(out.read_text())
    assert plan["status"] == "unreachable" and plan["robot_window"]["status"] == "empty"


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--x-range", "300,-300"], "x-range"),
        (["--x-range", "1,2,3"], "x-range"),
        (["--speed", "-5"], "speed"),
        (["--direction", "0,0,0"], "direction"),
        (["--dt", "0"], "dt"),
        (["--part", "plate", "--model", "x.ply"], "exactly one"),
    ],
)
def test_plan_bad_input_exits_2(setup, tmp_path, capsys, extra, message):
    d, cal, scan, _ = setup
    part = None if "--part" in extra else "plate"
    capsys.readouterr()
    assert plan_cli(part, scan, cal, "--out", tmp_path / "p.json", *extra) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "p.json").exists()


def test_plan_model_without_spec_and_missing_files(setup, tmp_path, capsys):
    d, cal, scan, _ = setup
    mesh = tmp_path / "m.ply"
    mesh.write_bytes((PARTS_DIR / "plate" / "plate.ply").read_bytes())
    assert plan_cli(None, scan, cal, "--model", mesh) == 2
    assert "part.json" in capsys.readouterr().err
    assert plan_cli("plate", tmp_path / "none.ply", cal) == 2
    assert plan_cli("plate", scan, tmp_path / "none.json") == 2


def test_a_plan_with_no_window_is_no_inspection(setup, capsys):
    """A working range the part never enters: no window, no poses, exit 1, and why."""
    d, cal, scan, _ = setup
    out = d / "no_window.json"
    capsys.readouterr()
    code = plan_cli("plate", scan, cal, "--x-range", "-5000,-4000", "--out", out)
    plan = json.loads(out.read_text())
    assert code == 1 and plan["status"] == "no_window"
    assert "working range" in plan["reason"] and plan["t1"] is None and not plan["poses"]
