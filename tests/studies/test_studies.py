"""The notebooks' studies give what their parts give when run by hand."""

import numpy as np
import pytest

from iiir.config import REPO_ROOT
from iiir.figures import calibration as fig_calibration
from iiir.figures import normal as fig_normal
from iiir.inspect.plan import PlanSettings, plan_inspection
from iiir.inspect.timing import box_window
from iiir.kinematics.robot import Robot
from iiir.parts.library import load_part
from iiir.studies import calibration as calibration_study
from iiir.studies import inspection as inspection_study
from iiir.studies import normal as normal_study
from iiir.studies import robot as robot_study
from iiir.studies import window as window_study
from iiir.twin.cell import twin_cell
from iiir.twin.scanner import scan_part


def test_window_trials_rows_are_the_box_and_robot_windows_of_each_placement():
    plate, cell = load_part("plate"), twin_cell()
    settings = PlanSettings(dt_s=0.5)
    speeds = [33.8, 67.6]
    rows, placed = window_study.window_trials(
        plate, cell, "abb_irb2400", settings, [500, 501], speeds, cell.working_range_x_mm
    )
    assert placed == 2 and rows.shape == (4, len(window_study.WINDOW_COLUMNS))
    np.testing.assert_array_equal(rows[:, 0], [33.8, 33.8, 67.6, 67.6])  # speed by speed
    # the second placement at the first speed, by hand
    plan = plan_inspection(
        plate, scan_part(plate, seed=501).points_in_scanner, cell, Robot("abb_irb2400"), settings
    )
    box = box_window(plan.target.camera2robot()[:3, 3], 33.8, cell.working_range_x_mm)
    np.testing.assert_allclose(rows[1, 1:4], [box.t1, box.t2, box.duration_s])
    # twice the speed, half the box window; the robot's window is never longer than its reach
    np.testing.assert_allclose(rows[2:, 3], rows[:2, 3] / 2, rtol=1e-9)
    assert np.all(rows[:, 6] > 0)


def test_inspection_runs_keep_seeds_and_methods_apart():
    plate = load_part("plate")
    runs = inspection_study.inspection_runs(plate, [3, 4], ("paper", "improved"), max_images=3)
    assert [len(runs[m]) for m in ("paper", "improved")] == [2, 2]
    assert all(r.method == m for m in runs for r in runs[m])
    again = inspection_study.inspection_runs(plate, [4], ("improved",), max_images=3)["improved"][0]
    np.testing.assert_array_equal(again.areas_mm2, runs["improved"][1].areas_mm2)


def test_window_medians_and_records_come_from_the_rows():
    rows = np.array(
        [
            [33.8, 1.0, 11.0, 10.0, 2.0, 42.0, 40.0],
            [33.8, 3.0, 15.0, 12.0, 4.0, 64.0, 60.0],
            [67.6, 0.5, 5.5, 5.0, 1.0, 21.0, 20.0],
        ]
    )
    table = window_study.window_medians(rows)
    assert table == [
        [33.8, 2.0, 13.0, 11.0, 3.0, 53.0, 50.0],
        [67.6, 0.5, 5.5, 5.0, 1.0, 21.0, 20.0],
    ]
    assert len(window_study.WINDOW_HEADER) == rows.shape[1]

    class W:  # a window's ends
        def __init__(self, t1, t2):
            self.t1, self.t2 = t1, t2

    class P:  # what window_records reads of a plan
        box, robot = W(9.64, 27.39), W(17.5, 58.0)

    rec = window_study.window_records(P(), rows, 33.8)
    assert [r.kind for r in rec] == ["input", "measured", "measured"]
    assert rec[1].reproduced == "9.64 / 27.39" and rec[1].improved == "17.50 / 58.00"
    assert rec[2].reproduced == 11.0 and rec[2].improved == 50.0


def test_window_figures_draw_what_they_are_given():
    from iiir.figures import robot as fig_robot
    from iiir.figures import window as fig_window

    rows = np.array(
        [[33.8, 1.0, 11.0, 10.0, 2.0, 42.0, 40.0], [67.6, 0.5, 5.5, 5.0, 1.0, 21.0, 20.0]]
    )
    fig = fig_window.box_vs_robot_windows(rows, 1)
    xy = [c.get_offsets() for c in fig.axes[0].collections]
    np.testing.assert_array_equal(xy[0], [[10.0, 40.0]])
    np.testing.assert_array_equal(xy[1], [[5.0, 20.0]])
    t = np.linspace(0, 1, 5)
    q = np.tile(np.radians([10, 20, 30, 40, 50, 60]), (5, 1))
    fig = fig_robot.joint_motion(t, q, np.ones((5, 6)), np.full(6, 2.0))
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), 10.0)
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), 0.5)


def test_follow_window_solves_every_pose_of_the_plan():
    plate, cell = load_part("plate"), twin_cell()
    robot = Robot("abb_irb2400")
    plan = plan_inspection(
        plate, scan_part(plate, seed=0).points_in_scanner, cell, robot, PlanSettings(dt_s=0.5)
    )
    tt, path, ik, vel = window_study.follow_window(robot, plan, 33.8, rate_hz=10.0)
    assert len(tt) == len(path) == len(ik.joints) == len(vel)
    np.testing.assert_allclose(np.diff(tt), 0.1)
    assert ik.success.all() and ik.position_error_mm.max() < 1e-3
    # the camera moves with the belt: 33.8 mm/s along the belt's measured direction
    steps = np.diff(path[:, :3, 3], axis=0)
    np.testing.assert_allclose(steps, np.tile(3.38 * plan.direction, (len(steps), 1)), atol=1e-9)


#: The numbered notebooks read as prose and calls: at most 60 code lines each.
THIN = tuple(f"{k:02d}" for k in range(1, 12))  # every numbered notebook


def test_thin_notebooks_stay_thin():
    import json

    root = REPO_ROOT / "notebooks"
    found = sorted(root.glob("[0-9][0-9]_*.ipynb"))
    assert [p.name[:2] for p in found] == list(THIN)
    for path in found:
        name = path.stem
        nb = json.loads(path.read_text())
        lines = [
            t
            for c in nb["cells"]
            if c["cell_type"] == "code"
            for t in (x.strip() for x in "".join(c["source"]).splitlines())
            if t and not t.startswith("#")
        ]
        assert len(lines) <= 60, (name, len(lines))


def test_normal_tables_from_known_rows():
    rows = [
        {"method": "model", "radius_mm": np.nan, "angle_deg": 0.3},
        {"method": "model", "radius_mm": np.nan, "angle_deg": 0.4},
        {"method": "lsa", "radius_mm": 20.0, "angle_deg": 3.0},
        {"method": "lsa", "radius_mm": 20.0, "angle_deg": 4.0},
        {"method": "weighted", "radius_mm": 20.0, "angle_deg": np.nan},  # a failed fit
        {"method": "weighted", "radius_mm": 20.0, "angle_deg": 2.0},
    ]
    table, model = normal_study.normal_by_radius(rows, [20.0])
    assert model == pytest.approx(np.sqrt((0.09 + 0.16) / 2))
    assert table == [[20.0, pytest.approx(np.sqrt(12.5)), pytest.approx(2.0)]]
    header, cam = normal_study.normal_to_camera(250.0, [1.0])
    assert len(header) == 4
    np.testing.assert_allclose(
        cam[0],
        [
            1.0,
            250 * np.radians(1),
            250 * (1 - np.cos(np.radians(1))),
            100 * (1 - np.cos(np.radians(1))),
        ],
    )
    rec = normal_study.normal_records(0.6, 0.2, (-44.5, 28.3), (-45.1, 28.4))
    assert [r.kind for r in rec] == ["measured", "constructed"]
    assert rec[1].reproduced == "-44.50 / 28.30"


def test_normal_robustness_runs_each_setting():
    curves = normal_study.normal_robustness(load_part("plate"), [1.0], [0.5], [400])
    assert list(curves) == ["noise (x Table 1)", "outliers (%)"]
    for c in curves.values():
        assert len(c["values"]) == len(c["lsa"]) == len(c["model"]) == 1
        assert 0 < c["model"][0] < 2.0 and 0 < c["lsa"][0] < 10.0

    fig = fig_normal.normal_robustness(curves)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 3
    fig = fig_normal.normal_vs_radius([[10.0, 1.0, 0.8], [20.0, 0.6, 0.5]], 0.2, 2)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), [1.0, 0.6])


def test_robot_studies_against_what_they_must_give():
    plate = load_part("plate")
    robot = Robot("abb_irb2400")
    cam0 = robot_study.plate_camera_start(plate)
    # the camera sits at the stand-off along the target's normal and looks back at it
    from iiir.twin import scene

    m2r = scene.belt2robot(0.0) @ plate.model2belt(0.0, 0.0, 0.0)
    target = m2r[:3, :3] @ plate.target_in_model + m2r[:3, 3]
    normal = m2r[:3, :3] @ plate.normal_in_model
    np.testing.assert_allclose(cam0[:3, 3], target + plate.standoff_mm * normal, atol=1e-9)
    t, path, ik, vel = robot_study.follow_interval(robot, cam0, -100.0, 100.0, 33.8, rate_hz=10.0)
    assert path[0, 0, 3] == pytest.approx(-100.0) and ik.success.all()
    np.testing.assert_allclose(np.diff(path[:, 0, 3]), 3.38, atol=1e-9)
    t, path, ik, vel = robot_study.follow_interval(robot, cam0, -50.0, 50.0, 33.8, rate_hz=60.0)
    st = robot_study.encoder_lag_study(robot, ik.joints, path, 60.0, [2**12, 2**20], [0.0, 0.032])
    # finer encoders, smaller errors; the sampled first-order lag trails a ramp by
    # V dt / (1 - exp(-dt / tau)) once settled (about V (tau + dt / 2))
    assert st["encoder_position_rms_mm"][1] < st["encoder_position_rms_mm"][0]
    assert st["lag_position_mean_mm"][0] == pytest.approx(0.0, abs=1e-6)
    lag = 33.8 * (1 / 60) / (1 - np.exp(-1 / 60 / 0.032))
    assert st["lag_position_mean_mm"][1] == pytest.approx(lag, rel=0.02)
    xs = np.arange(-300.0, 300.0, 50.0)
    curves, rows = robot_study.placement_study(robot, cam0, [-50.0, 0.0], xs, 33.8)
    assert list(curves) == [-50.0, 0.0] and all(len(c) == len(xs) for c in curves.values())
    assert [r[0] for r in rows] == [-50.0, 0.0] and len(rows[0]) == len(
        robot_study.PLACEMENT_HEADER
    )
    rec = robot_study.robot_records(-1570.0, 1340.0, ik, np.array([0.2, 0.4]))
    assert rec[0].reproduced == 2910.0 and rec[2].reproduced == 0.4


def test_calibration_tables_and_records():
    from iiir import paper
    from iiir.inspect import calibration as cal
    from iiir.twin import calibration as calib_twin

    twin = calib_twin.CalibrationTwin()
    p, q, _ = twin.simulate(60, seed=1)
    fits = {m: cal.calibrate(p, q, m, n_boot=5, seed=0) for m in ("lsa", "weighted")}
    rows = calibration_study.table1_rows(fits["lsa"].residuals_mm)
    assert [r[0] for r in rows] == ["X", "Y", "Z", "Euclidean"]
    assert rows[0][1] == paper.TABLE1["x"]["mean"]
    assert rows[2][4] == fits["lsa"].residuals_mm["z"]["std"]
    methods = calibration_study.calibration_methods(fits, twin)
    assert [m[0] for m in methods] == ["lsa", "weighted"]
    assert methods[0][5] == pytest.approx(twin.error_of(fits["lsa"].scanner2robot)["rms"])
    by_x = {
        10: {
            "lsa": np.array([3.0, 4.0]),
            "rigid": np.array([1.0]),
            "weighted": np.array([2.0]),
            "crb": np.array([0.5]),
        }
    }
    curves = calibration_study.calibration_error_curves(by_x)
    assert curves["lsa"] == [pytest.approx(np.sqrt(12.5))] and curves["crb"] == [0.5]
    rec = calibration_study.calibration_records(fits["lsa"], fits["weighted"], twin, by_x[10], 2)
    kinds = [r.kind for r in rec]
    assert kinds[:8] == ["measured", "fitted"] * 3 + ["fitted", "fitted"] and len(rec) == 10
    res = cal.residuals(p, q, fits["lsa"].scanner2robot)
    figs = fig_calibration.residual_histograms(res, paper.TABLE1)
    assert list(figs) == [
        "01_fig3_error_x",
        "01_fig4_error_y",
        "01_fig5_error_z",
        "01_fig6_error_euclidean",
    ]
    lines = calibration_study.table1_spread_lines(
        calib_twin.residual_statistics_spread(twin, 60, 5, "lsa")
    )
    assert len(lines) == 5 and lines[0].startswith("x")


def test_calibration_anisotropy_sets_the_depth_noise():
    by_k = calibration_study.calibration_anisotropy([1.0, 4.0], trials=3, n=40)
    curves = calibration_study.calibration_error_curves(by_k)
    # more depth noise, larger errors for every fit and for the bound
    assert all(c[1] > c[0] for c in curves.values())


def test_plant_run_helpers(tmp_path):
    import sqlite3

    from iiir.line.statusdb import query
    from iiir.studies import line as line_study

    events = [
        {"station": "insp1", "kind": "station lost", "time": 9.0},  # before the kill
        {"station": "insp1", "kind": "part step done", "time": 9.5},
        {"station": "insp2", "kind": "part step done", "time": 10.2},
        {"station": "insp1", "kind": "station lost", "time": 10.4},
        {"station": "insp1", "kind": "station lost", "time": 11.0},
    ]
    assert line_study.detection_delay(events, "insp1", 10.0) == pytest.approx(0.4)
    with pytest.raises(ValueError, match="no loss of 'insp2'"):
        line_study.detection_delay(events, "insp2", 10.0)
    assert line_study.steps_per_station(events, ["insp1", "insp2", "pick1"]) == {
        "insp1": 1,
        "insp2": 1,
        "pick1": 0,
    }
    parts = {"done": 8, "total": 8, "lost": 0, "done_twice": 0}
    rec = line_study.supervisor_records(0.4, parts)
    assert [r.reproduced for r in rec] == [0.4, 8] and "done twice 0" in rec[1].note
    db = tmp_path / "s.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE t (a INTEGER, b TEXT)")
    con.executemany("INSERT INTO t VALUES (?, ?)", [(1, "x"), (2, "y"), (3, "z")])
    con.commit()
    con.close()
    assert query(db, "SELECT a, b FROM t") == (["a", "b"], [[1, "x"], [2, "y"], [3, "z"]])
    assert query(db, "SELECT a FROM t", last=2) == (["a"], [[2], [3]])
    with pytest.raises(sqlite3.OperationalError):  # read-only
        query(db, "INSERT INTO t VALUES (4, 'w')")


def test_signature_tables_from_known_rates():
    from iiir.studies import signatures as st

    roc = {95.0: {"tolerance": 0.5, "leave_one_out_top1": 0.26, "leave_one_object_out_void": 0.9}}
    assert st.roc_lines(roc) == [
        "verification 95 %: tolerance 0.50, known right 0.260, unknown void 0.900"
    ]
    splits = [
        {"paper": (0.2, 0.8), "improved": (0.9, 0.9)},
        {"paper": (0.4, 1.0), "improved": (0.8, 0.7)},
    ]
    held = st.mean_held_out(splits)
    assert held["paper"] == pytest.approx((0.3, 0.9)) and held["improved"] == pytest.approx(
        (0.85, 0.8)
    )
    loo = {
        m: {"leave_one_out_top1": a, "leave_one_object_out_void": b, "nearest_neighbour_top1": c}
        for m, a, b, c in [
            ("paper", 0.26, 0.9, None),
            ("improved", 0.95, 0.91, 0.98),
            ("matchShapes", 0.13, 0.9, 0.5),
        ]
    }
    rows = st.methods_table(loo, held)
    assert rows[1] == ["improved", 0.98, 0.95, 0.91, pytest.approx(0.85), pytest.approx(0.8)]
    assert rows[2][-2:] == [None, None]  # matchShapes had no held-out split here
    held["matchShapes"] = (0.02, 0.93)
    twin = {"paper": (0.97, 0.8), "improved": (1.0, 1.0)}
    times = {"paper": 2.0, "improved": 1.0, "matchShapes": 10.0}
    rec = st.signature_records(loo, held, twin, times, 60)
    assert rec[0].reproduced == pytest.approx(26.0) and rec[0].improved == pytest.approx(95.0)
    assert rec[-1].reproduced == 500.0 and "100/s" in rec[-1].note


def test_pick_tables_and_records():
    from iiir.studies import pick as ks

    table = [
        {m: (0.1 * (k + 1), 0.5 * (k + 1)) for k, m in enumerate(ks.PLANAR_METHODS)},
        {m: (0.3 * (k + 1), 0.2 * (k + 1)) for k, m in enumerate(ks.PLANAR_METHODS)},
    ]
    header, rows, means = ks.planar_rows(["a", "b"], table)
    assert len(header) == 1 + len(ks.PLANAR_METHODS) and [r[0] for r in rows] == ["a", "b", "mean"]
    first = ks.PLANAR_METHODS[0]
    assert means[first] == pytest.approx(0.2) and rows[2][1] == "0.200 / 0.500"
    runs = ks.pick_runs((20.0, 30.0), 2)
    assert list(runs) == [("paper", 20.0), ("paper", 30.0), ("improved", 20.0), ("improved", 30.0)]
    again = ks.run_pick(30.0, 2, "improved", 0)
    assert again[1] == runs[("improved", 30.0)][1]
    rows = ks.pick_table(runs)
    assert rows[3][:3] == ["improved", 30.0, f"{again[1]['picked']}/2"]
    rec = ks.pick_records(
        means | {"grid": 6.2, "camera": 0.19, "homography": 0.36, "affine": 2.7},
        {"camera": 0.15, "homography": 0.29},
        24.8,
        runs,
    )
    assert [r.kind for r in rec] == ["measured", "measured"] + ["constructed"] * 3 + ["measured"]
    assert rec[5].improved == again[1]["picked"]
