"""Kwon's pick cell: the SCARA, the paper's centre, teaching, tracking and the intercept
against the twin's truth; the pipelines behind the link; the pick command."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from twin_refs import twin_references

from iiir.cli import main
from iiir.kinematics.scara import Scara
from iiir.pick import kwon
from iiir.twin.pickcell import (
    BELT_Z,
    PickErrors,
    PickTwin,
    pick_once,
    run_pick,
    truth_pick_cell,
)

# --------------------------------------------------------------------------- the SCARA


def test_scara_ik_inverts_the_pytorch_kinematics_chain():
    robot = Scara()
    assert abs(robot.l1 - 100) < 1e-3 and abs(robot.l2 - 150) < 1e-3
    rng = np.random.default_rng(0)
    for _ in range(20):
        r, a = rng.uniform(120, 245), rng.uniform(-1.5, 1.5)  # inside the elbow's range
        xyz = np.array([r * np.cos(a), r * np.sin(a), rng.uniform(-140, -5)])
        roll = rng.uniform(-1, 1)
        q = robot.ik(xyz, roll)
        got = robot.fk(q)[0]
        np.testing.assert_allclose(got[:3], xyz, atol=1e-3)
        assert abs((got[3] - roll + np.pi) % (2 * np.pi) - np.pi) < 1e-6
    with pytest.raises(ValueError, match="out of the SCARA's reach"):
        robot.ik([300.0, 0.0, -10.0])
    with pytest.raises(ValueError, match="joints' ranges"):
        robot.ik([100.0, 0.0, 20.0])  # above the quill's travel


def test_scara_move_times_are_trapezoids():
    robot = Scara()
    q0 = robot.ik([0.0, 200.0, -50.0])
    # the Z joint alone: a long stroke reaches its speed (trapezoid), a short one does not
    q1 = q0.copy()
    q1[2] -= 90.0
    v, a = robot.max_velocity[2] * 0.5, robot.max_acceleration[2]
    assert robot.move(q0, q1, 50).duration == pytest.approx(90.0 / v + v / a)
    q1 = q0.copy()
    q1[2] -= 5.0
    assert robot.move(q0, q1, 50).duration == pytest.approx(2 * np.sqrt(5.0 / a))
    m = robot.move(q0, robot.ik([-80.0, 190.0, -100.0]), 80)
    np.testing.assert_allclose(m.at(0.0), m.q0)
    np.testing.assert_allclose(m.at(m.duration), m.q1)
    with pytest.raises(ValueError, match="1 to 100"):
        robot.move(q0, q0, 0)


# --------------------------------------------------------------------------- images


def test_paper_centre_of_known_shapes():
    mask = np.zeros((100, 120), np.uint8)
    mask[20:61, 30:91] = 1  # a rectangle: rows 20-60, columns 30-90
    np.testing.assert_allclose(kwon.paper_centre(mask), [60.0, 40.0])
    disc = np.zeros((200, 200), np.uint8)
    cv2.circle(disc, (83, 117), 40, 1, -1)
    np.testing.assert_allclose(kwon.paper_centre(disc), [83, 117], atol=1e-9)
    with pytest.raises(ValueError, match="no object"):
        kwon.paper_centre(np.zeros((10, 10)))


def test_lattice_matching_undoes_any_order():
    rng = np.random.default_rng(1)
    robot = np.array([[x, y] for y in (0.0, 30.0, 60.0, 90.0) for x in (0.0, 40.0, 80.0, 120.0)])
    pixels = np.column_stack([100 + 2.5 * robot[:, 0], 400 - 2.5 * robot[:, 1]])
    shuffled = pixels[rng.permutation(16)]
    np.testing.assert_allclose(kwon.match_lattice(shuffled, robot, ((1, 0), (0, -1))), pixels)


# --------------------------------------------------------------------------- against the truth


def test_improved_measurement_and_tracking_recover_the_truth():
    """No error sources: the top face's centre at its own height and the part's height are
    the twin's to a tenth of a mm; with every source, the speed fitted through the exposure
    stamps is the belt's within the fluctuation the twin adds."""
    twin = PickTwin(30.0, 3, PickErrors.none(), height=45.0)
    real = truth_pick_cell()  # against the truth: the belt's real height, the real clock
    cal = kwon.teach_improved(real, twin.teaching(kwon.TEACHING["improved"]))
    for k, frame in enumerate(twin.frames()):
        if k % 7 or kwon.touches_border(kwon.part_mask(frame.top)):
            continue
        xy, h = kwon.measure_improved(cal, frame, BELT_Z, 30.0)
        truth = twin._truth.centre(frame.exposed_at - real.camera_clock_offset_s)
        assert np.linalg.norm(xy - truth[:2]) < 0.1
        assert abs(h - 45.0) < 0.1


def test_paper_reach_time_error_explains_its_pick_error():
    """The paper's intercept assumes the robot reaches the point in distance / speed; the
    twin's robot takes its joints' trapezoids. With no error sources, the pick lands short by
    the belt speed times the difference, give or take the centre's own error."""
    twin = PickTwin(30.0, 0, PickErrors.none(), height=8.0)  # low: little parallax
    _, plan = pick_once(twin, "paper")
    out = twin.outcome()
    cmd = twin._truth.command
    predicted = kwon._reach_paper(twin.cell(), plan.target, plan.command.speed_percent)
    actual = cmd["arrive"] - plan.command.sent_at
    frame_age = 0.002  # with the sources off, a frame still takes the twin's least transfer
    lag = actual - predicted + frame_age
    assert lag > 0.05  # the joints' trapezoids take longer than distance / Cartesian speed
    assert out["x_error_mm"] == pytest.approx(-30.0 * lag, abs=1.0)


def test_improved_pick_on_the_twin_is_within_its_goals():
    _, s = run_pick(30.0, 4, "improved", seed=2)
    assert s["picked"] == 4
    assert s["xy_error_mm"]["mean"] < 0.5 and s["z_error_mm"]["mean"] < 1.0


def test_same_seed_same_rows():
    a = run_pick(20.0, 2, "paper", seed=4)
    b = run_pick(20.0, 2, "paper", seed=4)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    # another seed, other trials (rows that ignored their seed would pass the above)
    c = run_pick(20.0, 2, "paper", seed=5)
    assert c[1]["xy_error_mm"] != a[1]["xy_error_mm"]


# --------------------------------------------------------------------------- the boundary


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_a_pipeline_holds_messages_only(method):
    """A pipeline is taught from the cell's description and teaching data, then sees the
    frames one by one; neither it nor its calibration reaches any object of the twin."""
    twin = PickTwin(30.0, 1)
    teach, pipeline = kwon.PIPELINES[method]
    cal = teach(twin.cell(), twin.teaching(kwon.TEACHING[method]))
    picker = pipeline(twin.cell(), cal)
    command = next(c for f in twin.frames() if (c := picker.on_frame(f)) is not None)
    assert np.all(np.isfinite(command.target)) and command is picker.plan.command
    assert twin_references(picker) == [] and twin_references(cal) == []
    assert twin_references(twin.cell()) == []


def test_the_reference_check_finds_a_twin_object():
    """The check above is not blind: a pipeline handed the twin is caught."""
    twin = PickTwin(30.0, 1)
    picker = kwon.PaperPick(twin.cell(), None)
    picker.cal = twin  # a deliberate leak
    assert twin_references(picker) == [".cal"]


# --------------------------------------------------------------------------- the command


def test_pick_command_writes_trials_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    argv = [
        "pick",
        "--speed",
        "20",
        "--trials",
        "2",
        "--method",
        "improved",
        "--seed",
        "1",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    # the improved pipeline's XY error is a fraction of the cup's half radius (5.5 mm): both picks
    assert summary["trials"] == 2 and summary["picked"] == 2
    assert summary["xy_error_mm"]["worst"] < 1.0
    for key in ("xy_error_mm", "z_error_mm"):
        assert set(summary[key]) == {"mean", "std", "worst"}
    lines = (out / "trials.csv").read_text().splitlines()
    assert lines[0].startswith("trial,height_mm,picked,xy_error_mm") and len(lines) == 3
    assert json.loads(capsys.readouterr().out) == summary
    for argv, message in (
        (["pick", "--speed", "0"], "--speed"),
        (["pick", "--trials", "0"], "--trials"),
        (["pick", "--method", "fast"], "invalid choice"),
    ):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own usage errors exit from the parser
            code = exc.code
        assert code == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
