"""Frames, transforms and the validation helpers used where data enters iiir.

A 4x4 homogeneous transform is named ``<from>2<to>``: ``scanner2robot`` maps
scanner coordinates into robot coordinates (the paper's R_T_S), so that
``model2robot = scanner2robot @ model2scanner``. Points are ``(N, 3)`` arrays
named after their frame, e.g. ``p_in_robot``. Rotations go through
:class:`scipy.spatial.transform.Rotation`; see ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def check_transform(T: ArrayLike, name: str = "transform", rigid: bool = False) -> np.ndarray:
    """Return ``T`` as a float64 (4, 4) homogeneous transform or raise ``ValueError``.

    Parameters
    ----------
    T : array_like, shape (4, 4)
    name : str
        Named in the error message.
    rigid : bool
        Also require the upper-left 3x3 block to be a proper rotation
        (orthonormal within 1e-6, determinant +1).
    """
    try:
        A = np.asarray(T, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 4x4 numeric matrix") from exc
    if A.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} contains NaN or inf")
    if not np.allclose(A[3], _BOTTOM_ROW, atol=1e-9):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {A[3].tolist()}")
    if rigid:
        R = A[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"{name} is not a rigid transform (rotation block not orthonormal)")
    return A


def check_points(P: ArrayLike, name: str = "points", min_count: int = 1) -> np.ndarray:
    """Return ``P`` as a float64 (N, 3) array of finite points or raise ``ValueError``."""
    try:
        A = np.asarray(P, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, shape (N, 3)") from exc
    if A.ndim == 1 and A.shape == (3,):
        A = A[None, :]
    if A.ndim != 2 or A.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {A.shape}")
    if len(A) < min_count:
        raise ValueError(f"{name} needs at least {min_count} points, got {len(A)}")
    if not np.all(np.isfinite(A)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(A), axis=1))[0])
        raise ValueError(f"{name} contains NaN or inf (first at row {bad})")
    return A


def check_unit_vector(n: ArrayLike, name: str = "normal", tol: float = 1e-6) -> np.ndarray:
    """Return ``n`` as a float64 unit 3-vector or raise ``ValueError``."""
    v = np.asarray(n, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite 3-vector")
    if abs(np.linalg.norm(v) - 1.0) > tol:
        raise ValueError(f"{name} must have unit length, got |{name}| = {np.linalg.norm(v):.6g}")
    return v


def make_transform(rotation: ArrayLike | Rotation, translation: ArrayLike) -> np.ndarray:
    """Build a 4x4 transform from a rotation (3x3 or ``Rotation``) and a translation (mm)."""
    R = rotation.as_matrix() if isinstance(rotation, Rotation) else np.asarray(rotation, float)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return T


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map (N, 3) points through the 4x4 transform ``T`` (affine part only)."""
    return points @ T[:3, :3].T + T[:3, 3]


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, exact (R^T, -R^T t)."""
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (rad) of the rotation that takes ``R_b`` to ``R_a``."""
    return float(Rotation.from_matrix(R_a @ R_b.T).magnitude())


def nearest_rotation(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Polar decomposition ``A = U P`` of a 3x3 block: the nearest rotation and the stretch.

    ``U`` is the rotation closest to ``A`` in the Frobenius norm; ``P`` is the
    symmetric stretch whose eigenvalues are the scale factors and whose
    off-diagonal part (in its eigenbasis zero) measures shear.
    """
    U, P = polar(np.asarray(A, dtype=float), side="right")
    if np.linalg.det(U) < 0:
        raise ValueError("the linear part is a reflection, not a rotation")
    return U, P


def normal_from_angles(theta_deg: float, phi_deg: float) -> np.ndarray:
    """Unit normal from the paper's angles (Fig. 10), in degrees.

    theta is the directional angle from X in the XY plane, phi the tilt from
    the XY plane: n = (cos phi cos theta, cos phi sin theta, sin phi).
    """
    th, ph = np.radians(theta_deg), np.radians(phi_deg)
    return np.array([np.cos(ph) * np.cos(th), np.cos(ph) * np.sin(th), np.sin(ph)])


def angles_from_normal(n: ArrayLike) -> tuple[float, float]:
    """Inverse of :func:`normal_from_angles`: (theta_deg, phi_deg) of a unit normal."""
    v = np.asarray(n, dtype=float).reshape(3)
    v = v / np.linalg.norm(v)
    return float(np.degrees(np.arctan2(v[1], v[0]))), float(np.degrees(np.arcsin(v[2])))


def perpendicular(v: ArrayLike) -> np.ndarray:
    """Unit vectors normal to unit vectors (3,) or (N, 3): each crossed with the x axis, or
    with the y axis where it lies near x."""
    v = np.asarray(v, dtype=float)
    a = np.cross(v, np.where(np.abs(v[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]))
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (..., 3) arrays, without its axis handling (about twice as fast on
    the many small arrays of the registration's inner loops)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices [v]_x of (..., 3) vectors: ``skew(a) @ b == np.cross(a, b)``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S
