"""Commissioning against the twin's truth: each procedure recovers its value within the bound
its own uncertainty states, and refuses data it cannot use in one line."""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from iiir.cli import main
from iiir.frames import rotation_angle
from iiir.inspect import commission as ic
from iiir.inspect.cell import Cell
from iiir.twin import commission as tc


@pytest.fixture(scope="module")
def data():
    """Seed 0's measurements: the bundled commissioned cell's (one commissioning serves both
    the procedures' tests and the bundled file's)."""
    return tc.commissioning_data(0)


@pytest.fixture(scope="module")
def cell(data):
    return ic.commission(data)


@pytest.fixture(scope="module")
def truth():
    return tc.truth_cell()


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def test_a_sphere_of_known_radius_is_found_from_its_cap(rng):
    centre = np.array([10.0, -5.0, 900.0])
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    cap = d[d[:, 2] < -0.2]  # the side facing the origin
    pts = centre + 20.0 * cap + rng.normal(0.0, 0.5, cap.shape)
    got = ic.fit_sphere(pts, 20.0, np.zeros(3))
    # 0.5 mm noise over ~2000 points: the centre to a few hundredths of a millimetre
    assert np.linalg.norm(got - centre) < 0.1


def test_the_belt_is_measured_within_its_goals_and_its_own_uncertainty(cell, truth):
    b, t, prov = cell.belt, truth.belt, cell.provenance
    err_dir = _angle_deg(b.direction_in_robot, t.direction_in_robot)
    assert err_dir < 0.2 and err_dir < 4 * prov["belt.direction_in_robot"].std
    err_speed = abs(b.speed_mm_s - t.speed_mm_s)
    assert err_speed / t.speed_mm_s < 0.002 and err_speed < 4 * prov["belt.speed_mm_s"].std
    height = (b.point_in_robot - t.point_in_robot) @ t.normal_in_robot
    assert abs(height) < 0.5 and _angle_deg(b.normal_in_robot, t.normal_in_robot) < 0.2


def test_the_scanners_noise_is_measured_from_a_flat_plate(cell, truth, rng):
    assert abs(cell.noise_mm - truth.noise_mm) < 4 * cell.provenance["scanner.noise_mm"].std
    # a plane of known noise: the estimate within its stated standard error's bound
    xy = rng.uniform(-100, 100, (20000, 2))
    pts = np.column_stack([xy, 900.0 + 0.01 * xy[:, 0] + rng.normal(0.0, 1.7, len(xy))])
    sigma, prov = ic.fit_scanner_noise((pts,))
    assert abs(sigma - 1.7) < 4 * prov.std and prov.n == len(pts)


def test_the_lens_and_the_camera_on_the_flange_are_measured(cell, truth):
    ci, ti = cell.camera.intrinsics, truth.camera.intrinsics
    std = cell.provenance["camera.intrinsics"].std
    for got, true, s in ((ci.fx, ti.fx, std[0]), (ci.fy, ti.fy, std[1])):
        assert abs(got / true - 1) < 0.005 and abs(got - true) < 4 * s
    # the lens differs from its datasheet, and the calibration sees it
    assert abs(ci.fy / ci.fx - ti.fy / ti.fx) < 0.5 * abs(ti.fy / ti.fx - 1)
    C, T = cell.camera.camera2flange, truth.camera.camera2flange
    mm, deg = cell.provenance["camera.camera2flange"].std
    assert np.linalg.norm(C[:3, 3] - T[:3, 3]) < min(1.0, 4 * mm)
    assert np.degrees(rotation_angle(C[:3, :3], T[:3, :3])) < min(0.2, 4 * deg)


def test_the_five_hand_eye_methods_and_the_refinement_all_run_the_least_spread_wins(data):
    out = ic.calibrate_camera_and_hand(data.target_views, data.target, data.image_size_px)
    assert set(out["hand_eye"]) == set(ic.HAND_EYE_METHODS)
    spreads = out["hand_eye_spread_mm"]
    assert set(spreads) == {*ic.HAND_EYE_METHODS, "refined"}
    assert spreads[out["chosen"]]["mean"] == min(spreads[m]["mean"] for m in ic.HAND_EYE_METHODS)
    # the encoders' flange poses err by the arm's joint offsets: a corner's reprojection
    # through them stays within a pixel
    assert out["refined"]["rms_px"] < 1.0


def test_the_delays_are_identified_within_their_own_uncertainty(cell, truth):
    """The twin's link is the identified model (a setpoint run to linearly, its latency, the
    servo's lag), so its truth is exact: the goal is 2 ms, the fit's own std about 0.1 ms."""
    for key, got, true in (
        ("delays.loop_s", cell.delays.loop_s, truth.delays.loop_s),
        ("delays.command_s", cell.delays.command_s, truth.delays.command_s),
    ):
        std = cell.provenance[key].std
        assert std < 0.0005 and abs(got - true) < min(0.002, 4 * std), key
    assert truth.delays.command_s == pytest.approx(0.0173)


def _pass(k: int, lateral: float, speed: float, cut: bool) -> list:
    """One pass of a sphere (radius 20 mm) carried along x at 900 mm from a viewpoint at the
    origin, 7 scans 0.5 s apart of the cap facing it; with ``cut`` the first and last scans
    are caps cut in half by the field's edges, their centres 5 mm into the field."""
    d = np.random.default_rng(k).normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = []
    for i, t in enumerate(np.arange(7) * 0.5):
        c = np.array([-90.0 + speed * t, lateral, 900.0])
        cap = d[d @ (c / np.linalg.norm(c)) < -0.2]
        pts = c + 20.0 * cap
        if cut and i in (0, 6):  # what is left leans the centre into the field
            inward = 1.0 if i == 0 else -1.0
            pts = pts[inward * (pts[:, 0] - c[0]) > 0] + [5.0 * inward, 0.0, 0.0]
        out.append(ic.MarkerScan(k, float(t), pts))
    return out


def test_a_cap_cut_by_the_fields_edge_is_left_out_of_the_belt():
    scans = tuple(s for k, y in enumerate((-60.0, 0.0, 60.0)) for s in _pass(k, y, 30.0, True))
    belt, _ = ic.fit_belt(scans, np.eye(4), 20.0, np.zeros(3))
    assert belt.speed_mm_s == pytest.approx(30.0, rel=1e-6)
    np.testing.assert_allclose(belt.direction_in_robot, [1.0, 0.0, 0.0], atol=1e-6)


def test_the_lens_uncertainty_holds_the_richer_models_change(data):
    """fx's std is at least how far fitting k2 beside k1 moves it (the lens model's own
    uncertainty), and at least the fit's formal std."""
    intr, used, *_, std = ic.calibrate_intrinsics(
        data.target_views, data.target, data.image_size_px
    )
    obj = data.target.corners_mm().astype(np.float32)
    img = [c.reshape(-1, 1, 2).astype(np.float32) for _, c in used]
    _, K2, *_ = cv2.calibrateCamera(
        [obj] * len(img), img, data.image_size_px, None, None, flags=ic.RICHER_FLAGS
    )
    assert std[0] >= abs(K2[0, 0] - intr.fx) and std[1] >= abs(K2[1, 1] - intr.fy)
    assert abs(K2[0, 0] - intr.fx) > 0  # the twin's lens has a k2 the k1 model leaves out


def test_every_value_says_where_it_came_from(cell):
    d = cell.to_dict()
    for key in (
        "scanner2robot",
        "belt.speed_mm_s",
        "belt.direction_in_robot",
        "scanner.noise_mm",
        "camera.intrinsics",
        "camera.camera2flange",
        "delays.loop_s",
        "delays.command_s",
    ):
        p = d["provenance"][key]
        assert p["kind"] == "measured" and p["procedure"] and p["n"] > 0 and p["std"] is not None
    assert d["provenance"]["robot"]["kind"] == "input" and not d.get("truth")


def test_a_commissioned_cell_round_trips(cell, tmp_path):
    back = Cell.load(cell.save(tmp_path / "cell.json"))
    np.testing.assert_allclose(back.camera.camera2flange, cell.camera.camera2flange)
    assert back.camera.intrinsics == cell.camera.intrinsics
    assert back.delays == cell.delays and back.provenance == cell.provenance


def test_the_truth_cell_is_marked_and_the_twins_cell_is_not(capsys):
    assert main(["cell", "--twin", "--truth"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert t["truth"] is True and {p["kind"] for p in t["provenance"].values()} == {"truth"}
    assert main(["cell", "--twin"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert "truth" not in c and c["provenance"]["belt.speed_mm_s"]["kind"] == "measured"
    assert c["camera"]["camera2flange"] != t["camera"]["camera2flange"]
    assert main(["cell", "--truth", "x.json"]) == 2


def test_too_few_target_views_are_refused(data):
    few = data.target_views[:3]
    with pytest.raises(ValueError, match=r"of 3 views.*at least 6"):
        ic.calibrate_intrinsics(few, data.target, data.image_size_px)


def test_a_marker_never_seen_is_refused(data, cell):
    blank = tuple(
        dataclasses.replace(s, points_in_scanner=np.zeros((0, 3))) for s in data.marker_scans
    )
    with pytest.raises(ValueError, match="never seen"):
        ic.fit_belt(blank, cell.scanner2robot, 20.0, np.zeros(3))
    one = tuple(s for s in data.marker_scans if s.pass_index == 0)
    with pytest.raises(ValueError, match="at least 2"):
        ic.fit_belt(one, cell.scanner2robot, 20.0, np.zeros(3))


def test_a_step_response_cut_short_is_refused(data, cell):
    s = data.step
    keep = s.frame_times_s < 0.6  # before the last doublet has settled
    cut = dataclasses.replace(
        s,
        frame_times_s=s.frame_times_s[keep],
        frames=tuple(f for f, k in zip(s.frames, keep, strict=True) if k),
        origins_px=tuple(o for o, k in zip(s.origins_px, keep, strict=True) if k),
    )
    with pytest.raises(ValueError, match="cut short"):
        ic.identify_delays(cut, cell.camera.intrinsics)


def test_the_bundled_commissioned_cell_regenerates(cell):
    """The cell the twin's studies tell their methods is what `iiir commission --twin
    inspection --seed 0` measures."""
    bundled = json.loads(tc.COMMISSIONED_CELL.read_text())
    fresh = json.loads(json.dumps(cell.to_dict(), default=lambda a: a.tolist()))

    def close(a, b):
        if isinstance(a, dict):
            assert a.keys() == b.keys()
            for k in a:
                close(a[k], b[k])
        elif isinstance(a, list):
            assert len(a) == len(b)
            for x, y in zip(a, b, strict=True):
                close(x, y)
        elif isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-6, abs=1e-9)
        else:
            assert a == b

    close(fresh, bundled)
