"""Scanner-to-robot calibration (Section 2 of the paper, Eqs. (1)-(5)) and better fits beside it.

The robot moves its end effector to N positions ``p_in_robot`` (R_P_i); the
scanner measures the same positions ``q_in_scanner`` (S_Q_i). Three fits of
``scanner2robot`` (R_T_S) are offered:

``lsa``
    the paper's homogeneous least squares, Eqs. (1)-(5): an affine 3x4 fit.
``rigid``
    a rotation and a translation (Kabsch/Umeyama, through SciPy's Wahba solver).
``weighted``
    the maximum-likelihood rigid fit under the scanner's anisotropic noise
    (worse in depth), with the per-axis noise given or estimated from the data.

Residuals are defined as in the paper: end-effector position minus the
transformed scanned position, ``p_in_robot - scanner2robot * q_in_scanner``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from iiir.frames import (
    apply_transform,
    check_points,
    check_transform,
    make_transform,
    nearest_rotation,
    skew,
)
from iiir.io import read_json, read_numeric_csv, write_json, write_numeric_csv

PAIR_COLUMNS = ("robot_x", "robot_y", "robot_z", "scanner_x", "scanner_y", "scanner_z")
FitMethod = Literal["lsa", "rigid", "weighted"]
METHODS: tuple[str, ...] = get_args(FitMethod)
#: Minimum number of pairs each method needs.
MIN_PAIRS = {"lsa": 4, "rigid": 3, "weighted": 4}
#: Relative singular-value threshold below which the points are called degenerate.
DEGENERACY_TOL = 1e-6

Fit = Callable[[np.ndarray, np.ndarray], np.ndarray]


# --------------------------------------------------------------------------- inputs


def _check_pairs(p_in_robot, q_in_scanner, method: str) -> tuple[np.ndarray, np.ndarray]:
    p = check_points(p_in_robot, "p_in_robot")
    q = check_points(q_in_scanner, "q_in_scanner")
    if len(p) != len(q):
        raise ValueError(f"p_in_robot has {len(p)} rows but q_in_scanner has {len(q)}")
    need = MIN_PAIRS[method]
    if len(p) < need:
        raise ValueError(f"method {method} needs at least {need} calibration pairs, got {len(p)}")
    return p, q


def _spread(points: np.ndarray) -> np.ndarray:
    """Singular values of the centred points, largest first, relative to the largest."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return s / s[0] if s[0] > 0 else np.zeros(3)


def check_not_coplanar(q_in_scanner: np.ndarray) -> None:
    """Raise ``ValueError`` if the points are coplanar: Eq. (5)'s Omega^T Omega is singular."""
    if _spread(q_in_scanner)[2] < DEGENERACY_TOL:
        raise ValueError(
            "calibration points are coplanar: the affine LSA fit (Eqs. (1)-(5)) is undetermined"
        )


def check_not_collinear(q_in_scanner: np.ndarray) -> None:
    """Raise ``ValueError`` if the points are collinear: a rotation about their line is free."""
    if _spread(q_in_scanner)[1] < DEGENERACY_TOL:
        raise ValueError("calibration points are collinear: the rigid fit is undetermined")


# --------------------------------------------------------------------------- the fits


def fit_scanner2robot_lsa(p_in_robot: np.ndarray, q_in_scanner: np.ndarray) -> np.ndarray:
    """Homogeneous least-squares fit of the scanner-to-robot transform.

    Implements Eqs. (1)-(5): with Omega the (N, 4) matrix of homogeneous
    scanned positions [S_Q_i, 1] and omega_p the p-th coordinates of the
    end-effector positions, tau_p = (Omega^T Omega)^-1 Omega^T omega_p gives
    row p of R_T_S. The three rows are solved by one least-squares call over
    the stacked right-hand sides [omega_1 omega_2 omega_3]. The result is
    affine (12 free numbers), not necessarily a rotation.

    Parameters
    ----------
    p_in_robot : array, shape (N, 3)   end-effector positions in R (mm), N >= 4
    q_in_scanner : array, shape (N, 3) the same positions measured in S (mm)

    Returns
    -------
    scanner2robot : array, shape (4, 4)
    """
    p, q = _check_pairs(p_in_robot, q_in_scanner, "lsa")
    check_not_coplanar(q)
    omega_matrix = np.hstack([q, np.ones((len(q), 1))])  # Omega, Eq. (4)
    tau, *_ = np.linalg.lstsq(omega_matrix, p, rcond=None)  # (4, 3): tau_1 tau_2 tau_3
    T = np.eye(4)
    T[:3, :] = tau.T
    return T


def fit_scanner2robot_rigid(p_in_robot: np.ndarray, q_in_scanner: np.ndarray) -> np.ndarray:
    """Rigid least-squares fit (Kabsch/Umeyama without scale) of scanner2robot.

    Minimises sum_i |p_i - (R q_i + t)|^2 over rotations R and translations t:
    the rotation aligns the centred point sets (SciPy's Wahba solver,
    ``Rotation.align_vectors``), the translation matches the centroids.

    Parameters
    ----------
    p_in_robot : array, shape (N, 3)   end-effector positions in R (mm), N >= 3
    q_in_scanner : array, shape (N, 3) the same positions measured in S (mm)

    Returns
    -------
    scanner2robot : array, shape (4, 4), a proper rigid transform
    """
    p, q = _check_pairs(p_in_robot, q_in_scanner, "rigid")
    check_not_collinear(q)
    p0, q0 = p.mean(axis=0), q.mean(axis=0)
    rotation, _ = Rotation.align_vectors(p - p0, q - q0)
    R = rotation.as_matrix()
    return make_transform(R, p0 - R @ q0)


def _whitened_residuals(x, R0, p, q, sigma):
    """e_i = (R^T (p_i - t) - q_i) / sigma with R = R0 exp([x[:3]]_x), t = x[3:]."""
    R = R0 @ Rotation.from_rotvec(x[:3]).as_matrix()
    return (((p - x[3:]) @ R) - q) / sigma


def _jacobian(x, R0, p, q, sigma):
    """Jacobian (N*3, 6) of :func:`_whitened_residuals`, exact at x[:3] = 0.

    With R = R0 exp([d]_x), R^T (p - t) ~ (I - [d]_x) u for u = R0^T (p - t),
    so de/dd = [u]_x and de/dt = -R^T. Away from d = 0 it is the first-order
    approximation that Levenberg-Marquardt needs; covariances are evaluated
    at d = 0 (see :func:`weighted_fit_covariance`).
    """
    R = R0 @ Rotation.from_rotvec(x[:3]).as_matrix()
    u = (p - x[3:]) @ R  # the measured points as the current transform predicts them, in S
    J = np.empty((len(p), 3, 6))
    J[:, :, :3] = skew(u)
    J[:, :, 3:] = -R.T
    return (J / sigma[None, :, None]).reshape(-1, 6)


def _weighted_fit_given_noise(p, q, sigma, start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MLE rigid fit for fixed per-axis scanner noise; returns (T, whitened Jacobian)."""
    R0 = start[:3, :3]
    x0 = np.concatenate([np.zeros(3), start[:3, 3]])
    sol = least_squares(
        lambda x: _whitened_residuals(x, R0, p, q, sigma).ravel(),
        x0,
        jac=lambda x: _jacobian(x, R0, p, q, sigma),
        method="lm",
        xtol=1e-12,
        ftol=1e-12,
    )
    R = R0 @ Rotation.from_rotvec(sol.x[:3]).as_matrix()
    return make_transform(R, sol.x[3:]), sol.jac


def estimate_scanner_noise(
    p_in_robot: np.ndarray, q_in_scanner: np.ndarray, scanner2robot: np.ndarray
) -> np.ndarray:
    """Per-axis scanner noise (mm, in S) from the residuals of a rigid fit.

    The residuals are mapped into S (R^T (p - t) - q), and each axis' RMS is
    corrected for the 6 fitted parameters spread over the 3 axes (N - 2
    degrees of freedom per axis).
    """
    R, t = scanner2robot[:3, :3], scanner2robot[:3, 3]
    r_in_scanner = (p_in_robot - t) @ R - q_in_scanner
    dof = max(len(p_in_robot) - 2, 1)
    return np.sqrt(np.sum(r_in_scanner**2, axis=0) / dof)


def parse_noise(text: str) -> np.ndarray:
    """Parse ``SX,SY,SZ`` (mm, positive) as given on the command line."""
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(f"--noise must be three numbers SX,SY,SZ (mm), got {text!r}") from None
    if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise ValueError(f"--noise must be three positive numbers SX,SY,SZ (mm), got {text!r}")
    return values


def fit_scanner2robot_weighted(
    p_in_robot: np.ndarray,
    q_in_scanner: np.ndarray,
    noise_mm: np.ndarray | None = None,
    n_iter: int = 5,
) -> np.ndarray:
    """Rigid fit weighted by the scanner's anisotropic noise (maximum likelihood).

    The scanner measures q_i = R^T (p_i - t) + e_i with e_i ~ N(0, diag(sigma^2))
    in S; the fit minimises sum_i |(R^T (p_i - t) - q_i) / sigma|^2 with
    Levenberg-Marquardt, started from the rigid fit. When ``noise_mm`` is None
    the per-axis sigma is estimated from the residuals and the fit repeated
    (``n_iter`` rounds of iterative reweighting).

    Parameters
    ----------
    p_in_robot : array, shape (N, 3)   end-effector positions in R (mm), N >= 4
    q_in_scanner : array, shape (N, 3) the same positions measured in S (mm)
    noise_mm : array, shape (3,), optional  per-axis noise std in S (mm)

    Returns
    -------
    scanner2robot : array, shape (4, 4), a proper rigid transform
    """
    p, q = _check_pairs(p_in_robot, q_in_scanner, "weighted")
    check_not_collinear(q)
    T = fit_scanner2robot_rigid(p, q)
    if noise_mm is not None:
        sigma = np.asarray(noise_mm, dtype=float)
        if sigma.shape != (3,) or np.any(~np.isfinite(sigma)) or np.any(sigma <= 0):
            raise ValueError("noise_mm must be three positive numbers (mm)")
        return _weighted_fit_given_noise(p, q, sigma, T)[0]
    for _ in range(n_iter):
        sigma = np.maximum(estimate_scanner_noise(p, q, T), 1e-9)
        T = _weighted_fit_given_noise(p, q, sigma, T)[0]
    return T


FITS: dict[str, Fit] = {
    "lsa": fit_scanner2robot_lsa,
    "rigid": fit_scanner2robot_rigid,
    "weighted": fit_scanner2robot_weighted,
}


def get_fit(method: str, noise_mm: np.ndarray | None = None) -> Fit:
    """The fit function ``f(p_in_robot, q_in_scanner) -> scanner2robot`` of a method."""
    if method not in FITS:
        raise ValueError(f"unknown calibration method {method!r}; choose one of {', '.join(FITS)}")
    if method == "weighted" and noise_mm is not None:
        return lambda p, q: fit_scanner2robot_weighted(p, q, noise_mm)
    return FITS[method]


# --------------------------------------------------------------------------- residuals


def residuals(p_in_robot: np.ndarray, q_in_scanner: np.ndarray, scanner2robot: np.ndarray):
    """Residuals as the paper defines them: R_P_i - R_T_S S_Q_i, shape (N, 3), mm."""
    return p_in_robot - apply_transform(scanner2robot, q_in_scanner)


def residual_statistics(res: np.ndarray) -> dict[str, dict[str, float]]:
    """Table 1's statistics of (N, 3) residuals: mean and std of X, Y, Z and Euclidean errors.

    Standard deviations are sample standard deviations (ddof = 1).
    """
    res = np.asarray(res, dtype=float)
    eucl = np.linalg.norm(res, axis=1)
    ddof = 1 if len(res) > 1 else 0
    out = {
        axis: {"mean": float(res[:, i].mean()), "std": float(res[:, i].std(ddof=ddof))}
        for i, axis in enumerate("xyz")
    }
    out["euclidean"] = {"mean": float(eucl.mean()), "std": float(eucl.std(ddof=ddof))}
    return out


def affine_distortion(scanner2robot: np.ndarray) -> dict[str, Any]:
    """How far an affine fit is from a rotation, by polar decomposition A = U P.

    Returns the scale factors (eigenvalues of the stretch P), the largest
    shear (largest off-diagonal of P in the scanner axes), and the nearest
    rotation U. A rigid transform gives scales 1 and shear 0.
    """
    U, P = nearest_rotation(scanner2robot[:3, :3])
    scales = np.linalg.eigvalsh(P)
    return {
        "scales": scales.tolist(),
        "max_scale_error": float(np.max(np.abs(scales - 1.0))),
        "max_shear": float(np.max(np.abs(P - np.diag(np.diag(P))))),
        "nearest_rotation": U.tolist(),
    }


# --------------------------------------------------------------------------- errors and bounds


def inspection_grid(lo: np.ndarray, hi: np.ndarray, n_per_axis: int = 9) -> np.ndarray:
    """A regular (n^3, 3) grid of points filling the box [lo, hi]."""
    axes = [np.linspace(lo[i], hi[i], n_per_axis) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def transformation_error(
    estimated: np.ndarray, truth: np.ndarray, points_in_scanner: np.ndarray
) -> np.ndarray:
    """|T_est x - T_true x| (mm) at each point x in S: what a wrong calibration costs there."""
    return np.linalg.norm(
        apply_transform(estimated, points_in_scanner) - apply_transform(truth, points_in_scanner),
        axis=1,
    )


def error_summary(errors: np.ndarray) -> dict[str, float]:
    """Mean, RMS and maximum of a set of error magnitudes."""
    e = np.asarray(errors, dtype=float)
    return {"mean": float(e.mean()), "rms": float(np.sqrt(np.mean(e**2))), "max": float(e.max())}


def _fisher_information(q_in_scanner, scanner2robot, noise_mm) -> np.ndarray:
    sigma = np.asarray(noise_mm, dtype=float)
    R, t = scanner2robot[:3, :3], scanner2robot[:3, 3]
    p = apply_transform(scanner2robot, q_in_scanner)
    J = _jacobian(np.concatenate([np.zeros(3), t]), R, p, q_in_scanner, sigma)
    return J.T @ J


def weighted_fit_covariance(
    p_in_robot: np.ndarray,
    q_in_scanner: np.ndarray,
    scanner2robot: np.ndarray,
    noise_mm: np.ndarray,
) -> np.ndarray:
    """Analytic 6x6 covariance of the weighted fit, (J^T J)^-1 of the whitened residuals.

    Parameters are (d_x, d_y, d_z, t_x, t_y, t_z): a rotation vector (rad) in
    S applied on the right, R = R_hat exp([d]_x), and the translation (mm).
    """
    p = check_points(p_in_robot)
    R, t = scanner2robot[:3, :3], scanner2robot[:3, 3]
    J = _jacobian(np.concatenate([np.zeros(3), t]), R, p, q_in_scanner, np.asarray(noise_mm))
    return np.linalg.inv(J.T @ J)


def cramer_rao_covariance(
    q_true_in_scanner: np.ndarray, scanner2robot: np.ndarray, noise_mm: np.ndarray
) -> np.ndarray:
    """Cramer-Rao bound (6x6) on any unbiased estimate of scanner2robot.

    For Gaussian scanner noise diag(sigma^2) in S, the Fisher information is
    sum_i J_i^T Sigma^-1 J_i with J_i = [[q_i]_x, -R^T] evaluated at the true
    transform and positions; parameters as in :func:`weighted_fit_covariance`.
    """
    return np.linalg.inv(_fisher_information(q_true_in_scanner, scanner2robot, noise_mm))


def point_error_from_covariance(
    covariance: np.ndarray, scanner2robot: np.ndarray, points_in_scanner: np.ndarray
) -> np.ndarray:
    """RMS position error (mm) at each point implied by a 6x6 transform covariance.

    x = R exp([d]_x) q + t gives dx = -R [q]_x d + dt, so E|dx|^2 = tr(J C J^T)
    with J = [-R [q]_x, I].
    """
    R = scanner2robot[:3, :3]
    J = np.concatenate(
        [
            -R[None] @ skew(points_in_scanner),
            np.broadcast_to(np.eye(3), (len(points_in_scanner), 3, 3)),
        ],
        axis=2,
    )
    return np.sqrt(np.einsum("nij,jk,nik->n", J, covariance, J))


def transform_deviation(transform: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The 6-vector (d, dt) from ``reference`` to ``transform``: R = R_ref exp([d]_x).

    An affine transform is first projected onto its nearest rotation (polar
    decomposition), so that LSA fits can be compared on the same footing.
    """
    R = nearest_rotation(transform[:3, :3])[0]
    R_ref = nearest_rotation(reference[:3, :3])[0]
    d = Rotation.from_matrix(R_ref.T @ R).as_rotvec()
    return np.concatenate([d, transform[:3, 3] - reference[:3, 3]])


def bootstrap_transforms(
    fit: Fit, p_in_robot: np.ndarray, q_in_scanner: np.ndarray, n_boot: int = 200, seed: int = 0
) -> np.ndarray:
    """Refit on ``n_boot`` resamples (with replacement) of the pairs: (n_boot, 4, 4).

    A resample that happens to be degenerate is drawn again.
    """
    rng = np.random.default_rng(seed)
    n = len(p_in_robot)
    out = []
    while len(out) < n_boot:
        idx = rng.integers(0, n, n)
        try:
            out.append(fit(p_in_robot[idx], q_in_scanner[idx]))
        except ValueError:
            continue
    return np.asarray(out)


def bootstrap_covariance(transforms: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """6x6 covariance of bootstrap fits about ``reference`` (see :func:`transform_deviation`)."""
    dev = np.asarray([transform_deviation(T, reference) for T in transforms])
    return np.cov(dev, rowvar=False)


def bootstrap_point_error(
    transforms: np.ndarray, reference: np.ndarray, points_in_scanner: np.ndarray
) -> np.ndarray:
    """RMS over bootstrap fits of |T_b x - T_ref x| at each point (mm): the fit's own spread."""
    sq = [transformation_error(T, reference, points_in_scanner) ** 2 for T in transforms]
    return np.sqrt(np.mean(sq, axis=0))


def cross_validate(
    fit: Fit, p_in_robot: np.ndarray, q_in_scanner: np.ndarray, folds: int = 10, seed: int = 0
) -> dict[str, float]:
    """K-fold cross-validation: Euclidean error on held-out pairs (mm).

    Each pair is predicted by a fit that did not see it; the mean and RMS of
    those held-out errors say how the calibration does on new points, which
    the in-sample residuals understate.
    """
    n = len(p_in_robot)
    folds = min(folds, n)
    order = np.random.default_rng(seed).permutation(n)
    errors = np.empty(n)
    for k in range(folds):
        test = order[k::folds]
        train = np.setdiff1d(order, test)
        T = fit(p_in_robot[train], q_in_scanner[train])
        errors[test] = np.linalg.norm(residuals(p_in_robot[test], q_in_scanner[test], T), axis=1)
    return {
        "folds": folds,
        "mean_mm": float(errors.mean()),
        "rmse_mm": float(np.sqrt(np.mean(errors**2))),
        "max_mm": float(errors.max()),
    }


# --------------------------------------------------------------------------- the result


@dataclass(frozen=True)
class Calibration:
    """A fitted scanner-to-robot calibration and what is known of its quality.

    ``covariance`` is over (d_x, d_y, d_z [rad], t_x, t_y, t_z [mm]), see
    :func:`transform_deviation`; ``predicted_error_mm`` is the RMS position
    error the fit's own uncertainty implies over the calibration volume.
    """

    method: str
    scanner2robot: np.ndarray
    n: int
    residuals_mm: dict[str, dict[str, float]]
    noise_mm: list[float] | None = None
    noise_estimated: bool | None = None
    covariance: np.ndarray | None = None
    covariance_source: str | None = None
    predicted_error_mm: dict[str, float] | None = None
    cross_validation: dict[str, float] | None = None
    affine: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form written by ``iiir calibrate``."""
        out: dict[str, Any] = {
            "method": self.method,
            "n": self.n,
            "scanner2robot": np.asarray(self.scanner2robot).tolist(),
            "residuals_mm": self.residuals_mm,
        }
        if self.noise_mm is not None:
            out["noise_mm"] = {"sx_sy_sz": list(self.noise_mm), "estimated": self.noise_estimated}
        if self.covariance is not None:
            cov = np.asarray(self.covariance)
            out["uncertainty"] = {
                "parameters": ["dx_rad", "dy_rad", "dz_rad", "tx_mm", "ty_mm", "tz_mm"],
                "covariance": cov.tolist(),
                "std": np.sqrt(np.diag(cov)).tolist(),
                "source": self.covariance_source,
                "predicted_error_mm": self.predicted_error_mm,
            }
        if self.cross_validation is not None:
            out["cross_validation"] = self.cross_validation
        if self.affine is not None:
            out["affine_distortion"] = self.affine
        out.update(self.extra)
        return out

    def save(self, path: str | Path) -> Path:
        """Write the JSON form atomically."""
        return write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any], what: str = "calibration") -> Calibration:
        """Rebuild from the JSON form, validating the transform."""
        if not isinstance(data, dict) or "scanner2robot" not in data:
            raise ValueError(f"{what} has no 'scanner2robot' field")
        T = check_transform(data["scanner2robot"], f"{what} scanner2robot")
        unc = data.get("uncertainty") or {}
        noise = data.get("noise_mm") or {}
        return cls(
            method=str(data.get("method", "unknown")),
            scanner2robot=T,
            n=int(data.get("n", 0)),
            residuals_mm=data.get("residuals_mm", {}),
            noise_mm=noise.get("sx_sy_sz"),
            noise_estimated=noise.get("estimated"),
            covariance=np.asarray(unc["covariance"]) if "covariance" in unc else None,
            covariance_source=unc.get("source"),
            predicted_error_mm=unc.get("predicted_error_mm"),
            cross_validation=data.get("cross_validation"),
            affine=data.get("affine_distortion"),
        )

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration JSON file (as written by :meth:`save` or ``iiir calibrate``)."""
        return cls.from_dict(read_json(path, "calibration file"), f"calibration file {path}")


def calibrate(
    p_in_robot: np.ndarray,
    q_in_scanner: np.ndarray,
    method: str = "lsa",
    noise_mm: np.ndarray | None = None,
    n_boot: int = 200,
    folds: int = 10,
    seed: int = 0,
) -> Calibration:
    """Fit scanner2robot with ``method`` and measure how good the fit is.

    Beside the fit and Table 1's residual statistics this gives the
    covariance of the transform (bootstrap over the pairs, ``n_boot``
    resamples; 0 skips it), the RMS error that covariance implies over the
    box the scanned points span, a ``folds``-fold cross-validation, and, for
    the affine LSA fit, its distance from a rotation.
    """
    if method not in FITS:
        raise ValueError(f"unknown calibration method {method!r}; choose one of {', '.join(FITS)}")
    p, q = _check_pairs(p_in_robot, q_in_scanner, method)
    fit = get_fit(method, noise_mm)
    T = fit(p, q)
    stats = residual_statistics(residuals(p, q, T))
    noise, estimated = None, None
    if method == "weighted":
        estimated = noise_mm is None
        noise = (estimate_scanner_noise(p, q, T) if estimated else np.asarray(noise_mm)).tolist()
    cov, source, predicted = None, None, None
    grid = inspection_grid(q.min(axis=0), q.max(axis=0), 5)
    if n_boot > 0:
        boots = bootstrap_transforms(fit, p, q, n_boot, seed)
        cov, source = bootstrap_covariance(boots, T), f"bootstrap ({n_boot} resamples)"
        spread = bootstrap_point_error(boots, T, grid)
        predicted = error_summary(spread)
    elif method == "weighted":
        cov, source = weighted_fit_covariance(p, q, T, np.asarray(noise)), "analytic"
        spread = point_error_from_covariance(cov, T, grid)
        predicted = error_summary(spread)
    cv = None
    if folds >= 2 and len(p) >= 2 * MIN_PAIRS[method]:
        cv = cross_validate(fit, p, q, folds, seed)
    return Calibration(
        method=method,
        scanner2robot=T,
        n=len(p),
        residuals_mm=stats,
        noise_mm=noise,
        noise_estimated=estimated,
        covariance=cov,
        covariance_source=source,
        predicted_error_mm=predicted,
        cross_validation=cv,
        affine=affine_distortion(T) if method == "lsa" else None,
    )


# --------------------------------------------------------------------------- files


def read_pairs(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a calibration pairs CSV with the header of :data:`PAIR_COLUMNS` (mm)."""
    data = read_numeric_csv(path, PAIR_COLUMNS, "calibration pairs file")
    if len(data) == 0:
        raise ValueError(f"calibration pairs file {path} has no data rows")
    return data[:, :3], data[:, 3:]


def write_pairs(path: str | Path, p_in_robot: np.ndarray, q_in_scanner: np.ndarray) -> Path:
    """Write calibration pairs in the CSV form :func:`read_pairs` reads."""
    return write_numeric_csv(path, PAIR_COLUMNS, np.hstack([p_in_robot, q_in_scanner]))


# --------------------------------------------------------------------------- the twin


# --------------------------------------------------------------------------- studies
