"""Ground-truth tests of Section 2: known transform, the twin's noise, recovery within the bound."""

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from iiir import paper
from iiir.frames import apply_transform, make_transform
from iiir.inspect import calibration as cal
from iiir.twin import calibration as calib_twin


@pytest.fixture(scope="module")
def twin():
    return calib_twin.CalibrationTwin()


def _noise_free(twin, n=50, seed=0):
    q = twin.positions_in_scanner(n, seed, "random")
    return apply_transform(twin.scanner2robot, q), q


@pytest.mark.parametrize("method", cal.METHODS)
def test_noise_free_data_recover_the_transform_exactly(twin, method):
    p, q = _noise_free(twin)
    T = cal.get_fit(method, np.ones(3) if method == "weighted" else None)(p, q)
    np.testing.assert_allclose(T, twin.scanner2robot, atol=1e-8)


def test_lsa_recovers_an_affine_map_exactly(rng):
    A = np.eye(4)
    A[:3, :3] = Rotation.random(random_state=5).as_matrix() @ np.diag([1.02, 0.97, 1.0])
    A[0, 1] += 0.01  # shear
    A[:3, 3] = [10.0, -20.0, 30.0]
    q = rng.uniform(-100, 100, (30, 3))
    T = cal.fit_scanner2robot_lsa(apply_transform(A, q), q)
    np.testing.assert_allclose(T, A, atol=1e-10)
    d = cal.affine_distortion(T)
    assert d["max_scale_error"] > 0.01 and d["max_shear"] > 1e-3


def test_rigid_fit_has_no_affine_distortion(twin):
    p, q, _ = twin.simulate(100, seed=3)
    d = cal.affine_distortion(cal.fit_scanner2robot_rigid(p, q))
    assert d["max_scale_error"] < 1e-12 and d["max_shear"] < 1e-12


def test_consistency_the_noise_set_from_table1_gives_table1_back(twin):
    """A consistency check, not a reproduction: the twin's scanner noise was set from Table 1
    (SUMMARY.md marks those rows `fitted`), so this checks only that the setting and
    the residual statistics agree: averaged over 40 experiments the LSA residual std of each
    axis matches Table 1. One experiment's std has relative spread 1/sqrt(2(N-4)) = 7 %, the
    average of 40 about 1.1 %; allow 4.5 % (4 standard errors)."""
    spread = calib_twin.residual_statistics_spread(twin, 100, 40, "lsa", seed=77)
    for key in ("x", "y", "z"):
        assert spread[key]["std"].mean() == pytest.approx(paper.TABLE1[key]["std"], rel=0.045)
        # LSA with an intercept leaves residuals of zero mean, as the paper's ~1e-4 values show
        assert np.max(np.abs(spread[key]["mean"])) < 1e-9
    assert spread["euclidean"]["mean"].mean() == pytest.approx(2.0041, rel=0.045)


def test_weighted_fit_error_is_chi_square_under_its_cramer_rao_covariance(twin):
    """With the true noise, the weighted fit's 6-dof error, whitened by the Cramer-Rao
    covariance, is chi-square with 6 dof: check the mean over 60 draws (expected 6, standard
    error sqrt(12/60) = 0.45) lies within 4 standard errors."""
    sigma = twin.noise_covariance_in_scanner()
    m2 = []
    for k in range(60):
        p, q, q_true = twin.simulate(100, seed=500 + 2 * k)
        T = cal.fit_scanner2robot_weighted(p, q, sigma)
        C = cal.cramer_rao_covariance(q_true, twin.scanner2robot, sigma)
        d = cal.transform_deviation(T, twin.scanner2robot)
        m2.append(d @ np.linalg.solve(C, d))
    assert abs(np.mean(m2) - 6.0) < 4 * np.sqrt(12 / 60)
    assert max(m2) < stats.chi2.ppf(1 - 1e-4, 6)


def test_method_ranking_and_efficiency(twin):
    """Over 40 draws, weighted reaches the Cramer-Rao bound (MSE ratio within the Monte Carlo
    error) and beats rigid, which beats the affine LSA."""
    study = calib_twin.error_study(twin, 100, 40, seed=900)
    mse = {k: np.mean(v**2) for k, v in study.items()}
    assert 0.8 < mse["weighted"] / mse["crb"] < 1.25
    assert mse["weighted"] < mse["rigid"] < mse["lsa"]


def test_estimated_noise_matches_the_truth(twin):
    """Per-axis sigma from one N=100 fit has relative spread about 7 %; over 10 draws, 2.3 %."""
    est = []
    for k in range(10):
        p, q, _ = twin.simulate(100, seed=40 + 2 * k)
        T = cal.fit_scanner2robot_weighted(p, q)
        est.append(cal.estimate_scanner_noise(p, q, T))
    np.testing.assert_allclose(
        np.mean(est, axis=0), twin.noise_covariance_in_scanner(), rtol=4 * 0.023
    )


def test_analytic_and_bootstrap_covariances_agree(twin):
    p, q, _ = twin.simulate(100, seed=11)
    sigma = twin.noise_covariance_in_scanner()
    T = cal.fit_scanner2robot_weighted(p, q, sigma)
    analytic = cal.weighted_fit_covariance(p, q, T, sigma)
    boots = cal.bootstrap_transforms(cal.get_fit("weighted", sigma), p, q, 300, seed=1)
    boot = cal.bootstrap_covariance(boots, T)
    # a variance from 300 resamples has relative standard error sqrt(2/300) = 8 %
    np.testing.assert_allclose(np.diag(boot), np.diag(analytic), rtol=0.35)
    grid = twin.grid(5)
    predicted = cal.point_error_from_covariance(analytic, T, grid)
    spread = cal.bootstrap_point_error(boots, T, grid)
    np.testing.assert_allclose(spread, predicted, rtol=0.25)


def test_cross_validation_is_worse_than_in_sample(twin):
    p, q, _ = twin.simulate(100, seed=21)
    c = cal.calibrate(p, q, "lsa", n_boot=0)
    in_sample = np.sqrt(np.mean(np.linalg.norm(cal.residuals(p, q, c.scanner2robot), axis=1) ** 2))
    # held-out MSE ~ sigma^2 (1 + 4/N) against in-sample sigma^2 (1 - 4/N)
    assert c.cross_validation["rmse_mm"] > in_sample
    assert c.cross_validation["rmse_mm"] < 1.1 * in_sample


def test_calibrate_reports_everything_and_round_trips(tmp_path, twin):
    p, q, _ = twin.simulate(100, seed=5)
    c = cal.calibrate(p, q, "weighted", n_boot=20)
    assert c.noise_estimated is True and len(c.noise_mm) == 3
    assert c.covariance.shape == (6, 6)
    back = cal.Calibration.load(c.save(tmp_path / "cal.json"))
    np.testing.assert_allclose(back.scanner2robot, c.scanner2robot)
    np.testing.assert_allclose(back.covariance, c.covariance)
    assert back.residuals_mm == c.residuals_mm


def test_coplanar_and_collinear_points_are_rejected(rng):
    xy = rng.uniform(-100, 100, (20, 2))
    coplanar = np.column_stack([xy, np.full(20, 5.0)])
    T = make_transform(Rotation.random(random_state=2), [1, 2, 3])
    with pytest.raises(ValueError, match="coplanar"):
        cal.fit_scanner2robot_lsa(apply_transform(T, coplanar), coplanar)
    # a rigid fit is still determined by coplanar points
    np.testing.assert_allclose(
        cal.fit_scanner2robot_rigid(apply_transform(T, coplanar), coplanar), T, atol=1e-9
    )
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0])
    for method in ("rigid", "weighted"):
        with pytest.raises(ValueError, match="collinear"):
            cal.get_fit(method)(apply_transform(T, line), line)


def test_bad_inputs_are_named():
    q = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError, match="at least 4"):
        cal.fit_scanner2robot_lsa(q[:3], q[:3])
    with pytest.raises(ValueError, match="rows"):
        cal.fit_scanner2robot_rigid(q, q[:5])
    bad = q.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        cal.fit_scanner2robot_lsa(bad, q)
    with pytest.raises(ValueError, match="unknown calibration method"):
        cal.calibrate(q, q, "magic")
    with pytest.raises(ValueError, match="positive"):
        cal.parse_noise("1,0,2")
    with pytest.raises(ValueError, match="three numbers"):
        cal.parse_noise("1,x,2")
