"""Targeting: Eqs. (6)-(8), normals against the truth within the statistical bound, bad targets."""

import numpy as np
import pytest

from iiir.frames import make_transform, normal_from_angles
from iiir.inspect.targeting import angle_deg, camera_pose, fit_normal_lsa, locate_target
from iiir.parts.library import load_part

NOISE = np.array([1.00, 0.85, 1.96])  # the scanner's per-point noise (Table 1), per axis of S


def _plane_points(normal, n, radius, rng, noise):
    u = np.cross(normal, [0.0, 0.0, 1.0] if abs(normal[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    r = radius * np.sqrt(rng.random(n))
    a = 2 * np.pi * rng.random(n)
    p = np.outer(r * np.cos(a), u) + np.outer(r * np.sin(a), v)
    return p + rng.normal(size=p.shape) * noise


def test_camera_pose_follows_eq6_and_opencv_axes():
    n = normal_from_angles(-45.0, 28.7)
    T = camera_pose([10.0, 20.0, 30.0], n, 250.0)
    np.testing.assert_allclose(T[:3, 3], np.array([10.0, 20.0, 30.0]) + 250.0 * n)  # Eq. (6)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], -n)  # the optical axis looks at the target
    assert R[:, 0] @ [1.0, 0.0, 0.0] > 0 and abs(R[:, 0] @ n) < 1e-12  # image x along the belt
    with pytest.raises(ValueError, match="parallel"):
        camera_pose([0, 0, 0], [1.0, 0.0, 0.0], 100.0)
    with pytest.raises(ValueError, match="unit length"):
        camera_pose([0, 0, 0], [0.0, 0.0, 2.0], 100.0)


def test_lsa_normal_of_a_noisy_plane_is_within_its_statistical_bound():
    """For N points on a disc of radius r with noise sigma_n along the normal, the plane's
    tilt error has std sigma_n / (sqrt(N) r / 2) per axis; check the RMS over 200 draws."""
    rng = np.random.default_rng(0)
    n_true = np.array([0.0, 0.0, 1.0])
    sigma = 0.5
    errs = []
    for _ in range(200):
        pts = _plane_points(n_true, 400, 15.0, rng, np.array([0.0, 0.0, sigma]))
        errs.append(
            np.radians(angle_deg(fit_normal_lsa(pts, [0, 0, 0], n_true, 16.0).normal, n_true))
        )
    predicted = np.sqrt(2) * sigma / (np.sqrt(400) * 15.0 / 2)  # two tilt axes
    rms = np.sqrt(np.mean(np.square(errs)))
    assert 0.8 * predicted < rms < 1.2 * predicted


def test_weighted_fit_removes_the_bias_of_anisotropic_noise():
    """On the plate's tilted face the scanner's depth-heavy noise biases the plain LSA normal
    toward the viewing axis; the noise-weighted fit (the ML plane) is unbiased: its mean over
    100 draws lies within 4 standard errors of the truth. (The selection ball is wide here so
    that only the estimators differ.)"""
    rng = np.random.default_rng(1)
    n_true = np.array([0.62, 0.62, -0.48])  # the plate's face as the scanner sees it (S)
    n_true /= np.linalg.norm(n_true)
    lsa, weighted = [], []
    for _ in range(100):
        pts = _plane_points(n_true, 300, 15.0, rng, NOISE)
        lsa.append(fit_normal_lsa(pts, [0, 0, 0], n_true, 40.0).normal)
        weighted.append(fit_normal_lsa(pts, [0, 0, 0], n_true, 40.0, noise_mm=NOISE).normal)
    bias_lsa = angle_deg(np.mean(lsa, axis=0), n_true)
    bias_w = angle_deg(np.mean(weighted, axis=0), n_true)
    rms_w = np.sqrt(np.mean([angle_deg(w, n_true) ** 2 for w in weighted]))
    assert bias_w < 4 * rms_w / np.sqrt(100)
    assert bias_lsa > 5 * bias_w


def test_normal_of_a_curved_surface():
    """A sphere of radius 300 mm: the plane fit of a cap around a point recovers the radial
    normal within the bound of its noise (the cap's symmetry leaves no bias)."""
    rng = np.random.default_rng(2)
    centre = np.array([0.0, 0.0, -300.0])
    errs = []
    for _ in range(50):
        xy = rng.uniform(-20.0, 20.0, (600, 2))
        d = np.column_stack([xy / 300.0, np.ones(600)])
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        pts = centre + 300.0 * d
        pts += rng.normal(size=pts.shape) * 0.3
        fit = fit_normal_lsa(pts, [0.0, 0.0, 0.0], [0, 0, 1], 15.0)
        errs.append(angle_deg(fit.normal, [0.0, 0.0, 1.0]))
    assert np.mean(errs) < 1.0


def test_a_target_the_scan_does_not_see_is_an_error():
    rng = np.random.default_rng(3)
    pts = _plane_points(np.array([0.0, 0.0, 1.0]), 100, 15.0, rng, np.zeros(3))
    with pytest.raises(ValueError, match="does not see the target"):
        fit_normal_lsa(pts, [100.0, 0.0, 0.0], [0, 0, 1])
    with pytest.raises(ValueError, match="faces away"):
        fit_normal_lsa(pts, [0.0, 0.0, 0.0], [0, 0, 1], viewpoint=[0.0, 0.0, -1000.0])


def test_locate_target_carries_eq7_and_maps_normals_of_an_affine_calibration():
    part = load_part("box")
    T = make_transform(np.eye(3), [0.0, 0.0, 900.0])
    pts = _plane_points(np.array([0.0, 0.0, 1.0]), 500, 20.0, np.random.default_rng(4), np.zeros(3))
    pts += T[:3, :3] @ part.target_in_model + T[:3, 3]
    # a general affine calibration (scale, shear, translation): a normal maps by A^-T, which
    # here differs from A n by several degrees, so a wrong mapping cannot pass
    affine = np.eye(4)
    affine[:3, :3] = [[1.0, 0.2, 0.1], [0.0, 1.5, 0.3], [0.1, 0.0, 0.8]]
    affine[:3, 3] = [250.0, -40.0, 30.0]
    A = affine[:3, :3]
    target = locate_target(part, T, pts, affine, viewpoint=[0.0, 0.0, 2000.0])
    np.testing.assert_allclose(
        target.target_in_scanner, T[:3, :3] @ part.target_in_model + T[:3, 3]
    )
    n_scan = target.normal_in_scanner
    expected = np.linalg.solve(A.T, n_scan)
    expected /= np.linalg.norm(expected)
    wrong = A @ n_scan / np.linalg.norm(A @ n_scan)
    assert np.degrees(np.arccos(np.clip(expected @ wrong, -1, 1))) > 5.0
    np.testing.assert_allclose(target.normal_in_robot, expected, atol=1e-9)  # A^-T n
    np.testing.assert_allclose(
        target.target_in_robot, A @ target.target_in_scanner + affine[:3, 3], atol=1e-9
    )
    tilted = locate_target(
        part,
        T,
        pts,
        make_transform(np.diag([1.0, 1.0, 1.0]), [0, 0, 0]),
        normal="model",
        viewpoint=[0.0, 0.0, 2000.0],
    )
    assert tilted.normal_source == "model"
    with pytest.raises(ValueError, match="normal must be"):
        locate_target(part, T, pts, affine, normal="best")
