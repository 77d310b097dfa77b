"""The exact-surface refinement's step: Newton's on the Tukey cost beside reweighted
Gauss-Newton, which reach the same pose."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from iiir import evaluation
from iiir.depthcam import depth_scan_part
from iiir.frames import make_transform
from iiir.parts import load_part
from iiir.registration import Model, quiet_open3d, register
from iiir.registration.surface import (
    GIVE_UP_AFTER,
    MAX_NEWTON_RATIO,
    SurfaceObjective,
    _solve,
    refine_surface,
)
from iiir.registration.verify import pose_distance


def _problem(rng):
    A = rng.normal(size=(40, 6))
    H = A.T @ A
    return H, rng.normal(size=6)


def test_the_newton_step_solves_the_curvature_it_is_given():
    """With the curvature half the normal matrix, Newton's step is twice the reweighted one;
    where the curvature is not positive, or the step too long, the reweighted step stands."""
    H, g = _problem(np.random.default_rng(0))
    step = _solve(H, g, 2.0)  # scale 2: rotations and translations weigh alike
    np.testing.assert_allclose(step, -np.linalg.solve(H, g), rtol=1e-9)  # all 6 determined
    np.testing.assert_allclose(_solve(H, g, 2.0, H / 2), 2 * step, rtol=1e-9)
    np.testing.assert_array_equal(_solve(H, g, 2.0, -H), step)
    np.testing.assert_array_equal(_solve(H, g, 2.0, H / (MAX_NEWTON_RATIO + 1)), step)
    # nothing determined (no surface seen): no step either way
    np.testing.assert_array_equal(_solve(np.zeros((6, 6)), g, 2.0, np.eye(6)), np.zeros(6))


def _linearisations(monkeypatch):
    """A list that grows by one with each linearisation of the surface objective."""
    calls = []
    original = SurfaceObjective._linearise

    def counted(self, T):
        calls.append(1)
        return original(self, T)

    monkeypatch.setattr(SurfaceObjective, "_linearise", counted)
    return calls


def _both(monkeypatch, model, points, start, viewpoint, **kw):
    """The refinement with Newton's steps and with reweighted Gauss-Newton's alone: (pose,
    linearisations) of each."""
    calls = _linearisations(monkeypatch)
    out = []
    for newton in (True, False):
        if not newton:
            monkeypatch.setattr(SurfaceObjective, "curvature", lambda self, T: None)
        calls.clear()
        T, _ = refine_surface(model, points, start, viewpoint, outline=False, **kw)
        out.append((T, len(calls)))
    return out


def _start(truth, seed, deg, mm):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    turn = Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis))
    return truth @ make_transform(turn.as_matrix(), rng.normal(size=3) * mm / np.sqrt(3))


@pytest.mark.parametrize("name, seed", [("housing", 3), ("bracket", 6), ("plate", 8)])
def test_newton_and_reweighted_steps_reach_the_same_pose(monkeypatch, name, seed):
    """From a start 1.5 deg and 1.5 mm off the truth, on a depth-camera twin scan (about 1 to 2
    mm of noise along the rays), both steps converge to the same pose: within 0.01 mm, where
    the pose's own std is 0.03 mm or more on such scans, and within 1 mm of the truth. These
    scans' surfaces determine every direction: one they leave free stays where the steps
    leave it (the outline fit, off here, fixes it)."""
    part = load_part(name)
    model = Model.from_part(part)
    scan = depth_scan_part(part, seed=seed)
    objective = SurfaceObjective(model, scan.points_in_scanner, scan.viewpoints_in_scanner)
    assert objective.weak_directions(objective.linearise(scan.model2scanner)[0]) == 0
    start = _start(scan.model2scanner, seed, 1.5, 1.5)
    (T_newton, _), (T_gn, _) = _both(
        monkeypatch, model, scan.points_in_scanner, start, scan.viewpoints_in_scanner
    )
    assert pose_distance(model, T_newton, T_gn) < 0.01
    assert pose_distance(model, T_newton, scan.model2scanner) < 1.0


@pytest.mark.parametrize("scan_name, seed", [("bun045", 0), ("bun000", 1)])
def test_newton_steps_converge_faster_on_a_real_scan(monkeypatch, scan_name, seed):
    """The real bunny scan (Stanford 3D Scanning Repository, bundled) from 1 deg and 1 mm off
    its reference alignment, on 20,000 points as a finish refines: the reweighted steps fall
    short near the pose and take 17 to 21 linearisations, Newton's 9 to 11 (one-off, 6
    starts); the two poses agree within 0.0015 mm and lie 0.08 mm from the reference."""
    bunny = next(ls for ls in evaluation.bunny_scans() if ls.name == scan_name)
    model = evaluation.study_models(["bunny"])["bunny"]
    with quiet_open3d():
        viewpoint = register(model, bunny.points).viewpoint["points"]
    start = _start(bunny.truth, seed, 1.0, np.sqrt(3))
    (T_newton, n_newton), (T_gn, n_gn) = _both(
        monkeypatch, model, bunny.points, start, viewpoint, max_points=20000
    )
    assert pose_distance(model, T_newton, T_gn) < 0.005
    assert pose_distance(model, T_newton, bunny.truth) < 0.2
    assert n_newton <= 0.75 * n_gn, (n_newton, n_gn)


def test_a_hopeless_start_is_judged_early_and_a_near_one_never(monkeypatch):
    """With ``give_up_mm`` (here 30 times the bunny scan's 0.2 mm noise, as registration sets
    it), a start turned half round is handed to ``go_on`` after ``GIVE_UP_AFTER`` iterations,
    its residuals still far above that; without it, after its whole first fit. A start 1 deg
    and 1 mm off is refined exactly as without it."""
    bunny = next(ls for ls in evaluation.bunny_scans() if ls.name == "bun045")
    model = evaluation.study_models(["bunny"])["bunny"]
    with quiet_open3d():
        viewpoint = register(model, bunny.points).viewpoint["points"]
    calls = _linearisations(monkeypatch)
    asked = []

    def go_on(T):
        asked.append(len(calls))
        return False

    c = model.centroid
    half = make_transform(Rotation.from_rotvec([np.pi, 0, 0]).as_matrix(), [0, 0, 0])
    flipped = bunny.truth @ make_transform(np.eye(3), c) @ half @ make_transform(np.eye(3), -c)
    kw = dict(go_on=go_on, max_points=1500)
    for give_up in (6.0, None):
        calls.clear()
        refine_surface(model, bunny.points, flipped, viewpoint, give_up_mm=give_up, **kw)
    assert asked[0] == GIVE_UP_AFTER + 1 < asked[1], asked
    near = _start(bunny.truth, 0, 1.0, 1.0)
    kw = dict(max_points=1500, go_on=lambda T: True)
    T_cut, _ = refine_surface(model, bunny.points, near, viewpoint, give_up_mm=6.0, **kw)
    T, _ = refine_surface(model, bunny.points, near, viewpoint, **kw)
    np.testing.assert_array_equal(T_cut, T)
