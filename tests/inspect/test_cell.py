"""The cell description: what a method may know, read and checked; plans in other cells."""

import json

import numpy as np
import pytest
from cli_helpers import run
from scipy.spatial.transform import Rotation

from iiir.frames import invert_transform, make_transform
from iiir.inspect.cell import Belt, Cell
from iiir.twin.cell import twin_cell
from iiir.twin.scanner import ScannerModel, twin_belt2scanner

#: A cell laid out unlike the twin's: the belt along +Y in front of the robot, the scanner
#: above its entrance, turned to match.
OTHER = {
    "name": "belt along +Y",
    "scanner2robot": make_transform(
        Rotation.from_euler("ZYX", [92.0, -0.8, 181.2], degrees=True), [700.0, -800.0, 1000.0]
    ).tolist(),
    "belt": {
        "point_in_robot": [700.0, -800.0, 0.0],
        "normal_in_robot": [0.0, 0.0, 1.0],
        "direction_in_robot": [0.0, 1.0, 0.0],
        "speed_mm_s": 30.0,
    },
    "robot": "abb_irb2400",
}


def test_the_twin_cell_knows_its_calibration_not_the_truth():
    """The twin's cell description is the commissioned one: its belt frame is within the
    commissioning's errors (about a millimetre, a tenth of a degree) of the true one, not
    equal to it."""
    cell = twin_cell()
    truth = twin_belt2scanner(ScannerModel())
    diff = invert_transform(truth) @ cell.belt2scanner()
    shift = np.linalg.norm(diff[:3, 3])
    assert 0.0 < shift < 3.0
    assert np.degrees(Rotation.from_matrix(diff[:3, :3]).magnitude()) < 0.5


def test_cell_round_trip(tmp_path):
    cell = twin_cell()
    path = cell.save(tmp_path / "cell.json")
    back = Cell.load(path)
    np.testing.assert_allclose(back.scanner2robot, cell.scanner2robot)
    np.testing.assert_allclose(back.belt2scanner(), cell.belt2scanner())
    np.testing.assert_allclose(back.noise_mm, cell.noise_mm)
    assert back.robot == cell.robot and back.working_range_x_mm == cell.working_range_x_mm


def test_the_belt_frame_follows_the_description():
    belt = Belt.from_dict(OTHER["belt"])
    B = belt.belt2robot(2.0)
    np.testing.assert_allclose(B[:3, 0], [0, 1, 0], atol=1e-12)  # X along the belt
    np.testing.assert_allclose(B[:3, 2], [0, 0, 1], atol=1e-12)  # Z up
    np.testing.assert_allclose(B[:3, 3], [700.0, -800.0 + 60.0, 0.0])  # carried V t


def test_a_calibration_file_may_stand_for_scanner2robot(tmp_path):
    from iiir.inspect.calibration import calibrate
    from iiir.twin.calibration import CalibrationTwin

    p, q, _ = CalibrationTwin().simulate(100, seed=3)
    calibrate(p, q, "rigid", n_boot=0).save(tmp_path / "cal.json")
    d = {k: v for k, v in OTHER.items() if k != "scanner2robot"}
    (tmp_path / "cell.json").write_text(json.dumps({**d, "calibration": "cal.json"}))
    cell = Cell.load(tmp_path / "cell.json")
    assert cell.scanner2robot.shape == (4, 4)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"scanner": {"noise": 1.0}}, "unknown field scanner.noise"),
        ({"belt": {**OTHER["belt"], "speed_mm_s": 0}}, "speed_mm_s"),
        ({"belt": {"point_in_robot": [0, 0, 0]}}, "missing field"),
        ({"belt": {**OTHER["belt"], "normal_in_robot": [0, 0, 0]}}, "must not be zero"),
        ({"scanner": {"noise_mm": -1}}, "noise_mm"),
        ({"scanner": {"viewpoints_in_scanner": [[0, 0]]}}, "viewpoints_in_scanner"),
        ({"working_range_x_mm": [3, 1]}, "working_range_x_mm"),
        ({"calibration": "x.json"}, "exactly one"),
    ],
)
def test_a_bad_cell_names_its_field(change, message):
    with pytest.raises(ValueError, match=message):
        Cell.from_dict({**OTHER, **change})
    with pytest.raises(ValueError, match="JSON object"):
        Cell.from_dict([1, 2, 3])


def test_plan_in_another_cell_with_another_belt_direction(tmp_path):
    """Scan and plan in a cell whose belt runs along +Y: the belt prior uses the cell's belt,
    and the poses move along it at its speed."""
    cell = tmp_path / "cell.json"
    cell.write_text(json.dumps(OTHER))
    scan = tmp_path / "plate.ply"
    assert run(["scan", "plate", "--cell", str(cell), "--seed", "3", "--out", str(scan)]) == 0
    out = tmp_path / "plan.json"
    argv = ["plan", "--part", "plate", "--scan", str(scan), "--cell", str(cell), "--dt", "1"]
    assert run([*argv, "--out", str(out)]) == 0
    plan = json.loads(out.read_text())
    assert plan["status"] == "ok" and plan["registration"]["method"] == "prior"
    assert plan["direction"] == [0.0, 1.0, 0.0] and plan["speed_mm_s"] == 30.0
    p0, p1 = (np.array(plan["poses"][k]["camera2robot"]) for k in (0, 1))
    dt = plan["poses"][1]["t"] - plan["poses"][0]["t"]
    np.testing.assert_allclose(p1[:3, 3] - p0[:3, 3], [0.0, 30.0 * dt, 0.0], atol=1e-9)
    # the carried target lies where the twin put the plate's target
    truth = json.loads(scan.with_name("plate.truth.json").read_text())
    from iiir.parts.library import load_part
    from iiir.registration import carry_target

    s2r = np.array(OTHER["scanner2robot"])
    true_target = carry_target(
        s2r @ np.array(truth["model2scanner"]), load_part("plate").target_in_model
    )
    assert np.linalg.norm(np.array(plan["target_in_robot"]) - true_target) < 1.0


def test_plan_with_a_calibration_alone_registers_without_a_belt(tmp_path):
    """No cell: the belt's plane is unknown, so the registration is the general one; the belt's
    motion comes from the options."""
    from iiir.inspect.calibration import Calibration

    cell = tmp_path / "cell.json"
    cell.write_text(json.dumps(OTHER))
    scan = tmp_path / "plate.ply"
    assert run(["scan", "plate", "--cell", str(cell), "--seed", "4", "--out", str(scan)]) == 0
    cal = tmp_path / "cal.json"
    Calibration("rigid", np.array(OTHER["scanner2robot"]), 100, {}).save(cal)
    out = tmp_path / "plan.json"
    argv = ["plan", "--part", "plate", "--scan", str(scan), "--calibration", str(cal)]
    assert (
        run([*argv, "--direction", "0,1,0", "--speed", "30", "--dt", "1", "--out", str(out)]) == 0
    )
    plan = json.loads(out.read_text())
    assert plan["registration"]["method"] == "general" and plan["status"] == "ok"
