"""Section 4: the camera twin, the image analysis, the executed motion and Table 2's statistics."""

import dataclasses
import json

import numpy as np
import pytest

from iiir import paper
from iiir.cli import main
from iiir.frames import make_transform
from iiir.inspect.measure import area_mm2, measure_mark, table2
from iiir.inspect.targeting import camera_pose
from iiir.parts.library import load_part
from iiir.twin import scene
from iiir.twin.camera import CameraModel, Lighting, PlateFace, model2camera, project_point, render
from iiir.twin.cell import twin_cell
from iiir.twin.commission import truth_cell
from iiir.twin.inspection import run_inspection
from iiir.twin.motion import ErrorModel, belt_displacement, quantise, servo_response

TRUE_AREA = paper.MARK_AREA_MM2


@pytest.fixture(scope="module")
def plate():
    return load_part("plate")


@pytest.fixture(scope="module")
def face_on(plate):
    """The plate resting on the belt, and the camera at d along its normal (Eq. (6))."""
    m2r = scene.belt2robot(0.0) @ plate.model2belt(0.0, 0.0, 0.0)
    target = m2r[:3, :3] @ plate.target_in_model + m2r[:3, 3]
    normal = m2r[:3, :3] @ plate.normal_in_model
    u = m2r[:3, :3] @ plate.image_x_in_model
    return m2r, camera_pose(target, normal, plate.standoff_mm, u)


def test_the_camera_scale_is_the_papers_at_the_standoff(plate, face_on):
    m2r, cam = face_on
    real = CameraModel(standoff_mm=plate.standoff_mm)
    cm = real.ideal()  # the datasheet's camera: the real lens differs from it
    assert abs(real.focal_px / cm.focal_px - 1) > 5e-4 and real.distortion_k1 != 0
    face = PlateFace.from_part(plate)
    mc = model2camera(cam, m2r)
    centre = mc[:3, :3] @ face.center_mm + mc[:3, 3]
    edge = mc[:3, :3] @ (face.center_mm + face.mark_radius_mm * face.u_axis) + mc[:3, 3]
    radius_px = np.linalg.norm(project_point(cm, edge) - project_point(cm, centre))
    assert face.mark_radius_mm / radius_px == pytest.approx(0.1865, rel=1e-9)
    np.testing.assert_allclose(project_point(cm, centre), [319.5, 239.5], atol=1e-9)


def _views(cam, n, seed):
    """Camera poses near the plan's: sub-pixel shifts, a degree of tilt, millimetres of depth."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    for _ in range(n):
        shift = rng.uniform(-2.0, 2.0, 2) * 0.1865
        tilt = Rotation.from_euler("xy", rng.normal(0.0, 1.0, 2), degrees=True)
        yield cam @ make_transform(tilt, [shift[0], shift[1], rng.normal(0.0, 2.0)])


@pytest.mark.parametrize(
    "lighting",
    [
        Lighting(),
        Lighting(gradient=0.15),
        Lighting(vignetting=0.2),
        Lighting(seam=(570.0, 30.0, 40.0)),
        Lighting(stain=(95.0, 250.0, 22.0, -35.0)),
        Lighting(highlight=(265.0, 190.0, 18.0, 30.0)),
        Lighting(gain_drift=0.03),
        Lighting.disturbed(),
    ],
    ids=["clean", "gradient", "vignetting", "seam", "stain", "highlight", "gain", "all"],
)
def test_mark_centre_and_area_on_rendered_images_of_known_truth(plate, face_on, lighting):
    """Views of known truth under each belt disturbance: the improved centre stays within a
    third of a pixel of the projected centre (a highlight beside the mark moves the coverage's
    centroid, alike in every image) and its area within 0.25 % of the truth; the blur's
    inward shift of a dark disc's edge, sigma^2 / 2R, is 0.02 % here."""
    m2r, cam = face_on
    real = CameraModel(standoff_mm=plate.standoff_mm)
    cm = real.ideal()  # the datasheet's camera: the real lens differs from it
    assert abs(real.focal_px / cm.focal_px - 1) > 5e-4 and real.distortion_k1 != 0
    face = PlateFace.from_part(plate)
    rng = np.random.default_rng(1)
    errs, areas = [], []
    for T in _views(cam, 6, 0):
        mc = model2camera(T, m2r)
        truth = project_point(cm, mc[:3, :3] @ face.center_mm + mc[:3, 3])
        img = render(cm, face, lambda t, mc=mc: mc, 0.0, rng, lighting=lighting)
        m = measure_mark(img, "improved", face.size_mm)
        assert m.face2image is not None
        errs.append(np.linalg.norm(m.center_px - truth))
        areas.append(area_mm2(m, 0.1865, "improved"))
    assert max(errs) < 0.35
    assert np.max(np.abs(np.array(areas) / TRUE_AREA - 1)) < 2.5e-3


def test_the_papers_area_is_biased_by_the_background_and_the_blur(plate, face_on):
    """The paper's Otsu threshold moves with the background's level: its area error grows with
    the belt's brightness and shrinks without blur (the sensitivity table of notebook 05)."""
    m2r, cam = face_on
    face = PlateFace.from_part(plate)
    mc = model2camera(cam, m2r)
    cm = CameraModel(standoff_mm=plate.standoff_mm, noise_gray=0.0)
    errors = {}
    for belt in (20.0, 90.0, 150.0):
        img = render(cm, face, lambda t: mc, 0.0, lighting=Lighting(belt_gray=belt))
        errors[belt] = area_mm2(measure_mark(img, "paper"), 0.1865) / TRUE_AREA - 1
    assert errors[20.0] < errors[90.0] < errors[150.0]
    sharp = CameraModel(standoff_mm=plate.standoff_mm, noise_gray=0.0, psf_sigma_px=0.0)
    err_sharp = area_mm2(measure_mark(render(sharp, face, lambda t: mc, 0.0), "paper"), 0.1865)
    assert abs(err_sharp / TRUE_AREA - 1) < abs(errors[90.0])


def test_the_face_plane_area_ignores_the_standoff_and_a_tilt(plate, face_on):
    m2r, cam = face_on
    real = CameraModel(standoff_mm=plate.standoff_mm)
    cm = real.ideal()  # the datasheet's camera: the real lens differs from it
    assert abs(real.focal_px / cm.focal_px - 1) > 5e-4 and real.distortion_k1 != 0
    face = PlateFace.from_part(plate)
    for dz, tilt in ((3.0, 0.0), (-3.0, 0.0), (0.0, 2.0)):
        T = cam @ make_transform(np.eye(3), [0.0, 0.0, dz])
        if tilt:
            from scipy.spatial.transform import Rotation

            T = T @ make_transform(Rotation.from_euler("y", tilt, degrees=True), [0, 0, 0])
        img = render(cm, face, lambda t, T=T: model2camera(T, m2r), 0.0)
        m = measure_mark(img, "improved", face.size_mm)
        assert area_mm2(m, 0.1865, "improved") == pytest.approx(TRUE_AREA, rel=1.5e-3)
        # the fixed scale is wrong by the stand-off: 3 mm in 250 is 2.4 % in area
        if dz:
            assert abs(area_mm2(m, 0.1865, "paper") / TRUE_AREA - 1) > 0.015


def test_no_mark_is_reported():
    img = np.full((480, 640), 200, np.uint8)
    assert not measure_mark(img).found
    with pytest.raises(ValueError, match="8-bit"):
        measure_mark(img.astype(float))
    with pytest.raises(ValueError, match="method"):
        measure_mark(img, "best")


def test_table2_statistics_hand_computed():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    c = np.array([[0.0, 0.0], [0.3, 0.4], [0.3, 0.4], [0.3, 1.4]])  # moves 0.5, 0, 1.0 mm
    a = np.array([300.0, 302.0, 304.0, 301.0])
    out = table2(t, c, a, true_area_mm2=301.0)
    assert out["images"] == 4
    assert out["relative_movement_mm"]["average"] == pytest.approx(0.5)
    assert out["relative_movement_mm"]["std"] == pytest.approx(0.5)  # sample std of 0.5, 0, 1
    assert out["relative_movement_mm"]["worst"] == pytest.approx(1.0)
    assert out["relative_speed_mm_s"]["average"] == pytest.approx(1.0)
    assert out["area_mm2"]["average"] == pytest.approx(301.75)
    assert out["area_mm2"]["worst"] == pytest.approx(304.0)  # the measurement farthest off
    assert out["area_error_mm2"]["average"] == pytest.approx(0.75)
    assert out["area_error_mm2"]["worst"] == pytest.approx(3.0)
    assert out["area_error_percent"]["worst"] == pytest.approx(300.0 / 301.0)


def test_servo_lag_quantisation_and_belt():
    dt, tau, s = 1 / 60, 0.01, 2.0
    t = np.arange(0, 2, dt)
    q = s * t
    y = servo_response(q[:, None], dt, tau)[:, 0]
    a = np.exp(-dt / tau)
    assert q[-1] - y[-1] == pytest.approx(s * dt / (1 - a), rel=1e-6)  # steady-state ramp lag
    assert np.max(np.abs(quantise(q, 2**12) - q)) <= np.pi / 2**12 + 1e-12
    rng = np.random.default_rng(0)
    d = belt_displacement(np.array([0.0, 100.0]), 33.8, ErrorModel.none(), rng)
    assert d[1] == pytest.approx(3380.0)
    noisy = ErrorModel(belt_speed_bias=0.01, belt_speed_fluctuation=0.0)
    assert belt_displacement(np.array([100.0]), 33.8, noisy, rng)[0] == pytest.approx(3413.8)


def test_every_error_off_means_no_relative_motion(plate):
    """No error source and a method told the truth (the oracle cell): the camera follows the
    mark exactly."""
    oracle = truth_cell(ErrorModel.none())
    run = run_inspection(
        plate, seed=3, method="paper", errors=ErrorModel.none(), max_images=6, cell=oracle
    )
    assert run.summary["twin"]["true_relative_movement_mm"]["worst"] < 1e-4  # follows exactly
    assert run.summary["relative_movement_mm"]["worst"] < 0.01  # what the images measure: noise
    assert abs(run.summary["area_error_percent"]["average"]) < 2.0


def test_error_sources_switch_one_at_a_time():
    full = ErrorModel()
    only = full.only("belt_direction")
    assert only.belt_direction_deg == full.belt_direction_deg
    assert only.belt_speed_fluctuation == 0.0 and not only.calibration
    with pytest.raises(ValueError, match="unknown error source"):
        full.only("gravity")


def test_improved_beats_the_paper_on_the_same_run(plate):
    """With every error source and every belt disturbance on: the servo holds the mark to a
    fraction of the paper's relative speed (goal: at most 0.05 mm/s over 10 seeds, notebook
    05), the area within the 0.2 % goal, and the identified loop delay within 10 ms of the
    twin's."""
    light = Lighting.disturbed()
    paper_run = run_inspection(plate, seed=4, method="paper", lighting=light)
    improved = run_inspection(plate, seed=4, method="improved", lighting=light)
    s, p = improved.summary, paper_run.summary
    assert s["relative_speed_mm_s"]["average"] < p["relative_speed_mm_s"]["average"] / 4
    assert s["relative_speed_mm_s"]["average"] < 0.06
    assert abs(s["area_error_percent"]["average"]) < 0.2
    assert abs(s["area_error_percent"]["worst"]) < 0.5
    true_delay = s["twin"]["loop_delay_true_s"]["total"]
    assert abs(s["loop_delay_identified_s"]["total"] - true_delay) < 0.010


def test_the_loop_delay_is_identified_from_a_known_excitation():
    """A simulated doublet response with dead time 25 ms, lag 12 ms and a drifting part."""
    from iiir.inspect.servo import identify_delay, step_response

    tc = np.arange(0.0, 0.6, 1 / 60)
    u = np.where((tc >= 0.05) & (tc < 0.2), 0.4, np.where((tc >= 0.2) & (tc < 0.35), -0.4, 0.0))
    tf = tc + 0.004
    du = np.diff(np.r_[0.0, u])
    resp = step_response(tf[:, None] - tc[None, :] - 0.025, 0.012) @ du
    rng = np.random.default_rng(0)
    y = 0.05 + 0.2 * tf - 0.1 * tf**2 - resp + rng.normal(0.0, 0.003, len(tf))
    d = identify_delay(tc, u, tf, y)
    assert d.dead_time_s == pytest.approx(0.025, abs=0.003)
    assert d.lag_s == pytest.approx(0.012, abs=0.004)
    assert d.gain == pytest.approx(1.0, abs=0.05)


def test_same_seed_same_summary(plate):
    from iiir.io import dumps_json

    a = run_inspection(plate, seed=6, method="improved", max_images=4)
    b = run_inspection(plate, seed=6, method="improved", max_images=4)
    assert dumps_json(a.summary) == dumps_json(b.summary)
    # another seed, another run (a summary that ignored its seed would pass the above)
    c = run_inspection(plate, seed=7, method="improved", max_images=4)
    assert c.summary["relative_speed_mm_s"] != a.summary["relative_speed_mm_s"]
    assert c.summary["area_mm2"] != a.summary["area_mm2"]


def test_a_saved_run_loads_back(plate, tmp_path):
    from iiir.inspect.run import InspectionRun

    run = run_inspection(plate, seed=6, method="improved", max_images=3)
    run.save(tmp_path / "run")
    back = InspectionRun.load(tmp_path / "run")
    assert (back.method, back.status, back.plan) == ("improved", "ok", None)
    # images.csv keeps six decimals: back to half a unit of the last
    for got, want in [
        (back.times_s, run.times_s),
        (back.centers_px, run.centers_px),
        (back.centers_mm, run.centers_mm),
        (back.areas_mm2, run.areas_mm2),
    ]:
        np.testing.assert_allclose(got, want, rtol=0, atol=5.1e-7)
    assert len(back.images) == 3 and all(
        np.array_equal(x, y) for x, y in zip(back.images, run.images, strict=True)
    )
    assert back.delay == run.delay
    (tmp_path / "run" / "summary.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not an inspection run"):
        InspectionRun.load(tmp_path / "run")


def test_cli_inspect(tmp_path, capsys):
    capsys.readouterr()
    assert (
        main(
            [
                "inspect",
                "--part",
                "plate",
                "--seed",
                "1",
                "--images",
                "3",
                "--quiet",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / "summary.json").read_text())
    for key in (
        "images",
        "relative_movement_mm",
        "relative_speed_mm_s",
        "area_mm2",
        "area_error_mm2",
        "area_error_percent",
    ):
        assert key in written and written[key] == printed[key]
    assert written["images"] == 3 and len(list(tmp_path.glob("image_*.png"))) == 3
    assert len((tmp_path / "images.csv").read_text().splitlines()) == 4
    assert main(["inspect", "--part", "box", "--quiet"]) == 2
    assert "no printed mark" in capsys.readouterr().err


def test_cli_inspect_twice_gives_byte_identical_summaries(tmp_path):
    import subprocess
    import sys

    for k in (1, 2):
        argv = ["inspect", "--part", "plate", "--seed", "2", "--method", "improved"]
        argv += ["--images", "3", "--quiet", "--out", str(tmp_path / f"run{k}")]
        proc = subprocess.run([sys.executable, "-m", "iiir.cli", *argv], capture_output=True)
        assert proc.returncode == 0, proc.stderr
    first = (tmp_path / "run1" / "summary.json").read_bytes()
    assert first == (tmp_path / "run2" / "summary.json").read_bytes()


def test_cli_inspect_where_no_inspection_is_possible_exits_1(tmp_path, capsys):
    """A cell whose belt, it says, runs at 2 m/s: the part crosses the arm's reach too fast
    to follow; a status, exit 1, not a bad-input error."""

    cell = twin_cell()
    belt = dataclasses.replace(cell.belt, speed_mm_s=2000.0)
    path = dataclasses.replace(cell, belt=belt).save(tmp_path / "fast.json")
    capsys.readouterr()
    argv = ["inspect", "--part", "plate", "--cell", str(path), "--quiet", "--out", str(tmp_path)]
    assert main(argv) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["status"] in ("unreachable", "too_late") and out["reason"]
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == out["status"]


def test_the_interpolated_step_response_is_the_lags_response_to_the_ramp():
    """step_response with the controller's interpolation and a frame's exposure against a
    direct integration of the lag, dT/dt = (x - y) / T, on a 1 us grid."""
    from iiir.inspect.servo import step_response

    T, dt, e = 0.008, 1 / 60, 0.002
    s = np.arange(-0.03, 0.08, 1e-6)
    x = np.clip((s + dt) / dt, 0.0, 1.0)  # the reference: from the old setpoint to the new
    a = np.exp(-1e-6 / T)
    m = np.diff(x) / 1e-6
    y = np.zeros_like(s)
    for i in range(1, len(s)):  # exact over each piece of the piecewise-linear input
        y[i] = x[i] - m[i - 1] * T + (y[i - 1] - x[i - 1] + m[i - 1] * T) * a
    tau = np.linspace(-0.02, 0.06, 41)
    np.testing.assert_allclose(step_response(tau, T, dt), np.interp(tau, s, y), atol=1e-5)
    window = [np.interp(t + np.linspace(-e / 2, e / 2, 2001), s, y).mean() for t in tau]
    np.testing.assert_allclose(step_response(tau, T, dt, e), window, atol=1e-5)
    # no lag: the reference itself; no interpolation: the plain step response
    np.testing.assert_allclose(step_response(tau, 0.0, dt), np.clip((tau + dt) / dt, 0, 1))
    np.testing.assert_allclose(step_response(tau, T), np.where(tau > 0, 1 - np.exp(-tau / T), 0))


def test_the_links_arm_moves_as_the_model_between_ticks_too(plate):
    """The twin's arm, commanded a setpoint step, follows the interpolated reference through
    its lag with the twin's latency and time constant at any instant, ticks and between."""
    from iiir.inspect.servo import step_response
    from iiir.twin.inspection import InspectionTwin

    twin = InspectionTwin(plate, seed=1)
    link = twin.link()
    e = twin._truth.errors
    times = np.arange(0.0, 0.5, 1 / 60)
    joints = np.zeros((len(times), 6))
    joints[10:, 2] = 0.01  # one joint's setpoint steps at tick 10
    link.start(times, joints, [])
    for _ in range(len(times) - 2):
        link.advance()
    t = np.linspace(0.1, 0.3, 57)
    got = np.array([link._joints_at(x)[2] for x in t])
    want = 0.01 * step_response(t - times[10] - e.latency_s, e.servo_tau_s, 1 / 60)
    np.testing.assert_allclose(got, want, atol=1e-12)
