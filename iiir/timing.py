"""The inspection time window (Section 3, Eqs. (9)-(11)) and the poses along it.

The belt carries the part, and with it the camera's desired position, at
speed V along a unit direction d: P'_c(t) = P'_c(0) + V t d. The paper's belt
runs along +X of R, so only the X component moves (Eq. (9)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frames import check_transform


def carried_poses(
    camera2robot_t0: np.ndarray, times_s: np.ndarray, speed_mm_s: float, direction=(1.0, 0.0, 0.0)
) -> np.ndarray:
    """Camera poses (N, 4, 4) carried by the belt: the t = 0 pose moved by V t d (Eq. (9))."""
    T0 = check_transform(camera2robot_t0, "camera2robot", rigid=True)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    t = np.asarray(times_s, dtype=float).reshape(-1)
    poses = np.repeat(T0[None], len(t), axis=0)
    poses[:, :3, 3] += speed_mm_s * t[:, None] * d
    return poses


# --------------------------------------------------------------------------- windows


@dataclass(frozen=True)
class Window:
    """A time interval [t1, t2] (s, from the scan) in which the inspection can be done."""

    t1: float
    t2: float
    status: str  # "ok" or "empty"
    reason: str = ""
    detail: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def duration_s(self) -> float:
        return max(self.t2 - self.t1, 0.0) if self.ok else 0.0

    def to_dict(self) -> dict:
        return {
            "t1": self.t1,
            "t2": self.t2,
            "status": self.status,
            "reason": self.reason,
            **self.detail,
        }


def unit_direction(direction) -> np.ndarray:
    """The belt direction as a unit 3-vector; ValueError for a zero or malformed one."""
    d = np.asarray(direction, dtype=float).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
        raise ValueError(f"the belt direction must be a non-zero 3-vector, got {direction}")
    return d / np.linalg.norm(d)


def box_window(
    camera_in_robot: np.ndarray,
    speed_mm_s: float,
    x_range_mm: tuple[float, float],
    direction=(1.0, 0.0, 0.0),
) -> Window:
    """When the camera position is inside the working range [P_x,min, P_x,max] (Eqs. (9)-(11)).

    With the belt along +X at speed V the camera's X moves as
    P'_c,x(t) = P'_t,x + d n'_t,x + V t (Eq. (9)), so
    t1 = (P_x,min - P'_c,x(0)) / V (Eq. (10)) and t2 = (P_x,max - P'_c,x(0)) / V
    (Eq. (11)). For any belt direction d the X coordinate moves at V d_x (the
    bounds swap when d_x < 0). The window starts no earlier than the scan
    (t1 >= 0): a part whose camera position is already inside the range at
    t = 0 is inspected from then on. Empty, with the reason, when the camera
    never enters the range, or the part has already left it.
    """
    x0 = float(np.asarray(camera_in_robot, dtype=float).reshape(3)[0])
    lo, hi = (float(v) for v in x_range_mm)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"the x range must be two increasing numbers, got {x_range_mm}")
    if not (np.isfinite(speed_mm_s) and speed_mm_s > 0):
        raise ValueError(f"the belt speed must be positive, got {speed_mm_s}")
    d = unit_direction(direction)
    vx = speed_mm_s * d[0]
    detail = {"x_range_mm": [lo, hi], "camera_x0_mm": x0}
    if abs(vx) < 1e-12:
        if lo <= x0 <= hi:
            return Window(0.0, float("inf"), "ok", "the belt does not move the camera's X", detail)
        return Window(
            float("nan"),
            float("nan"),
            "empty",
            "the belt does not move the camera's X into the working range",
            detail,
        )
    ta, tb = (lo - x0) / vx, (hi - x0) / vx  # Eqs. (10) and (11)
    t1_raw, t2 = min(ta, tb), max(ta, tb)
    detail["t1_unclipped"] = t1_raw
    if t2 <= 0:
        return Window(t1_raw, t2, "empty", "the part has already left the working range", detail)
    return Window(max(t1_raw, 0.0), t2, "ok", "", detail)


def window_times(window: Window, dt: float) -> np.ndarray:
    """t1, t1 + dt, ..., t2: the times of the poses P'_c(t1), ..., P'_c(t2)."""
    if not window.ok or not np.isfinite(window.t2):
        return np.zeros(0)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    n = int(np.floor((window.t2 - window.t1) / dt + 1e-9)) + 1
    return window.t1 + dt * np.arange(n)


def robot_window(
    robot,
    camera2robot_t0: np.ndarray,
    speed_mm_s: float,
    direction=(1.0, 0.0, 0.0),
    horizon_s: float = 120.0,
    step_s: float = 0.5,
) -> Window:
    """The window the robot itself allows: every pose reachable within the joint limits, on
    one branch, and the joint speeds that following at V needs within the robot's limits.

    The camera poses the belt carries over [0, horizon_s] are sampled every
    ``step_s`` and solved as one trajectory; the window is the run of
    feasible samples containing the best-conditioned reachable one.
    """
    t = np.arange(0.0, horizon_s + 1e-9, step_s)
    d = unit_direction(direction)
    poses = carried_poses(camera2robot_t0, t, speed_mm_s, d)
    span = robot.reachable_span(poses, "camera", velocity_mm_s=speed_mm_s * d)
    detail = {"step_s": step_s, "horizon_s": horizon_s}
    if not span["any"]:
        return Window(
            float("nan"),
            float("nan"),
            "empty",
            "the robot reaches no camera pose along the belt in the horizon",
            detail,
        )
    i, j = span["first"], span["last"]
    detail.update(
        {
            "camera_x_range_mm": [float(poses[i, 0, 3]), float(poses[j, 0, 3])],
            "peak_speed_ratio": float(np.nanmax(span["speed_ratio"][i : j + 1])),
            "q_t1": span["joints"][i],
        }
    )
    return Window(float(t[i]), float(t[j]), "ok", "", detail)


def approach_time(robot, q_from: np.ndarray, q_to: np.ndarray) -> float:
    """Time (s) to move the joints from ``q_from`` to ``q_to``: the slowest joint at its speed
    limit, each joint moving at once (acceleration is not modelled: a lower bound)."""
    dq = np.abs(np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    return float(np.max(dq / robot.velocity_limits))
