"""Section 4: the camera twin, the image analysis, the executed motion and Table 2's statistics."""

import json

import numpy as np
import pytest

from iiir import paper, scene
from iiir.camera import CameraModel, PlateFace, model2camera, project_point, render
from iiir.cli import main
from iiir.frames import make_transform
from iiir.inspection import area_mm2, measure_mark, table2
from iiir.motion import ErrorModel, belt_displacement, quantise, servo_response
from iiir.parts import load_part
from iiir.pipeline import run_inspection
from iiir.targeting import camera_pose

TRUE_AREA = paper.MARK_AREA_MM2


@pytest.fixture(scope="module")
def plate():
    return load_part("plate")


@pytest.fixture(scope="module")
def face_on(plate):
    """The plate resting on the belt, and the camera at d along its normal (Eq. 6)."""
    m2r = scene.belt2robot(0.0) @ plate.model2belt(0.0, 0.0, 0.0)
    target = m2r[:3, :3] @ plate.target_in_model + m2r[:3, 3]
    normal = m2r[:3, :3] @ plate.normal_in_model
    u = m2r[:3, :3] @ plate.image_x_in_model
    return m2r, camera_pose(target, normal, plate.standoff_mm, u)


def test_the_camera_scale_is_the_papers_at_the_standoff(plate, face_on):
    m2r, cam = face_on
    cm = CameraModel(standoff_mm=plate.standoff_mm)
    face = PlateFace.from_part(plate)
    mc = model2camera(cam, m2r)
    centre = mc[:3, :3] @ face.center_mm + mc[:3, 3]
    edge = mc[:3, :3] @ (face.center_mm + face.mark_radius_mm * face.u_axis) + mc[:3, 3]
    radius_px = np.linalg.norm(project_point(cm, edge) - project_point(cm, centre))
    assert face.mark_radius_mm / radius_px == pytest.approx(0.1865, rel=1e-9)
    np.testing.assert_allclose(project_point(cm, centre), [319.5, 239.5], atol=1e-9)


def test_mark_centre_and_area_on_rendered_images_of_known_truth(plate, face_on):
    """Sub-pixel shifts of the camera move the mark by known amounts: the improved centroid
    stays within 0.03 px of the projected centre and its area within 0.1 % of the truth; the
    paper's threshold count is biased (blur and Otsu) but within 2 %."""
    m2r, cam = face_on
    cm = CameraModel(standoff_mm=plate.standoff_mm)
    face = PlateFace.from_part(plate)
    rng = np.random.default_rng(0)
    errs, areas, paper_areas = [], [], []
    for _ in range(8):
        shift = rng.uniform(-2.0, 2.0, 2) * 0.1865  # mm, a few pixels with sub-pixel parts
        moved = cam @ make_transform(np.eye(3), [shift[0], shift[1], 0.0])
        mc = model2camera(moved, m2r)
        truth = project_point(cm, mc[:3, :3] @ face.center_mm + mc[:3, 3])
        img = render(cm, face, lambda t, mc=mc: mc, 0.0, rng)
        m = measure_mark(img, "improved")
        errs.append(np.linalg.norm(m.center_px - truth))
        areas.append(area_mm2(m, 0.1865, "improved", 80.0 * 60.0))
        paper_areas.append(area_mm2(measure_mark(img, "paper"), 0.1865))
    assert max(errs) < 0.03
    assert np.max(np.abs(np.array(areas) / TRUE_AREA - 1)) < 1e-3
    assert np.max(np.abs(np.array(paper_areas) / TRUE_AREA - 1)) < 0.02


def test_the_face_ratio_area_ignores_the_standoff_and_a_tilt(plate, face_on):
    m2r, cam = face_on
    cm = CameraModel(standoff_mm=plate.standoff_mm)
    face = PlateFace.from_part(plate)
    for dz, tilt in ((3.0, 0.0), (-3.0, 0.0), (0.0, 2.0)):
        T = cam @ make_transform(np.eye(3), [0.0, 0.0, dz])
        if tilt:
            from scipy.spatial.transform import Rotation

            T = T @ make_transform(Rotation.from_euler("y", tilt, degrees=True), [0, 0, 0])
        img = render(cm, face, lambda t, T=T: model2camera(T, m2r), 0.0)
        m = measure_mark(img, "improved")
        assert area_mm2(m, 0.1865, "improved", 4800.0) == pytest.approx(TRUE_AREA, rel=1.5e-3)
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
    run = run_inspection(plate, seed=3, method="paper", errors=ErrorModel.none(), max_images=6)
    assert run.summary["true_relative_movement_mm"]["worst"] < 1e-4  # the camera follows exactly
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
    paper_run = run_inspection(plate, seed=4, method="paper", max_images=12)
    improved = run_inspection(plate, seed=4, method="improved", max_images=12)
    assert (
        improved.summary["relative_speed_mm_s"]["average"]
        < paper_run.summary["relative_speed_mm_s"]["average"] / 2
    )
    assert abs(improved.summary["area_error_percent"]["average"]) < 0.2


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
