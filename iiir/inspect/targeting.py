"""Target, surface normal and camera pose (Section 3, Eqs. (6)-(8)).

The camera looks at the target point P_t along -n_t from the stand-off d:
P_c = P_t + d n_t (Eq. (6) on the model, Eq. (8) on the scan). Its full pose
follows OpenCV's camera convention (X right, Y down, Z the optical axis):
Z = -n_t, and the image X axis is a reference direction (by default the
belt's, +X of R) projected onto the image plane, so that the part moves
along the image rows as the belt runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh

from iiir.frames import check_points, check_transform, check_unit_vector, make_transform
from iiir.parts.library import camera_position


def camera_pose(
    target: np.ndarray,
    normal: np.ndarray,
    standoff_mm: float,
    roll_reference: np.ndarray = (1.0, 0.0, 0.0),
) -> np.ndarray:
    """``camera2<frame>``: the camera at P_t + d n_t looking along -n_t (Eqs. (6) and 8).

    Parameters
    ----------
    target : (3,) P_t in some frame (mm)
    normal : (3,) unit n_t in the same frame
    standoff_mm : d
    roll_reference : direction the image X axis follows, projected onto the image
        plane (default +X, the belt's direction in R)

    Returns
    -------
    (4, 4) camera pose in that frame, OpenCV axes.
    """
    t = check_points(target, "target")[0]
    n = check_unit_vector(normal, "normal", tol=1e-6)
    if not (np.isfinite(standoff_mm) and standoff_mm > 0):
        raise ValueError(f"stand-off must be a positive distance, got {standoff_mm}")
    z = -n
    ref = np.asarray(roll_reference, dtype=float)
    x = ref - (ref @ z) * z
    if np.linalg.norm(x) < 1e-6 * max(np.linalg.norm(ref), 1e-300):
        raise ValueError(
            "the roll reference is parallel to the normal: the image axes are undefined"
        )
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), camera_position(t, n, standoff_mm))


# --------------------------------------------------------------------------- the surface normal


#: Scan points within this distance of P'_t are used for its normal (mm).
NORMAL_RADIUS_MM = 20.0
#: Fewer scan points than this near P'_t: the scan does not see the target.
MIN_NORMAL_POINTS = 12


@dataclass(frozen=True)
class NormalFit:
    """A plane fitted to the scan points around the target: its unit normal and quality."""

    normal: np.ndarray  # unit, oriented like the reference normal
    centroid: np.ndarray
    n_points: int
    rms_mm: float  # RMS distance of the points from the plane
    method: str


def _near(points: np.ndarray, center: np.ndarray, radius_mm: float) -> np.ndarray:
    return points[np.linalg.norm(points - center, axis=1) <= radius_mm]


def fit_normal_lsa(
    points: np.ndarray,
    center: np.ndarray,
    reference_normal: np.ndarray,
    radius_mm: float = NORMAL_RADIUS_MM,
    noise_mm: np.ndarray | None = None,
    viewpoint: np.ndarray | None = None,
) -> NormalFit:
    """The surface normal n'_t near P'_t by least squares (the paper's LSA).

    The plane through the points within ``radius_mm`` of ``center`` that
    minimises the squared distances (total least squares: the normal is the
    scatter matrix's eigenvector of least eigenvalue), oriented to agree with
    ``reference_normal`` (the model's normal carried by the registration).
    With ``noise_mm`` (per-axis std of the scanner's noise, in the points'
    frame) the fit weights the distances by the noise along the normal, the
    maximum-likelihood plane for anisotropic noise: the generalised
    eigenproblem C n = lambda N n. It removes the tilt bias of plain LSA for
    a fixed set of points, but choosing the points by their (noisy) distance
    from P'_t biases the set itself, and on the twin's scans that costs the
    weighted fit more than it gains (notebook 03); the model's normal carried
    by the registration beats both.

    Raises ``ValueError`` when fewer than ``MIN_NORMAL_POINTS`` points lie
    near the target (the scan does not see it), or when the fitted surface
    faces away from ``viewpoint`` (the scanner cannot have seen it from there).
    """
    pts = check_points(points, "scan", min_count=1)
    c = check_points(center, "target")[0]
    ref = np.asarray(reference_normal, dtype=float)
    near = _near(pts, c, radius_mm)
    if len(near) < MIN_NORMAL_POINTS:
        raise ValueError(
            f"the scan does not see the target: {len(near)} points within {radius_mm:g} mm "
            f"of it (at least {MIN_NORMAL_POINTS} needed)"
        )
    mean = near.mean(axis=0)
    C = (near - mean).T @ (near - mean)
    if noise_mm is None:
        vals, vecs = np.linalg.eigh(C)
        method = "lsa"
    else:
        N = np.diag(np.asarray(noise_mm, dtype=float) ** 2)
        vals, vecs = eigh(C, N)
        method = "weighted"
    n = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
    if n @ ref < 0:
        n = -n
    if viewpoint is not None and n @ (np.asarray(viewpoint, dtype=float) - mean) <= 0:
        raise ValueError("the surface at the target faces away from the scanner")
    rms = float(np.sqrt(np.mean(((near - mean) @ n) ** 2)))
    return NormalFit(n, mean, len(near), rms, method)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors (deg)."""
    cos = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


@dataclass(frozen=True)
class Target:
    """The inspection target found in the scan and carried into the robot frame."""

    target_in_scanner: np.ndarray  # P'_t (Eq. (7))
    normal_in_scanner: np.ndarray  # n'_t (LSA fit, or the carried model normal)
    carried_normal_in_scanner: np.ndarray  # R_ICP n_t
    target_in_robot: np.ndarray
    normal_in_robot: np.ndarray
    standoff_mm: float
    fit: NormalFit | None
    normal_source: str  # "lsa", "weighted" or "model"
    image_x_in_robot: np.ndarray | None = None  # the part's roll reference, carried

    @property
    def camera_in_robot(self) -> np.ndarray:
        """P'_c = P'_t + d n'_t (Eq. (8)), in R (mm)."""
        return camera_position(self.target_in_robot, self.normal_in_robot, self.standoff_mm)

    def camera2robot(self, roll_reference=(1.0, 0.0, 0.0)) -> np.ndarray:
        """The camera's pose at the moment of the scan (t = 0), in R, OpenCV axes.

        The image X follows the part's own roll reference when its spec gives
        one, else ``roll_reference`` (the belt's direction).
        """
        ref = roll_reference if self.image_x_in_robot is None else self.image_x_in_robot
        return camera_pose(self.target_in_robot, self.normal_in_robot, self.standoff_mm, ref)

    @property
    def normal_disagreement_deg(self) -> float:
        """Angle between the fitted normal and the model's carried one (deg)."""
        return angle_deg(self.normal_in_scanner, self.carried_normal_in_scanner)


def locate_target(
    part,
    model2scanner: np.ndarray,
    scan_points: np.ndarray,
    scanner2robot: np.ndarray,
    normal: str = "lsa",
    radius_mm: float = NORMAL_RADIUS_MM,
    noise_mm: np.ndarray | None = None,
    viewpoint: np.ndarray | None = (0.0, 0.0, 0.0),
) -> Target:
    """P'_t = T_ICP P_t (Eq. (7)), the normal n'_t near it, both in S and in R.

    ``normal``: ``lsa`` (the paper's least-squares plane of the scan around
    P'_t), ``weighted`` (the same weighted by the scanner's anisotropic noise
    ``noise_mm``) or ``model`` (the model's normal carried by the registration).
    """
    from iiir.registration import carry_normal, carry_target

    if normal not in ("lsa", "weighted", "model"):
        raise ValueError(f"normal must be 'lsa', 'weighted' or 'model', got {normal!r}")
    T = check_transform(model2scanner, "model2scanner", rigid=True)
    S2R = check_transform(scanner2robot, "scanner2robot")
    p_t = carry_target(T, part.target_in_model)
    n_model = carry_normal(T, part.normal_in_model)
    fit = None
    n_t = n_model
    if normal != "model":
        fit = fit_normal_lsa(
            scan_points,
            p_t,
            n_model,
            radius_mm,
            noise_mm if normal == "weighted" else None,
            viewpoint,
        )
        n_t = fit.normal
    elif viewpoint is not None and n_t @ (np.asarray(viewpoint, dtype=float) - p_t) <= 0:
        raise ValueError("the surface at the target faces away from the scanner")
    A = S2R[:3, :3]
    n_r = np.linalg.inv(A).T @ n_t  # normals map by the inverse transpose (LSA fits are affine)
    image_x = None
    if part.image_x_in_model is not None:
        image_x = A @ (T[:3, :3] @ part.image_x_in_model)
    return Target(
        p_t,
        n_t,
        n_model,
        S2R[:3, :3] @ p_t + S2R[:3, 3],
        n_r / np.linalg.norm(n_r),
        part.standoff_mm,
        fit,
        normal,
        image_x,
    )
