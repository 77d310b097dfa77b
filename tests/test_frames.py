import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from iiir import frames


def test_check_transform_accepts_and_rejects():
    T = frames.make_transform(Rotation.from_euler("xyz", [10, 20, 30], degrees=True), [1, 2, 3])
    assert frames.check_transform(T, rigid=True).shape == (4, 4)
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        frames.check_transform(np.eye(3))
    bad = T.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        frames.check_transform(bad)
    bad = T.copy()
    bad[3, 0] = 1.0
    with pytest.raises(ValueError, match="last row"):
        frames.check_transform(bad)
    with pytest.raises(ValueError, match="not a rigid"):
        frames.check_transform(np.diag([2.0, 1, 1, 1]), rigid=True)


def test_check_points():
    assert frames.check_points([1, 2, 3]).shape == (1, 3)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        frames.check_points(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="row 1"):
        frames.check_points([[0, 0, 0], [0, np.inf, 0]])
    with pytest.raises(ValueError, match="at least 3"):
        frames.check_points(np.zeros((2, 3)), min_count=3)


def test_transform_algebra(rng):
    T = frames.make_transform(Rotation.random(random_state=1), rng.normal(size=3) * 100)
    P = rng.normal(size=(10, 3))
    back = frames.apply_transform(frames.invert_transform(T), frames.apply_transform(T, P))
    np.testing.assert_allclose(back, P, atol=1e-12)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(frames.skew(a) @ b, np.cross(a, b))
    np.testing.assert_allclose(frames.skew(np.stack([a, b]))[1] @ a, np.cross(b, a))


def test_normal_angles_match_the_paper_definition():
    n = frames.normal_from_angles(-45.0, 28.7)
    # Fig. 10: phi is the tilt from the XY plane, theta the direction from X.
    assert np.degrees(np.arcsin(n[2])) == pytest.approx(28.7)
    assert np.degrees(np.arctan2(n[1], n[0])) == pytest.approx(-45.0)
    assert frames.angles_from_normal(n) == pytest.approx((-45.0, 28.7))
    assert np.linalg.norm(n) == pytest.approx(1.0)


def test_nearest_rotation_of_scaled_rotation():
    R = Rotation.random(random_state=3).as_matrix()
    U, P = frames.nearest_rotation(R @ np.diag([1.01, 0.99, 1.0]))
    np.testing.assert_allclose(U, R, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(P)), [0.99, 1.0, 1.01], atol=1e-12)
