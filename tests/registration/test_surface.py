"""The exact-surface refinement: a hypothesis far from any pose that explains the scan is
judged early."""

import numpy as np
from scipy.spatial.transform import Rotation

from iiir.frames import make_transform
from iiir.registration import quiet_open3d, register
from iiir.registration.surface import GIVE_UP_AFTER, SurfaceObjective, refine_surface
from iiir.studies import registration as evaluation


def _linearisations(monkeypatch):
    """A list that grows by one with each linearisation of the surface objective."""
    calls = []
    original = SurfaceObjective._linearise

    def counted(self, T):
        calls.append(1)
        return original(self, T)

    monkeypatch.setattr(SurfaceObjective, "_linearise", counted)
    return calls


def _start(truth, seed, deg, mm):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    turn = Rotation.from_rotvec(np.radians(deg) * axis / np.linalg.norm(axis))
    return truth @ make_transform(turn.as_matrix(), rng.normal(size=3) * mm / np.sqrt(3))


def test_a_hopeless_start_is_judged_early_and_a_near_one_never(monkeypatch):
    """The real bunny scan bun045 (Stanford 3D Scanning Repository, bundled). With
    ``give_up_mm`` (here 6 mm, about 100 times the scan's 0.06 mm noise; registration sets
    ``GIVE_UP_NOISE`` times it), a start
    turned half round is handed to ``go_on`` after ``GIVE_UP_AFTER`` iterations,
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
