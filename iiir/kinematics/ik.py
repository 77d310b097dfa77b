"""IK solvers for :class:`iiir.kinematics.robot.Robot`: batched Gauss-Newton, trajectory tracking,
closed forms.

Every function takes the robot (its pytorch-kinematics chain, limits and
camera tool) and poses in R in mm; :class:`~iiir.kinematics.robot.Robot`'s ``ik``,
``ik_trajectory`` and ``ik_closed_form`` call them.

- :func:`solve`: independent poses, a damped Gauss-Newton (Levenberg-Marquardt)
  on pytorch-kinematics' Jacobian, batched, with seeded random restarts.
- :func:`solve_trajectory`: a following trajectory on one configuration branch:
  the closed form of every pose at once where the arm has one, tracked along
  the path, else the numerical solver coarse to fine, warm-started; checked
  against the joint limits; per pose success and residuals. Poses it cannot
  reach are flagged, never returned as solved.
- :func:`closed_form`: all eight analytic branches, for the IRB 2400's
  spherical wrist and for the UR5's three parallel axes.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from iiir.frames import check_transform

M_TO_MM = 1000.0
#: A pose is solved when FK of the solution is within these of the target.
POSITION_TOL_MM, ORIENTATION_TOL_RAD = 1e-3, 1e-5


@dataclass(frozen=True)
class IKResult:
    """Joint solutions and, per pose, whether each is solved and how well."""

    joints: np.ndarray  # (N, 6) rad
    success: np.ndarray  # (N,) bool: converged and within the joint limits
    position_error_mm: np.ndarray  # (N,)
    orientation_error_rad: np.ndarray  # (N,)
    within_limits: np.ndarray  # (N,) bool

    def to_dict(self) -> dict:
        """The JSON form written by ``iiir ik``."""
        return {
            "joints": self.joints.tolist(),
            "success": self.success.tolist(),
            "position_error_mm": self.position_error_mm.tolist(),
            "orientation_error_rad": self.orientation_error_rad.tolist(),
        }


@contextlib.contextmanager
def torch_threads(n: int = 1) -> Iterator[None]:
    """Run torch on ``n`` threads inside the block (then restore).

    The kinematics works on small tensors, where torch's intra-op threads cost
    more than they bring: a batch of 600 Jacobians takes 5.6 ms on one thread
    and up to 300 ms on two threads of a busy 2-core machine.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def single_threaded(method):
    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        with torch_threads(1):
            return method(*args, **kwargs)

    return wrapper


def check_poses(poses, name: str = "poses") -> np.ndarray:
    P = np.asarray(poses, dtype=float)
    if P.ndim == 2:
        P = P[None]
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be 4x4 transforms, shape (N, 4, 4), got {P.shape}")
    if len(P) == 0:
        raise ValueError(f"{name} is empty")
    finite = np.all(np.isfinite(P), axis=(1, 2))
    bottom = np.all(np.abs(P[:, 3] - [0.0, 0.0, 0.0, 1.0]) < 1e-9, axis=1)
    R = P[:, :3, :3]
    ortho = np.all(np.abs(np.transpose(R, (0, 2, 1)) @ R - np.eye(3)) < 1e-6, axis=(1, 2))
    good = finite & bottom & ortho & (np.linalg.det(R) > 0)
    if not good.all():
        k = int(np.flatnonzero(~good)[0])
        check_transform(P[k], f"{name}[{k}]", rigid=True)  # raises, naming the problem
    return P


def pose_residuals(actual: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and orientation (rad) errors between (N, 4, 4) pose stacks."""
    pos = np.linalg.norm(actual[:, :3, 3] - target[:, :3, 3], axis=1)
    R = np.einsum("nji,njk->nik", target[:, :3, :3], actual[:, :3, :3])
    return pos, Rotation.from_matrix(R).magnitude()


def flange_targets(robot, poses, frame: str) -> np.ndarray:
    P = check_poses(poses)
    if frame not in ("flange", "camera"):
        raise ValueError(f"frame must be 'flange' or 'camera', got {frame!r}")
    return P @ robot.flange2camera if frame == "camera" else P


def _newton(
    robot,
    q: np.ndarray,
    targets: np.ndarray,
    iterations: int = 40,
    converged: list | None = None,
) -> np.ndarray:
    """Damped Gauss-Newton (Levenberg-Marquardt) on all poses at once; returns the joints.

    Each iteration is one batched pytorch-kinematics Jacobian; steps are
    projected onto the joint limits; a pose stops once its residual is
    below a hundredth of the success tolerances. When ``converged`` is a
    list, the per-pose convergence mask is appended to it.
    """
    q = q.copy()
    tgt_p = targets[:, :3, 3] / M_TO_MM
    tgt_R = targets[:, :3, :3]
    active = np.ones(len(q), bool)
    for _ in range(iterations):
        J, T = robot.chain.jacobian(torch.as_tensor(q[active]), ret_eef_pose=True)
        J, T = J.numpy(), T.numpy()
        e = np.empty((len(J), 6))
        e[:, :3] = tgt_p[active] - T[:, :3, 3]
        R_err = tgt_R[active] @ np.transpose(T[:, :3, :3], (0, 2, 1))
        e[:, 3:] = Rotation.from_matrix(R_err).as_rotvec()
        done = (np.linalg.norm(e[:, :3], axis=1) < 1e-2 * POSITION_TOL_MM / M_TO_MM) & (
            np.linalg.norm(e[:, 3:], axis=1) < 1e-2 * ORIENTATION_TOL_RAD
        )
        idx = np.flatnonzero(active)
        active[idx[done]] = False
        keep = ~done
        if not keep.any():
            break
        Ja, ea = J[keep], e[keep]
        err = np.linalg.norm(ea, axis=1)
        JJt = Ja @ np.transpose(Ja, (0, 2, 1))
        lam = (1e-3 * err**2)[:, None, None] * np.eye(6)
        step = np.transpose(Ja, (0, 2, 1)) @ np.linalg.solve(JJt + lam, ea[:, :, None])
        # projected steps: the joints stay within their limits
        q[idx[keep]] = np.clip(q[idx[keep]] + step[:, :, 0], robot.lower, robot.upper)
    if converged is not None:
        converged.append(~active)
    return q


def _wrap(robot, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Shift joints by multiples of 2 pi toward ``reference`` while they stay within limits."""
    q = q.copy()
    for _ in range(2):
        for sign in (-1.0, 1.0):
            cand = q + sign * 2 * np.pi
            better = (np.abs(cand - reference) < np.abs(q - reference)) & (
                (cand >= robot.lower) & (cand <= robot.upper)
            )
            q = np.where(better, cand, q)
    return q


def _result(robot, q: np.ndarray, targets: np.ndarray) -> IKResult:
    actual = robot.fk(q)
    pos, rot = pose_residuals(actual, targets)
    inside = robot.within_limits(q)
    ok = (pos <= POSITION_TOL_MM) & (rot <= ORIENTATION_TOL_RAD) & inside
    return IKResult(q, ok, pos, rot, inside)


@single_threaded
def solve(
    robot, poses, frame: str = "flange", q0=None, restarts: int = 16, seed: int = 0
) -> IKResult:
    """IK of independent poses.

    Gauss-Newton from ``q0`` (N, 6; default the middle of the joint ranges
    with the base joint aimed at the target); where that fails, from
    ``restarts`` seeded random configurations within the limits, all in one
    batch, keeping per pose the successful one nearest ``q0``.
    """
    targets = flange_targets(robot, poses, frame)
    n = len(targets)
    if q0 is None:
        # the middle of the joint ranges, with the base joint turned toward the target
        start = np.tile((robot.lower + robot.upper) / 2, (n, 1))
        aim = np.arctan2(targets[:, 1, 3], targets[:, 0, 3])
        start[:, 0] = np.clip(aim, robot.lower[0], robot.upper[0])
    else:
        start = np.broadcast_to(np.asarray(q0, float), (n, robot.dof)).copy()
    res = _result(robot, _wrap(robot, _newton(robot, start.copy(), targets), start), targets)
    todo = np.flatnonzero(~res.success)
    if len(todo) == 0 or restarts == 0:
        return res
    rng = np.random.default_rng(seed)
    m = len(todo)
    guesses = rng.uniform(robot.lower, robot.upper, (m * restarts, robot.dof))
    flat_targets = np.repeat(targets[todo], restarts, axis=0)
    ref = np.repeat(start[todo], restarts, axis=0)
    q = _wrap(robot, _newton(robot, guesses, flat_targets), ref)
    ok = _result(robot, q, flat_targets).success.reshape(m, restarts)
    dist = np.linalg.norm(q.reshape(m, restarts, robot.dof) - start[todo][:, None], axis=2)
    dist[~ok] = np.inf
    joints = res.joints.copy()
    found = ok.any(axis=1)
    pick = np.argmin(dist, axis=1)
    joints[todo[found]] = q.reshape(m, restarts, robot.dof)[np.flatnonzero(found), pick[found]]
    return _result(robot, joints, targets)


def _coarse_to_fine(robot, targets: np.ndarray, q_start: np.ndarray, factor: int = 16):
    """Joints for a path: every ``factor``-th pose solved first (recursively; the
    coarsest few in sequence, each from the one before), then all poses at once from
    the interpolated coarse solutions. Returns (joints, converged)."""
    n = len(targets)
    if n <= factor:
        # the coarsest handful: all at once from the start, then in sequence where a
        # solution lands on another branch than its predecessor's
        c: list = []
        q = _wrap(
            robot, _newton(robot, np.tile(q_start, (n, 1)), targets, converged=c), q_start[None]
        )
        conv = c[0]
        ref, misses = q_start, 0
        for i in range(n):
            if misses < 3 and (not conv[i] or np.max(np.abs(q[i] - ref)) > np.pi / 4):
                c = []  # from a near neighbour a reachable pose converges in a few steps
                qi = _newton(robot, ref[None].copy(), targets[i : i + 1], 12, converged=c)
                q[i], conv[i] = _wrap(robot, qi, ref[None])[0], c[0][0]
                misses = 0 if conv[i] else misses + 1
            if conv[i]:
                ref, misses = q[i], 0
        return q, conv
    keys = np.unique(np.r_[np.arange(0, n, factor), n - 1])
    q_keys, c_keys = _coarse_to_fine(robot, targets[keys], q_start, factor)
    idx = np.arange(n)
    if c_keys.any():  # interpolate between the keyframes that converged only
        keys, q_keys = keys[c_keys], q_keys[c_keys]
        q0 = np.stack([np.interp(idx, keys, q_keys[:, j]) for j in range(robot.dof)], axis=1)
    else:
        q0 = np.tile(q_start, (n, 1))
    c = []
    q = _wrap(robot, _newton(robot, q0, targets, converged=c), q0)
    return q, c[0]


@single_threaded
def solve_trajectory(
    robot,
    poses,
    frame: str = "flange",
    q_start=None,
    max_joint_step: float = 0.25,
    max_gap: int = 5,
) -> IKResult:
    """IK for a whole trajectory in one call, on one configuration branch.

    The first pose is solved from ``q_start`` (or by a multi-start solve
    that prefers the arm's mid-range). An arm with a closed form
    (:data:`CLOSED_FORMS`) is then solved by :func:`trajectory_closed_form`.
    Otherwise (or when the first pose has no closed-form solution) the path is solved coarse to
    fine: every 16th pose first (recursively; the coarsest handful from
    the first pose's solution, in sequence where one lands on another
    branch than its predecessor), then all poses at
    once, batched, from the interpolated coarse solutions. A walk along the
    result checks that each pose stays within ``max_joint_step`` (rad per
    pose) of the last solved one; where one does not (a branch flip) or
    failed, the rest of the path is solved again from the last solved
    pose. A pose that still fails is flagged; after ``max_gap`` of them in
    a row (the path has left the robot's reach) the rest is not retried.
    """
    targets = flange_targets(robot, poses, frame)
    n = len(targets)
    if q_start is None:
        q_prev = solve(robot, targets[:1]).joints[0]
    else:
        q_prev = np.asarray(q_start, dtype=float).reshape(robot.dof)
    if has_closed_form(robot):  # the closed form, tracked along the path
        fast = trajectory_closed_form(robot, targets, q_prev, max_joint_step)
        if fast is not None:
            return fast
    q, conv = _coarse_to_fine(robot, targets, q_prev)
    conv = conv & robot.within_limits(q)
    solved = np.zeros(n, bool)
    last, failures, i = -1, 0, 0
    while i < n:
        ref = q_prev if last < 0 else q[last]
        gap = i - last if last >= 0 else 1
        consistent = np.max(np.abs(q[i] - ref)) <= max_joint_step * gap
        if conv[i] and consistent:
            solved[i], last, failures = True, i, 0
            i += 1
            continue
        if failures >= max_gap:
            i += 1
            continue
        if conv[i]:
            # solved, but on another branch: solve the rest again from the last solved pose
            q_tail, c_tail = _coarse_to_fine(robot, targets[i:], ref)
            q[i:], conv[i:] = q_tail, c_tail & robot.within_limits(q_tail)
        else:
            # not solved: try this pose alone from the last solved one
            c: list = []
            qi = _wrap(
                robot,
                _newton(robot, ref[None].copy(), targets[i : i + 1], 12, converged=c),
                ref[None],
            )
            q[i], conv[i] = qi[0], bool(c[0][0]) and bool(robot.within_limits(qi)[0])
        if conv[i] and np.max(np.abs(q[i] - ref)) <= max_joint_step * gap:
            continue  # the walk accepts it now
        failures += 1
        i += 1
    final = _result(robot, q, targets)
    # a pose left on another branch is not a solution of this trajectory
    return replace(final, success=final.success & solved)


def trajectory_closed_form(
    robot, targets: np.ndarray, q_prev: np.ndarray, max_joint_step: float
) -> IKResult | None:
    """The whole trajectory from the closed form: first the branch nearest ``q_prev`` at the
    first pose, for all poses at once, unwrapped along the path; where that does not hold
    (a pose out of reach or beyond a limit, or a step over ``max_joint_step``), the walk of
    :func:`_track_branches`. A batched Newton polish where a pose falls short of the
    tolerances. None (the numerical path takes over) when the first pose has no closed-form
    solution."""
    solver = _CLOSED_FORM[robot.name]  # the targets are checked flange poses already
    first = _wrap(robot, solver(robot, targets[:1])[0], q_prev[None])  # all 8 branches
    with np.errstate(invalid="ignore"):
        dist = np.max(np.abs(first - q_prev), axis=1)
    if not np.isfinite(dist).any():
        return None
    branch = int(np.nanargmin(dist))
    q = solver(robot, targets, branch)[:, branch]  # that branch alone along the path
    solved = np.zeros(len(q), bool)
    if np.isfinite(q).all():
        q[0] = _wrap(robot, q[:1], q_prev[None])[0]
        q = np.unwrap(q, axis=0)  # continuous through the +-pi seams
        steps = np.abs(np.diff(np.vstack([q_prev, q]), axis=0)).max(axis=1)
        solved = (steps <= max_joint_step) & robot.within_limits(q)
    if not solved.all():
        q, solved = _track_branches(robot, solver(robot, targets), q_prev, max_joint_step)
    res = _result(robot, q, targets)
    short = solved & ~res.success
    if short.any():  # a Newton polish where the closed form falls short
        q[short] = _newton(robot, q[short], targets[short], 3)
        res = _result(robot, q, targets)
    return replace(res, success=res.success & solved)  # a pose off the walk is not solved


def _track_branches(robot, sols: np.ndarray, q_prev: np.ndarray, max_joint_step: float):
    """A walk along the path through all eight branches (N, 8, 6): each pose takes the
    solution within the limits nearest the last accepted one (shifted by 2 pi toward it
    where the limits allow), and is accepted when no joint moves more than
    ``max_joint_step`` per pose since then; a pose with none stays unsolved (its joints
    those of the last accepted pose). Returns (joints, solved)."""
    n = len(sols)
    q = np.empty((n, robot.dof))
    solved = np.zeros(n, bool)
    last_q, last = np.asarray(q_prev, float), -1
    for i in range(n):
        cand = sols[i][np.isfinite(sols[i]).all(axis=1)]
        q[i] = last_q
        if not len(cand):
            continue
        cand = _wrap(robot, cand, last_q[None])
        cand = cand[robot.within_limits(cand)]
        if not len(cand):
            continue
        step = np.abs(cand - last_q).max(axis=1)
        k = int(np.argmin(step))
        if step[k] <= max_joint_step * (i - last if last >= 0 else 1):
            q[i], solved[i], last_q, last = cand[k], True, cand[k], i
    return q, solved


#: The arms :func:`closed_form` solves, by the name of their description.
CLOSED_FORMS = ("abb_irb2400", "ur5")


def has_closed_form(robot) -> bool:
    """Whether :func:`closed_form` solves this arm."""
    return robot.name in CLOSED_FORMS


def _joint_origins(robot) -> tuple[np.ndarray, np.ndarray]:
    """The translations (m) of the moving joints' origins, and of the fixed ones after the
    last moving joint (the tool), from pytorch-kinematics' public frames."""
    moving, tool = [], []
    chain = robot.chain
    for frame in (chain.find_frame(n) for n in chain.get_frame_names(exclude_fixed=False)):
        if frame.joint.offset is None:
            continue
        t = frame.joint.offset.get_matrix()[0, :3, 3].numpy()
        (moving if frame.joint.joint_type != "fixed" else tool).append(t)
    return np.array(moving), np.array(tool)


def _irb2400_geometry(robot) -> dict[str, float]:
    """Dimensions (m) of the spherical-wrist arm read from the chain's joint origins."""
    o, _ = _joint_origins(robot)
    return {
        "a1": o[1, 0],  # shoulder ahead of the base axis
        "d1": o[1, 2],  # shoulder height
        "a2": o[2, 2],  # upper arm
        "a3x": o[3, 0] + o[4, 0],  # elbow to wrist centre, along the forearm
        "a3z": o[3, 2],  # elbow to forearm axis, across it
        "d6": o[5, 0],  # wrist centre to flange
    }


def _ur5_geometry(robot) -> dict[str, float]:
    """Dimensions (m) of the UR arm read from the chain's joint origins."""
    o, tool = _joint_origins(robot)
    return {
        "d1": o[0, 2],  # shoulder height
        "a2": o[2, 2],  # upper arm
        "a3": o[3, 2],  # forearm
        "d4": o[1, 1] + o[2, 1] + o[4, 1],  # sideways offset of the wrist from the base axis
        "d5": o[5, 2],  # wrist 1 axis to wrist 2 ... 3
        "d6": tool[-1, 1],  # wrist 3 axis to the flange, along it
    }


def closed_form(robot, poses, frame: str = "flange", only: int | None = None) -> np.ndarray:
    """All closed-form solutions (N, 8, 6) of the arm (NaN where a branch has none).

    The IRB 2400 (a spherical wrist) and the UR5 (three parallel axes and an
    offset wrist) each have eight branches; angles are wrapped to [-pi, pi).
    With ``only`` (0-7) just that branch is computed. ValueError for an arm
    with no closed form here.
    """
    if not has_closed_form(robot):
        raise ValueError(f"no closed-form IK for {robot.name}")
    return _CLOSED_FORM[robot.name](robot, flange_targets(robot, poses, frame), only)


def nearest_closed_form(
    robot, poses, frame: str = "flange", reference=None
) -> tuple[np.ndarray, np.ndarray]:
    """Per pose, the closed-form solution within the joint limits nearest ``reference``
    (default the middle of the joint ranges): (joints (N, 6), NaN where none; solved (N,)).
    Unlike a Gauss-Newton start, it misses no pose the arm reaches, near the edge of the
    reach included."""
    sols = closed_form(robot, poses, frame)
    flat = sols.reshape(-1, robot.dof)
    ok = np.all(np.isfinite(flat), axis=1)
    ok[ok] = robot.within_limits(flat[ok])
    ok = ok.reshape(sols.shape[:2])
    ref = (robot.lower + robot.upper) / 2 if reference is None else np.asarray(reference, float)
    dist = np.where(ok, np.linalg.norm(np.nan_to_num(sols) - ref, axis=2), np.inf)
    solved = ok.any(axis=1)
    joints = sols[np.arange(len(sols)), np.argmin(dist, axis=1)]
    joints[~solved] = np.nan
    return joints, solved


def _closed_form_ur5(robot, targets: np.ndarray, only: int | None = None) -> np.ndarray:
    """The UR5's eight branches (N, 8, 6; NaN where a branch has none; ``only`` as for the
    IRB 2400).

    In the frame that joint 1 turns (axes x1, y1, z1), joints 2-4 turn about
    y1, so the wrist keeps a constant sideways offset d4 along y1; the flange
    lies d6 along joint 6's axis (the flange's Z) from the wrist's last
    centre. Joint 1 puts that centre d4 off the base axis (shoulder left or
    right); the flange's rotation in frame 1 is then Ry(pi + q2 + q3 + q4)
    Rz(q5) Ry(q6) Rx(-pi/2), intrinsic Y-Z-Y angles (wrist up or down); joints
    2 and 3 reach the wrist 1 axis in the x1-z1 plane (elbow up or down), and
    joint 4 completes q2 + q3 + q4.
    """
    g = _ur5_geometry(robot)
    R = targets[:, :3, :3]
    p = targets[:, :3, 3] / M_TO_MM
    c6 = p - g["d6"] * R[:, :, 2]  # the wrist's last centre (on joint 6's axis)
    rho = np.hypot(c6[:, 0], c6[:, 1])
    phi = np.arctan2(c6[:, 1], c6[:, 0])
    out = np.full((len(p), 8, 6), np.nan)
    Rx_back = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # undoes tool0's Rx(-pi/2)
    with np.errstate(invalid="ignore"):
        lateral = np.arcsin(g["d4"] / rho)
    for b1, left in enumerate((False, True)):
        if only is not None and only // 4 != b1:
            continue
        # -sin(q1) x + cos(q1) y = d4: the wrist sits d4 along y1
        q1 = phi - lateral if not left else phi - (np.pi - lateral)
        valid1 = np.isfinite(q1)
        q1 = np.where(valid1, q1, 0.0)
        c, s = np.cos(q1), np.sin(q1)
        M = np.transpose(_rz(q1), (0, 2, 1)) @ R @ Rx_back  # Ry(alpha) Rz(q5) Ry(q6)
        eul = _euler_yzy(M)
        x1 = c * c6[:, 0] + s * c6[:, 1]  # the wrist centre in the x1-z1 plane
        z1 = c6[:, 2]
        for b2, flip in enumerate((False, True)):
            if only is not None and (only // 2) % 2 != b2:
                continue
            alpha, q5, q6 = eul[:, 0], eul[:, 1], eul[:, 2]
            if flip:
                alpha, q5, q6 = alpha + np.pi, -q5, q6 + np.pi
            # wrist 1's axis lies d5 back along joint 5's axis (frame 4's Z: sin, cos alpha)
            X = x1 - g["d5"] * np.sin(alpha)
            Z = z1 - g["d5"] * np.cos(alpha) - g["d1"]
            D = (X**2 + Z**2 - g["a2"] ** 2 - g["a3"] ** 2) / (2 * g["a2"] * g["a3"])
            for b3, sign in enumerate((1.0, -1.0)):
                if only is not None and only % 2 != b3:
                    continue
                # (X, -Z) = a2 (cos q2, sin q2) + a3 (cos(q2 + q3), sin(q2 + q3))
                with np.errstate(invalid="ignore"):
                    q3 = sign * np.arccos(D)
                q2 = np.arctan2(-Z, X) - np.arctan2(
                    g["a3"] * np.sin(q3), g["a2"] + g["a3"] * np.cos(q3)
                )
                q4 = alpha - np.pi - q2 - q3
                q = np.stack([q1, q2, q3, q4, q5, q6], axis=1)
                q = (q + np.pi) % (2 * np.pi) - np.pi
                q[~(valid1 & np.isfinite(q3))] = np.nan
                out[:, 4 * b1 + 2 * b2 + b3] = q
    return out


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((len(a), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((len(a), 3, 3))
    out[:, 0, 0], out[:, 0, 2], out[:, 2, 0], out[:, 2, 2], out[:, 1, 1] = c, s, -s, c, 1.0
    return out


def _euler_xyx(M: np.ndarray) -> np.ndarray:
    """Intrinsic X-Y-X angles (N, 3) of rotations M = Rx(a) Ry(b) Rx(c), b in [0, pi]; at the
    gimbal lock (sin b = 0, the wrist singular) c = 0 is taken."""
    b = np.arccos(np.clip(M[:, 0, 0], -1.0, 1.0))
    a = np.arctan2(M[:, 1, 0], -M[:, 2, 0])
    c = np.arctan2(M[:, 0, 1], M[:, 0, 2])
    lock = np.sin(b) < 1e-9
    a = np.where(lock, np.arctan2(M[:, 2, 1], M[:, 1, 1]), a)  # M = Rx(a +- c) there
    c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=1)


def _euler_yzy(M: np.ndarray) -> np.ndarray:
    """Intrinsic Y-Z-Y angles (N, 3) of rotations M = Ry(a) Rz(b) Ry(c), b in [0, pi].

    Written out (scipy warns at the gimbal lock, where the wrist is singular:
    there a + c is what counts, and c = 0 is taken)."""
    b = np.arccos(np.clip(M[:, 1, 1], -1.0, 1.0))
    sb = np.sin(b)
    a = np.arctan2(M[:, 2, 1], -M[:, 0, 1])
    c = np.arctan2(M[:, 1, 2], M[:, 1, 0])
    lock = sb < 1e-9
    # at the lock M = Ry(a + c) (b = 0) or Ry(a - c) Rz(pi) (b = pi): take c = 0
    turn = np.arctan2(M[:, 0, 2], M[:, 0, 0])
    a_lock = np.where(M[:, 1, 1] > 0, turn, np.pi - turn)
    a = np.where(lock, a_lock, a)
    c = np.where(lock, 0.0, c)
    return np.stack([a, b, c], axis=1)


def _closed_form_irb2400(robot, targets: np.ndarray, only: int | None = None) -> np.ndarray:
    """The IRB 2400's eight branches (N, 8, 6; NaN where a branch has none; with ``only``
    that branch alone is computed, the others left NaN).

    Spherical wrist: the wrist centre lies d6 behind the flange along its
    Z; joint 1 points the arm at it (or away, the back branch), joints 2
    and 3 reach it in the arm's plane (elbow up or down), joints 4-6
    produce the rest of the orientation (wrist flipped or not), as
    intrinsic X-Y-X angles of the forearm-to-flange rotation.
    """
    g = _irb2400_geometry(robot)
    R = targets[:, :3, :3]
    p = targets[:, :3, 3] / M_TO_MM
    # tool0 is link_6 turned by +90 deg about Y, so link_6's X is the flange's Z
    w = p - g["d6"] * R[:, :, 2]
    L3 = np.hypot(g["a3x"], g["a3z"])
    beta = np.arctan2(g["a3z"], g["a3x"])
    out = np.full((len(p), 8, 6), np.nan)
    R_6_tool = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    for b1, back in enumerate((False, True)):
        if only is not None and only // 4 != b1:
            continue
        q1 = np.arctan2(w[:, 1], w[:, 0]) + (np.pi if back else 0.0)
        q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
        r = np.hypot(w[:, 0], w[:, 1]) * (-1.0 if back else 1.0) - g["a1"]
        s = w[:, 2] - g["d1"]
        D = (r**2 + s**2 - g["a2"] ** 2 - L3**2) / (2 * g["a2"] * L3)
        for b2, sign in enumerate((1.0, -1.0)):
            if only is not None and (only // 2) % 2 != b2:
                continue
            # two-link reach in the arm's plane (r forward, s up): the upper arm at
            # angle alpha_u from r (q2 = 0 points it up), the forearm line at
            # alpha_u - delta; the forearm's own offset beta sets q3 from that line
            with np.errstate(invalid="ignore"):
                delta = sign * np.arccos(D)
            alpha_u = np.arctan2(s, r) + np.arctan2(
                L3 * np.sin(delta), g["a2"] + L3 * np.cos(delta)
            )
            q2 = np.pi / 2 - alpha_u
            q3 = beta - (alpha_u - delta) - q2
            q123 = np.stack([q1, q2, q3], axis=1)
            valid = np.isfinite(q2)
            q23 = np.where(valid, q2 + q3, 0.0)
            R03 = _rz(q1) @ _ry(q23)
            R36 = np.transpose(R03, (0, 2, 1)) @ R @ R_6_tool.T
            eul = _euler_xyx(R36)
            for b3, flip in enumerate((False, True)):
                if only is not None and only % 2 != b3:
                    continue
                q4, q5, q6 = eul[:, 0], eul[:, 1], eul[:, 2]
                if flip:
                    q4, q5, q6 = q4 + np.pi, -q5, q6 + np.pi
                q = np.concatenate([q123, np.stack([q4, q5, q6], axis=1)], axis=1)
                q = (q + np.pi) % (2 * np.pi) - np.pi
                q[~valid] = np.nan
                out[:, 4 * b1 + 2 * b2 + b3] = q
    return out


_CLOSED_FORM = {"abb_irb2400": _closed_form_irb2400, "ur5": _closed_form_ur5}
