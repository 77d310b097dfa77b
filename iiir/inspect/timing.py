"""The inspection time window (Section 3, Eqs. (9)-(11)) and the poses along it.

The belt carries the part, and with it the camera's desired position, at
speed V along a unit direction d: P'_c(t) = P'_c(0) + V t d. The paper's belt
runs along +X of R, so only the X component moves (Eq. (9)).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from iiir.frames import check_transform
from iiir.kinematics.ik import check_poses, nearest_closed_form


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
class BoxDetail:
    """How a box window (Eqs. (9)-(11)) came about."""

    x_range_mm: tuple[float, float]  # [P_x,min, P_x,max]
    camera_x0_mm: float  # P'_c,x(0)
    t1_unclipped: float | None = None  # Eq. (10) before the clip to the scan time

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True)
class RobotDetail:
    """How the robot's own window came about: the sampling, and what it found."""

    step_s: float
    horizon_s: float
    camera_x_range_mm: tuple[float, float] | None = None  # the camera's x over the window
    peak_speed_ratio: float | None = None  # largest joint speed over its limit inside
    q_t1: np.ndarray | None = None  # the joints at t1 (not written to JSON)

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None and k != "q_t1"}


@dataclass(frozen=True)
class Window:
    """A time interval [t1, t2] (s, from the scan) in which the inspection can be done."""

    t1: float
    t2: float
    status: Literal["ok", "empty"]
    reason: str = ""
    detail: BoxDetail | RobotDetail | None = None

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
            **(self.detail.to_dict() if self.detail is not None else {}),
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
    detail = BoxDetail((lo, hi), x0)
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
    detail = BoxDetail((lo, hi), x0, t1_raw)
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
    span = reachable_span(robot, poses, speed_mm_s * d)
    if not span.found:
        return Window(
            float("nan"),
            float("nan"),
            "empty",
            "the robot reaches no camera pose along the belt in the horizon",
            RobotDetail(step_s, horizon_s),
        )
    i, j = span.first, span.last
    detail = RobotDetail(
        step_s,
        horizon_s,
        camera_x_range_mm=(float(poses[i, 0, 3]), float(poses[j, 0, 3])),
        peak_speed_ratio=float(np.nanmax(span.speed_ratio[i : j + 1])),
        q_t1=span.joints[i],
    )
    return Window(float(t[i]), float(t[j]), "ok", "", detail)


def approach_time(robot, q_from: np.ndarray, q_to: np.ndarray) -> float:
    """Time (s) to move the joints from ``q_from`` to ``q_to``: the slowest joint at its speed
    limit, each joint moving at once (acceleration is not modelled: a lower bound)."""
    dq = np.abs(np.asarray(q_to, dtype=float) - np.asarray(q_from, dtype=float))
    return float(np.max(dq / robot.velocity_limits))


# --------------------------------------------------------------- what the robot can follow


@dataclass(frozen=True)
class Span:
    """The longest contiguous run of a pose sequence a robot can follow on one branch.

    ``found`` says whether there is one; ``first`` and ``last`` are its indices
    (-1 without one); per pose ``reachable`` (IK solved within the limits),
    ``speed_ratio`` (largest joint speed over its limit while following; NaN
    when no velocity was given), ``feasible`` and ``joints`` (rad).
    """

    found: bool
    first: int
    last: int
    reachable: np.ndarray
    speed_ratio: np.ndarray
    feasible: np.ndarray
    joints: np.ndarray

    @property
    def length(self) -> int:
        return self.last - self.first if self.found else -1


def reachable_span(
    robot, poses, velocity_mm_s=None, *, frame: str = "camera", q_start=None
) -> Span:
    """The longest contiguous run of a pose sequence the robot can follow on one branch.

    Of the poses IK solves (:func:`_solved`: all of them with a closed form, else 16
    spread along the sequence by a multi-start IK), the first, the middle and the last
    give up to three seeds (which may lie on different configuration branches); from each the
    poses are solved as one trajectory both ways, and the longest feasible
    run wins. A pose is feasible when it is solved within the joint limits
    and, with ``velocity_mm_s``, when the joint speeds that moving the
    camera at that velocity needs are within the robot's limits and no
    singularity lies between it and its neighbours (the Jacobian's
    determinant keeps its sign).
    """
    P = check_poses(poses)
    n = len(P)
    best = Span(
        False,
        -1,
        -1,
        reachable=np.zeros(n, bool),
        speed_ratio=np.full(n, np.nan),
        feasible=np.zeros(n, bool),
        joints=np.full((n, robot.dof), np.nan),
    )
    index, joints = _solved(robot, P, frame, q_start)
    for k in sorted({0, len(index) // 2, len(index) - 1}) if len(index) else []:
        run = _span_from(robot, P, frame, velocity_mm_s, int(index[k]), joints[k])
        if run.length > best.length:
            best = run
    return best


def _solved(robot, P: np.ndarray, frame: str, q_start=None) -> tuple[np.ndarray, np.ndarray]:
    """(indices, joints) of the poses of a sequence that IK solves within the joint limits:
    every pose, on the branch nearest ``q_start``
    (:func:`iiir.kinematics.ik.nearest_closed_form`), for
    an arm with a closed form; 16 poses spread along the sequence by the multi-start IK
    otherwise. The closed form also finds a run shorter than the spread's spacing, and
    poses near the edge of the reach where Gauss-Newton from a guess does not converge."""
    if robot.has_closed_form:
        joints, solved = nearest_closed_form(robot, P, frame, q_start)
        return np.flatnonzero(solved), joints[solved]
    probe = np.unique(np.linspace(0, len(P) - 1, min(len(P), 16)).round().astype(int))
    first = robot.ik(P[probe], frame, q0=q_start)
    return probe[first.success], first.joints[first.success]


def _span_from(robot, P, frame, velocity_mm_s, seed: int, q_seed: np.ndarray) -> Span:
    """The feasible run around ``seed``, solving both ways from ``q_seed``."""
    n = len(P)
    up = robot.ik_trajectory(P[seed:], frame, q_start=q_seed)
    down = robot.ik_trajectory(P[: seed + 1][::-1], frame, q_start=q_seed)
    q = np.concatenate([down.joints[::-1][:-1], up.joints])
    ok = np.concatenate([down.success[::-1][:-1], up.success])
    ratio = np.full(n, np.nan)
    good = ok.copy()
    if velocity_mm_s is not None:
        ratio = np.full(n, np.inf)
        if ok.any():
            qd = robot.following_joint_speeds(q[ok], velocity_mm_s, frame)
            ratio[ok] = np.max(np.abs(qd) / robot.velocity_limits, axis=1)
            # a singularity between two samples (the Jacobian's determinant changes
            # sign) needs unbounded joint speed somewhere between them
            det = np.full(n, np.nan)
            det[ok] = np.linalg.det(robot.jacobian(q[ok], frame))
            flip = np.sign(det[1:]) * np.sign(det[:-1]) < 0
            ratio[:-1][flip] = np.inf
            ratio[1:][flip] = np.inf
        good &= ratio <= 1.0
    lo = hi = seed
    if good[seed]:
        while lo > 0 and good[lo - 1]:
            lo -= 1
        while hi < n - 1 and good[hi + 1]:
            hi += 1
    found = bool(good[seed])
    return Span(
        found,
        lo if found else -1,
        hi if found else -1,
        reachable=ok,
        speed_ratio=ratio,
        feasible=good,
        joints=q,
    )


@dataclass(frozen=True)
class ReachableInterval:
    """The x-range a robot reaches and can follow for poses that differ only by x.

    ``x_min`` and ``x_max`` (mm, NaN when nothing is reachable), and per x of
    ``x_mm``: ``reachable``, ``speed_ok``, ``speed_ratio`` and ``joints``.
    """

    x_mm: np.ndarray
    x_min: float
    x_max: float
    reachable: np.ndarray
    speed_ok: np.ndarray
    speed_ratio: np.ndarray
    joints: np.ndarray


def reachable_interval(
    robot, template, x_mm: np.ndarray, velocity_mm_s=None, *, frame: str = "camera", q_start=None
) -> ReachableInterval:
    """The x-range the robot reaches for poses that differ from ``template`` only by x.

    This turns the paper's working range [P_x,min, P_x,max] into a property
    of the robot: see :func:`reachable_span` for what counts as reachable.
    """
    x = np.asarray(x_mm, dtype=float)
    if x.ndim != 1 or len(x) < 2 or np.any(np.diff(x) <= 0):
        raise ValueError("x_mm must be an increasing 1-D grid of at least 2 values")
    T = check_transform(template, "template", rigid=True)
    poses = np.repeat(T[None], len(x), axis=0)
    poses[:, 0, 3] = x
    span = reachable_span(robot, poses, velocity_mm_s, frame=frame, q_start=q_start)
    nan = float("nan")
    return ReachableInterval(
        x_mm=x,
        x_min=float(x[span.first]) if span.found else nan,
        x_max=float(x[span.last]) if span.found else nan,
        reachable=span.reachable,
        speed_ok=span.speed_ratio <= 1.0,
        speed_ratio=span.speed_ratio,
        joints=span.joints,
    )
