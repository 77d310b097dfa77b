"""Registration against the twin's truth: right poses come back ok, wrong ones never do."""

import numpy as np
import pytest

from iiir.parts import load_part
from iiir.registration import Model, carry_normal, carry_target, pose_errors, register
from iiir.scanner import ScannerModel, scan_part

SCANNER = ScannerModel()


@pytest.fixture(scope="module")
def models():
    return {}


def _model(models, name):
    if name not in models:
        models[name] = Model.from_part(load_part(name))
    return models[name]


def _register(model, scan, method="prior", **kw):
    pts = scan.points_in_scanner
    return register(
        model,
        pts,
        method,
        viewpoint=scan.viewpoints_in_scanner,
        noise_mm=SCANNER.depth_noise(pts),
        **kw,
    )


def test_eq7_carries_the_target():
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    np.testing.assert_allclose(carry_target(T, [1.0, 0.0, 0.0]), [1.0, 3.0, 3.0])
    np.testing.assert_allclose(carry_normal(T, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plate_pose_is_recovered_within_its_statistical_bound(models, seed):
    """The plate's fixture shows faces in all directions, so its pose is fixed by the surfaces:
    the twin's Monte Carlo gives RMS errors of about 0.2 mm and 0.2 deg (notebook 02); allow
    three times that."""
    part = load_part("plate")
    scan = scan_part(part, seed=seed)
    res = _register(_model(models, "plate"), scan)
    assert res.status == "ok", res.reason
    e = pose_errors(
        res.model2scanner, scan.model2scanner, _model(models, "plate"), part.target_in_model
    )
    assert e["target_mm"] < 0.6 and e["rotation_deg"] < 0.6
    assert res.pose_std["outline_held_directions"] == 0
    # the predicted std is of the size of the errors the Monte Carlo sees
    assert 0.05 < res.pose_std["translation_mm"] < 0.5


@pytest.mark.parametrize("name", ["bracket", "housing", "notched_block"])
def test_non_symmetric_parts_come_back_ok_and_right(models, name):
    part = load_part(name)
    scan = scan_part(part, seed=21)
    res = _register(_model(models, name), scan)
    assert res.status == "ok", res.reason
    e = pose_errors(
        res.model2scanner, scan.model2scanner, _model(models, name), part.target_in_model
    )
    assert e["rotation_deg"] < 2.0 and e["target_mm"] < 2.0


def test_symmetric_box_is_ambiguous_and_lists_the_turned_pose(models):
    part = load_part("box")
    scan = scan_part(part, seed=4)
    res = _register(_model(models, "box"), scan)
    assert res.status == "ambiguous"
    assert len(res.candidates) >= 2
    # the two best candidates differ by a half turn about the vertical
    a, b = res.candidates[0].model2scanner, res.candidates[1].model2scanner
    angle = np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)))
    assert angle == pytest.approx(180.0, abs=5.0)
    # and one of them is the truth
    errs = [
        pose_errors(c.model2scanner, scan.model2scanner, _model(models, "box"))["rotation_deg"]
        for c in res.candidates
    ]
    assert min(errs) < 3.0


@pytest.mark.parametrize(
    "name, seed, method, finds_truth",
    [("panel", 120, "prior", True), ("panel", 127, "prior", True), ("bracket", 111, "fast", False)],
)
def test_a_near_symmetric_twin_is_never_passed_as_ok(models, name, seed, method, finds_truth):
    """Scans on which a turned twin of the truth once came back ok: the panel's 1.5 mm boss is
    below its noise, the bracket's twin explained 96 % of the scan (FGR never finds the
    truth there). An ok must be the right pose; the belt prior must list the right one."""
    part = load_part(name)
    scan = scan_part(part, seed=seed)
    model = _model(models, name)
    res = _register(model, scan, method, seed=seed)
    errs = [
        pose_errors(c.model2scanner, scan.model2scanner, model, part.target_in_model)
        for c in res.candidates
    ]
    if finds_truth:
        assert min(e["rotation_deg"] for e in errs) < 2.0
    if res.status == "ok":
        assert errs[0]["rotation_deg"] < 2.0 and errs[0]["target_mm"] < 2.0, res.reason
    else:
        assert errs[0]["rotation_deg"] > 2.0 or res.status == "ambiguous", res.reason


@pytest.mark.parametrize(
    "scanned, model",
    [("bracket", "housing"), ("plate", "panel"), ("box", "bracket"), ("housing", "notched_block")],
)
def test_a_scan_of_the_wrong_part_fails(models, scanned, model):
    scan = scan_part(load_part(scanned), seed=8)
    res = _register(_model(models, model), scan)
    assert res.status == "failed", res.reason


def test_the_papers_pipeline_is_graded_not_trusted(models):
    """RANSAC on FPFH under the twin's noise often lands far off; verification must say so."""
    part = load_part("housing")
    for seed in (0, 1):
        scan = scan_part(part, seed=seed)
        res = _register(_model(models, "housing"), scan, "paper", seed=0)
        e = pose_errors(res.model2scanner, scan.model2scanner, _model(models, "housing"))
        if res.status == "ok":
            assert e["rotation_deg"] < 2.0 and e["translation_mm"] < 2.0


@pytest.mark.parametrize("method", ["paper", "fast", "prior"])
def test_same_seed_same_pose(models, method):
    scan = scan_part(load_part("plate"), seed=6)
    a = _register(_model(models, "plate"), scan, method, seed=3)
    b = _register(_model(models, "plate"), scan, method, seed=3)
    # bit for bit up to the order of multi-threaded sums (1e-13)
    np.testing.assert_allclose(a.model2scanner, b.model2scanner, atol=1e-9)
    assert a.status == b.status


def test_fast_method_recovers_the_plate(models):
    part = load_part("plate")
    scan = scan_part(part, seed=2)
    res = _register(_model(models, "plate"), scan, "fast")
    e = pose_errors(
        res.model2scanner, scan.model2scanner, _model(models, "plate"), part.target_in_model
    )
    assert res.status == "ok" and e["target_mm"] < 0.6


def test_bad_registration_inputs(models):
    model = _model(models, "plate")
    with pytest.raises(ValueError, match="at least 10"):
        register(model, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        register(model, np.full((20, 3), np.nan))
    with pytest.raises(ValueError, match="unknown registration method"):
        register(model, np.random.default_rng(0).normal(size=(50, 3)), "magic")
    with pytest.raises(ValueError, match="voxel"):
        register(model, np.random.default_rng(0).normal(size=(50, 3)), voxel_size=0)
