"""Target, surface normal and camera pose (Section 3, Eqs. 6-8).

The camera looks at the target point P_t along -n_t from the stand-off d:
P_c = P_t + d n_t (Eq. 6 on the model, Eq. 8 on the scan). Its full pose
follows OpenCV's camera convention (X right, Y down, Z the optical axis):
Z = -n_t, and the image X axis is a reference direction (by default the
belt's, +X of R) projected onto the image plane, so that the part moves
along the image rows as the belt runs.
"""

from __future__ import annotations

import numpy as np

from .frames import check_points, check_unit_vector, make_transform
from .parts import camera_position


def camera_pose(
    target: np.ndarray,
    normal: np.ndarray,
    standoff_mm: float,
    roll_reference: np.ndarray = (1.0, 0.0, 0.0),
) -> np.ndarray:
    """``camera2<frame>``: the camera at P_t + d n_t looking along -n_t (Eqs. 6 and 8).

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
