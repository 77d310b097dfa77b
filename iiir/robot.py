"""The 6R robot: a differentiable model from pytorch-kinematics, trajectory IK and limits.

Forward kinematics and Jacobians come from pytorch-kinematics (float64),
batched over configurations; the robot descriptions (``iiir/robots/*.urdf``,
metres) are converted to mm here, at the boundary: every pose in and out of
this module is a 4x4 transform in the robot base frame R in mm.

The inspection camera is a tool on the flange: ``camera2flange`` (mm,
OpenCV camera axes: Z the optical axis). The default mounts the camera 100 mm
out along the flange's Z, looking along it, its image X along the flange's X.

IK for a following trajectory (:meth:`Robot.ik_trajectory`) is a damped
Gauss-Newton on pytorch-kinematics' Jacobian, warm-started along the
trajectory so that it stays on one configuration branch, and checked
against the joint limits; per pose it reports success and the position and
orientation residuals. Poses it cannot reach are flagged, never returned as
solved. For the IRB 2400's spherical wrist a closed-form IK
(:meth:`Robot.ik_closed_form`) sits beside it, as an oracle and a speed
reference.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch
import yaml
from scipy.spatial.transform import Rotation

from .frames import check_transform, invert_transform, make_transform

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
ROBOTS = ("abb_irb2400", "ur5")
M_TO_MM = 1000.0
#: A pose is solved when FK of the solution is within these of the target.
POSITION_TOL_MM, ORIENTATION_TOL_RAD = 1e-3, 1e-5
#: Default camera tool: 100 mm out along the flange's Z, looking along it.
DEFAULT_CAMERA2FLANGE = make_transform(np.eye(3), [0.0, 0.0, 100.0])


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


def _single_threaded(method):
    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        with torch_threads(1):
            return method(*args, **kwargs)

    return wrapper


def list_robots() -> list[str]:
    return list(ROBOTS)


def _check_poses(poses, name: str = "poses") -> np.ndarray:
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


def pose_errors(actual: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (mm) and orientation (rad) errors between (N, 4, 4) pose stacks."""
    pos = np.linalg.norm(actual[:, :3, 3] - target[:, :3, 3], axis=1)
    R = np.einsum("nji,njk->nik", target[:, :3, :3], actual[:, :3, :3])
    return pos, Rotation.from_matrix(R).magnitude()


class Robot:
    """A 6R arm: pytorch-kinematics chain, limits, camera tool; poses in R, mm.

    Parameters
    ----------
    name : ``abb_irb2400`` (default) or ``ur5``
    camera2flange : the camera tool (4x4, mm); default ``DEFAULT_CAMERA2FLANGE``
    """

    def __init__(self, name: str = "abb_irb2400", camera2flange: np.ndarray | None = None):
        if name not in ROBOTS:
            raise ValueError(f"unknown robot {name!r}; choose one of {', '.join(ROBOTS)}")
        self.name = name
        urdf = (ROBOTS_DIR / f"{name}.urdf").read_text()
        self.chain = pk.build_serial_chain_from_urdf(urdf, "tool0").to(dtype=torch.float64)
        self.joint_names = self.chain.get_joint_parameter_names()
        lower, upper = self.chain.get_joint_limits()
        self.lower, self.upper = np.array(lower), np.array(upper)
        limits = yaml.safe_load((ROBOTS_DIR / f"{name}.yaml").read_text())
        self.velocity_limits = np.array(limits["max_velocity_rad_s"], dtype=float)
        acc = limits.get("max_acceleration_rad_s2")
        self.acceleration_limits = None if acc is None else np.array(acc, dtype=float)
        self.camera2flange = check_transform(
            DEFAULT_CAMERA2FLANGE if camera2flange is None else camera2flange,
            "camera2flange",
            rigid=True,
        )
        self.flange2camera = invert_transform(self.camera2flange)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def __repr__(self) -> str:
        return f"Robot({self.name!r})"

    # ----------------------------------------------------------------- kinematics

    def _tensor(self, q) -> torch.Tensor:
        q = torch.as_tensor(np.asarray(q, dtype=float), dtype=torch.float64)
        return q.reshape(-1, self.dof)

    @_single_threaded
    def fk(self, q, frame: str = "flange") -> np.ndarray:
        """Poses (N, 4, 4, mm) of the flange (``tool0``) or the camera for joints (N, 6) rad."""
        T = self.chain.forward_kinematics(self._tensor(q)).get_matrix().numpy().copy()
        T[:, :3, 3] *= M_TO_MM
        return T @ self.camera2flange if frame == "camera" else T

    @_single_threaded
    def jacobian(self, q, frame: str = "flange") -> np.ndarray:
        """Geometric Jacobians (N, 6, 6) in R: rows 0-2 linear (mm/rad), 3-5 angular (rad/rad),
        at the flange's or the camera's origin."""
        loc = None
        if frame == "camera":
            loc = torch.as_tensor(self.camera2flange[:3, 3] / M_TO_MM, dtype=torch.float64)
        J = self.chain.jacobian(self._tensor(q), locations=loc).numpy().copy()
        J[:, :3] *= M_TO_MM
        return J

    def manipulability(self, q, frame: str = "camera") -> np.ndarray:
        """Yoshikawa's manipulability sqrt(det(J J^T)) of the position-scaled Jacobian (m, rad)."""
        J = self.jacobian(q, frame)
        J[:, :3] /= M_TO_MM
        return np.sqrt(np.abs(np.linalg.det(J @ np.transpose(J, (0, 2, 1)))))

    def within_limits(self, q, margin: float = 0.0) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1, self.dof)
        return np.all((q >= self.lower + margin) & (q <= self.upper - margin), axis=1)

    # ----------------------------------------------------------------- IK

    def _flange_targets(self, poses, frame: str) -> np.ndarray:
        P = _check_poses(poses)
        if frame not in ("flange", "camera"):
            raise ValueError(f"frame must be 'flange' or 'camera', got {frame!r}")
        return P @ self.flange2camera if frame == "camera" else P

    def _newton(
        self,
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
            J, T = self.chain.jacobian(torch.as_tensor(q[active]), ret_eef_pose=True)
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
            q[idx[keep]] = np.clip(q[idx[keep]] + step[:, :, 0], self.lower, self.upper)
        if converged is not None:
            converged.append(~active)
        return q

    def _wrap(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Shift joints by multiples of 2 pi toward ``reference`` while they stay within limits."""
        q = q.copy()
        for _ in range(2):
            for sign in (-1.0, 1.0):
                cand = q + sign * 2 * np.pi
                better = (np.abs(cand - reference) < np.abs(q - reference)) & (
                    (cand >= self.lower) & (cand <= self.upper)
                )
                q = np.where(better, cand, q)
        return q

    def _result(self, q: np.ndarray, targets: np.ndarray) -> IKResult:
        actual = self.fk(q)
        pos, rot = pose_errors(actual, targets)
        inside = self.within_limits(q)
        ok = (pos <= POSITION_TOL_MM) & (rot <= ORIENTATION_TOL_RAD) & inside
        return IKResult(q, ok, pos, rot, inside)

    @_single_threaded
    def ik(
        self, poses, frame: str = "flange", q0=None, restarts: int = 16, seed: int = 0
    ) -> IKResult:
        """IK of independent poses.

        Gauss-Newton from ``q0`` (N, 6; default the middle of the joint ranges
        with the base joint aimed at the target); where that fails, from
        ``restarts`` seeded random configurations within the limits, all in one
        batch, keeping per pose the successful one nearest ``q0``.
        """
        targets = self._flange_targets(poses, frame)
        n = len(targets)
        if q0 is None:
            # the middle of the joint ranges, with the base joint turned toward the target
            start = np.tile((self.lower + self.upper) / 2, (n, 1))
            aim = np.arctan2(targets[:, 1, 3], targets[:, 0, 3])
            start[:, 0] = np.clip(aim, self.lower[0], self.upper[0])
        else:
            start = np.broadcast_to(np.asarray(q0, float), (n, self.dof)).copy()
        res = self._result(self._wrap(self._newton(start.copy(), targets), start), targets)
        todo = np.flatnonzero(~res.success)
        if len(todo) == 0 or restarts == 0:
            return res
        rng = np.random.default_rng(seed)
        m = len(todo)
        guesses = rng.uniform(self.lower, self.upper, (m * restarts, self.dof))
        flat_targets = np.repeat(targets[todo], restarts, axis=0)
        ref = np.repeat(start[todo], restarts, axis=0)
        q = self._wrap(self._newton(guesses, flat_targets), ref)
        ok = self._result(q, flat_targets).success.reshape(m, restarts)
        dist = np.linalg.norm(q.reshape(m, restarts, self.dof) - start[todo][:, None], axis=2)
        dist[~ok] = np.inf
        joints = res.joints.copy()
        found = ok.any(axis=1)
        pick = np.argmin(dist, axis=1)
        joints[todo[found]] = q.reshape(m, restarts, self.dof)[np.flatnonzero(found), pick[found]]
        return self._result(joints, targets)

    def _coarse_to_fine(self, targets: np.ndarray, q_start: np.ndarray, factor: int = 16):
        """Joints for a path: every ``factor``-th pose solved first (recursively; the
        coarsest few in sequence, each from the one before), then all poses at once from
        the interpolated coarse solutions. Returns (joints, converged)."""
        n = len(targets)
        if n <= factor:
            # the coarsest handful: all at once from the start, then in sequence where a
            # solution lands on another branch than its predecessor's
            c: list = []
            q = self._wrap(
                self._newton(np.tile(q_start, (n, 1)), targets, converged=c), q_start[None]
            )
            conv = c[0]
            ref, misses = q_start, 0
            for i in range(n):
                if misses < 3 and (not conv[i] or np.max(np.abs(q[i] - ref)) > np.pi / 4):
                    c = []  # from a near neighbour a reachable pose converges in a few steps
                    qi = self._newton(ref[None].copy(), targets[i : i + 1], 12, converged=c)
                    q[i], conv[i] = self._wrap(qi, ref[None])[0], c[0][0]
                    misses = 0 if conv[i] else misses + 1
                if conv[i]:
                    ref, misses = q[i], 0
            return q, conv
        keys = np.unique(np.r_[np.arange(0, n, factor), n - 1])
        q_keys, c_keys = self._coarse_to_fine(targets[keys], q_start, factor)
        idx = np.arange(n)
        if c_keys.any():  # interpolate between the keyframes that converged only
            keys, q_keys = keys[c_keys], q_keys[c_keys]
            q0 = np.stack([np.interp(idx, keys, q_keys[:, j]) for j in range(self.dof)], axis=1)
        else:
            q0 = np.tile(q_start, (n, 1))
        c = []
        q = self._wrap(self._newton(q0, targets, converged=c), q0)
        return q, c[0]

    @_single_threaded
    def ik_trajectory(
        self,
        poses,
        frame: str = "flange",
        q_start=None,
        max_joint_step: float = 0.25,
        max_gap: int = 5,
    ) -> IKResult:
        """IK for a whole trajectory in one call, on one configuration branch.

        The first pose is solved from ``q_start`` (or by a multi-start solve
        that prefers the arm's mid-range). The path is then solved coarse to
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
        targets = self._flange_targets(poses, frame)
        n = len(targets)
        if q_start is None:
            q_prev = self.ik(targets[:1]).joints[0]
        else:
            q_prev = np.asarray(q_start, dtype=float).reshape(self.dof)
        if self.has_closed_form:  # a spherical wrist: the closed form, tracked
            fast = self._trajectory_closed_form(targets, q_prev, max_joint_step)
            if fast is not None:
                return fast
        q, conv = self._coarse_to_fine(targets, q_prev)
        conv = conv & self.within_limits(q)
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
                q_tail, c_tail = self._coarse_to_fine(targets[i:], ref)
                q[i:], conv[i:] = q_tail, c_tail & self.within_limits(q_tail)
            else:
                # not solved: try this pose alone from the last solved one
                c: list = []
                qi = self._wrap(
                    self._newton(ref[None].copy(), targets[i : i + 1], 12, converged=c), ref[None]
                )
                q[i], conv[i] = qi[0], bool(c[0][0]) and bool(self.within_limits(qi)[0])
            if conv[i] and np.max(np.abs(q[i] - ref)) <= max_joint_step * gap:
                continue  # the walk accepts it now
            failures += 1
            i += 1
        final = self._result(q, targets)
        # a pose left on another branch is not a solution of this trajectory
        return IKResult(
            q,
            final.success & solved,
            final.position_error_mm,
            final.orientation_error_rad,
            final.within_limits,
        )

    def _trajectory_closed_form(
        self, targets: np.ndarray, q_prev: np.ndarray, max_joint_step: float
    ) -> IKResult | None:
        """The whole trajectory from the closed form (all poses at once), on the branch
        nearest ``q_prev`` at the first pose, unwrapped along the path, and a batched Newton
        polish where a pose falls short of the tolerances. None (the numerical path takes
        over) unless every pose is solved within the tolerances and the limits and no step
        exceeds ``max_joint_step``."""
        sols = self.ik_closed_form(targets)  # (N, 8, 6), NaN where a branch has none
        first = self._wrap(sols[0], q_prev[None])
        with np.errstate(invalid="ignore"):
            dist = np.max(np.abs(first - q_prev), axis=1)
        if not np.isfinite(dist).any():
            return None
        q = sols[:, int(np.nanargmin(dist))].copy()
        if not np.isfinite(q).all():
            return None
        q[0] = self._wrap(q[:1], q_prev[None])[0]
        q = np.unwrap(q, axis=0)  # continuous through the +-pi seams
        steps = np.abs(np.diff(np.vstack([q_prev, q]), axis=0)).max(axis=1)
        if np.any(steps > max_joint_step):
            return None
        res = self._result(q, targets)
        if not bool(res.success.all()):  # a Newton polish where the closed form falls short
            res = self._result(self._newton(q, targets, 3), targets)
        return res if bool(res.success.all()) else None

    # ----------------------------------------------------------------- closed form

    @property
    def has_closed_form(self) -> bool:
        """Whether :meth:`ik_closed_form` solves this arm (a spherical wrist: the IRB 2400)."""
        return self.name == "abb_irb2400"

    @functools.cached_property
    def _wrist_geometry(self) -> dict[str, float]:
        """Dimensions (m) of a spherical-wrist arm read from the chain's joint origins."""
        if not self.has_closed_form:
            raise ValueError(f"no closed-form IK for {self.name}: its wrist is not spherical")
        offs = []
        chain = self.chain
        for frame in (chain.find_frame(n) for n in chain.get_frame_names(exclude_fixed=False)):
            if frame.joint.joint_type != "fixed":
                offs.append(frame.joint.offset.get_matrix()[0, :3, 3].numpy())
        o = np.array(offs)
        return {
            "a1": o[1, 0],  # shoulder ahead of the base axis
            "d1": o[1, 2],  # shoulder height
            "a2": o[2, 2],  # upper arm
            "a3x": o[3, 0] + o[4, 0],  # elbow to wrist centre, along the forearm
            "a3z": o[3, 2],  # elbow to forearm axis, across it
            "d6": o[5, 0],  # wrist centre to flange
        }

    def ik_closed_form(self, poses, frame: str = "flange") -> np.ndarray:
        """All closed-form solutions (N, 8, 6) of the IRB 2400 (NaN where a branch has none).

        Spherical wrist: the wrist centre lies d6 behind the flange along its
        Z; joint 1 points the arm at it (or away, the back branch), joints 2
        and 3 reach it in the arm's plane (elbow up or down), joints 4-6
        produce the rest of the orientation (wrist flipped or not), as
        intrinsic X-Y-X angles of the forearm-to-flange rotation.
        """
        g = self._wrist_geometry
        targets = self._flange_targets(poses, frame)
        R = targets[:, :3, :3]
        p = targets[:, :3, 3] / M_TO_MM
        # tool0 is link_6 turned by +90 deg about Y, so link_6's X is the flange's Z
        w = p - g["d6"] * R[:, :, 2]
        L3 = np.hypot(g["a3x"], g["a3z"])
        beta = np.arctan2(g["a3z"], g["a3x"])
        out = np.full((len(p), 8, 6), np.nan)
        R_6_tool = Rotation.from_euler("y", 90, degrees=True).as_matrix()
        for b1, back in enumerate((False, True)):
            q1 = np.arctan2(w[:, 1], w[:, 0]) + (np.pi if back else 0.0)
            q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
            r = np.hypot(w[:, 0], w[:, 1]) * (-1.0 if back else 1.0) - g["a1"]
            s = w[:, 2] - g["d1"]
            D = (r**2 + s**2 - g["a2"] ** 2 - L3**2) / (2 * g["a2"] * L3)
            for b2, sign in enumerate((1.0, -1.0)):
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
                R03 = (
                    Rotation.from_euler("z", q1[:, None]).as_matrix()
                    @ Rotation.from_euler("y", q23[:, None]).as_matrix()
                )
                R36 = np.transpose(R03, (0, 2, 1)) @ R @ R_6_tool.T
                eul = Rotation.from_matrix(R36).as_euler("XYX")  # intrinsic x-y-x
                for b3, flip in enumerate((False, True)):
                    q4, q5, q6 = eul[:, 0], eul[:, 1], eul[:, 2]
                    if flip:
                        q4, q5, q6 = q4 + np.pi, -q5, q6 + np.pi
                    q = np.concatenate([q123, np.stack([q4, q5, q6], axis=1)], axis=1)
                    q = (q + np.pi) % (2 * np.pi) - np.pi
                    q[~valid] = np.nan
                    out[:, 4 * b1 + 2 * b2 + b3] = q
        return out

    # ----------------------------------------------------------------- motion limits

    def joint_rates(self, q, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint velocities (rad/s) and accelerations (rad/s^2) along a trajectory sampled
        every ``dt`` seconds (central differences, one-sided at the ends)."""
        q = np.asarray(q, dtype=float).reshape(-1, self.dof)
        if len(q) < 3:
            raise ValueError("joint rates need at least 3 samples")
        v = np.gradient(q, dt, axis=0)
        return v, np.gradient(v, dt, axis=0)

    def check_rates(self, q, dt: float) -> dict[str, object]:
        """Peak joint speed and acceleration against the robot's limits (ratios <= 1 pass)."""
        v, a = self.joint_rates(q, dt)
        speed = np.abs(v).max(axis=0) / self.velocity_limits
        out: dict[str, object] = {
            "peak_speed_rad_s": np.abs(v).max(axis=0),
            "speed_ratio": speed,
            "speed_ok": bool(np.all(speed <= 1.0)),
            "peak_acceleration_rad_s2": np.abs(a).max(axis=0),
        }
        if self.acceleration_limits is not None:
            acc = np.abs(a).max(axis=0) / self.acceleration_limits
            out["acceleration_ratio"] = acc
            out["acceleration_ok"] = bool(np.all(acc <= 1.0))
        return out

    def following_joint_speeds(
        self, q, velocity_mm_s: np.ndarray, frame: str = "camera"
    ) -> np.ndarray:
        """Joint speeds (N, 6, rad/s) that move the camera (or flange) at a constant linear
        velocity (mm/s, in R) without turning: qdot = J^-1 [v; 0]."""
        J = self.jacobian(q, frame)
        twist = np.concatenate([np.asarray(velocity_mm_s, dtype=float), np.zeros(3)])
        return np.linalg.solve(J, np.broadcast_to(twist, (len(J), 6))[:, :, None])[:, :, 0]

    def reachable_span(
        self, poses, frame: str = "camera", velocity_mm_s: np.ndarray | None = None, q_start=None
    ) -> dict[str, object]:
        """The longest contiguous run of a pose sequence the robot can follow on one branch.

        Of 16 poses spread along the sequence, those a multi-start IK solves
        give up to three seeds (the first, the middle and the last of them,
        which may lie on different configuration branches); from each the
        poses are solved as one trajectory both ways, and the longest feasible
        run wins. A pose is feasible when it is solved within the joint limits
        and, with ``velocity_mm_s``, when the joint speeds that moving the
        camera at that velocity needs are within the robot's limits and no
        singularity lies between it and its neighbours (the Jacobian's
        determinant keeps its sign). Returns ``any``, the run's ``first`` and
        ``last`` indices, and per pose ``reachable``, ``speed_ratio`` (largest
        joint speed over its limit), ``feasible`` and ``joints``.
        """
        P = _check_poses(poses)
        n = len(P)
        best = {
            "any": False,
            "first": -1,
            "last": -1,
            "reachable": np.zeros(n, bool),
            "speed_ratio": np.full(n, np.nan),
            "feasible": np.zeros(n, bool),
            "joints": np.full((n, self.dof), np.nan),
        }
        probe = np.unique(np.linspace(0, n - 1, min(n, 16)).round().astype(int))
        first = self.ik(P[probe], frame, q0=q_start)
        hits = np.flatnonzero(first.success)
        if len(hits) == 0:
            return best
        for k in sorted({hits[0], hits[len(hits) // 2], hits[-1]}):
            run = self._span_from(P, frame, velocity_mm_s, int(probe[k]), first.joints[k])
            length = run["last"] - run["first"] if run["any"] else -1
            if length > (best["last"] - best["first"] if best["any"] else -1):
                best = run
        return best

    def _span_from(self, P, frame, velocity_mm_s, seed: int, q_seed: np.ndarray) -> dict:
        """The feasible run around ``seed``, solving both ways from ``q_seed``."""
        n = len(P)
        up = self.ik_trajectory(P[seed:], frame, q_start=q_seed)
        down = self.ik_trajectory(P[: seed + 1][::-1], frame, q_start=q_seed)
        q = np.concatenate([down.joints[::-1][:-1], up.joints])
        ok = np.concatenate([down.success[::-1][:-1], up.success])
        out = {
            "any": False,
            "first": -1,
            "last": -1,
            "reachable": ok,
            "joints": q,
            "speed_ratio": np.full(n, np.nan),
        }
        good = ok.copy()
        if velocity_mm_s is not None:
            ratio = np.full(n, np.inf)
            if ok.any():
                qd = self.following_joint_speeds(q[ok], velocity_mm_s, frame)
                ratio[ok] = np.max(np.abs(qd) / self.velocity_limits, axis=1)
                # a singularity between two samples (the Jacobian's determinant changes
                # sign) needs unbounded joint speed somewhere between them
                det = np.full(n, np.nan)
                det[ok] = np.linalg.det(self.jacobian(q[ok], frame))
                flip = np.sign(det[1:]) * np.sign(det[:-1]) < 0
                ratio[:-1][flip] = np.inf
                ratio[1:][flip] = np.inf
            out["speed_ratio"] = ratio
            good &= ratio <= 1.0
        out["feasible"] = good
        if good[seed]:
            lo = seed
            while lo > 0 and good[lo - 1]:
                lo -= 1
            hi = seed
            while hi < n - 1 and good[hi + 1]:
                hi += 1
            out.update({"any": True, "first": lo, "last": hi})
        return out

    def reachable_interval(
        self,
        template,
        x_mm: np.ndarray,
        frame: str = "camera",
        velocity_mm_s: np.ndarray | None = None,
        q_start=None,
    ) -> dict[str, object]:
        """The x-range the robot reaches for poses that differ from ``template`` only by x.

        This turns the paper's working range [P_x,min, P_x,max] into a property
        of the robot: see :meth:`reachable_span` for what counts as reachable.
        Returns ``x_min``, ``x_max`` (mm, NaN when nothing is reachable) and,
        per x, ``reachable``, ``speed_ok``, ``speed_ratio`` and ``joints``.
        """
        x = np.asarray(x_mm, dtype=float)
        if x.ndim != 1 or len(x) < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("x_mm must be an increasing 1-D grid of at least 2 values")
        T = check_transform(template, "template", rigid=True)
        poses = np.repeat(T[None], len(x), axis=0)
        poses[:, 0, 3] = x
        span = self.reachable_span(poses, frame, velocity_mm_s, q_start)
        return {
            "x_mm": x,
            "reachable": span["reachable"],
            "speed_ok": span["speed_ratio"] <= 1.0,
            "speed_ratio": span["speed_ratio"],
            "joints": span["joints"],
            "x_min": float(x[span["first"]]) if span["any"] else float("nan"),
            "x_max": float(x[span["last"]]) if span["any"] else float("nan"),
        }

    # ----------------------------------------------------------------- sensitivity

    @_single_threaded
    def offset_sensitivity(self, q, frame: str = "camera") -> np.ndarray:
        """d(pose)/d(joint origin translations) by autograd through pytorch-kinematics.

        Returns (N, 6, 3 * J): rows the camera (or flange) position (mm) and
        orientation (rotation vector, rad); columns the x, y, z translation of
        each moving joint's origin from its parent (mm), in the URDF's order.
        This is how errors in the robot's link lengths move the camera.
        """
        qt = self._tensor(q)
        # the chain's frames from the base to the flange, through pytorch-kinematics' public
        # API: each joint's origin (where the perturbation enters), its motion, the link
        chain = self.chain
        frames = [chain.find_frame(n) for n in chain.get_frame_names(exclude_fixed=False)]
        moving = [f for f in frames if f.joint.joint_type != "fixed"]
        delta = torch.zeros(len(moving), 3, dtype=torch.float64, requires_grad=True)
        tool = torch.as_tensor(
            self.camera2flange if frame == "camera" else np.eye(4), dtype=torch.float64
        )
        tool = tool.clone()
        tool[:3, 3] /= M_TO_MM
        eye = torch.eye(4, dtype=torch.float64)

        def pose_vector(d):
            T = eye.repeat(len(qt), 1, 1)
            j = 0
            for f in frames:
                J = f.joint.offset.get_matrix()[0] if f.joint.offset is not None else eye
                if f.joint.joint_type != "fixed":
                    shift = torch.zeros(4, 4, dtype=torch.float64)
                    shift[:3, 3] = d[j] / M_TO_MM
                    M = eye.repeat(len(qt), 1, 1)
                    M[:, :3, :3] = pk.axis_and_angle_to_matrix_33(f.joint.axis, qt[:, j])
                    T = T @ (J + shift) @ M
                    j += 1
                else:
                    T = T @ J
                if f.link.offset is not None:
                    T = T @ f.link.offset.get_matrix()[0]
            T = T @ tool
            R0 = T.detach()[:, :3, :3]
            # small rotation relative to the unperturbed pose: vee(R0^T R - R^T R0) / 2 in R
            S = (R0.transpose(1, 2) @ T[:, :3, :3] - T[:, :3, :3].transpose(1, 2) @ R0) / 2
            w_local = torch.stack([S[:, 2, 1], S[:, 0, 2], S[:, 1, 0]], dim=1)
            w = (R0 @ w_local[:, :, None])[:, :, 0]
            return torch.cat([T[:, :3, 3] * M_TO_MM, w], dim=1)  # (N, 6)

        # forward mode: one pass per parameter (18), whatever the number of configurations
        Jd = torch.autograd.functional.jacobian(
            pose_vector, delta, strategy="forward-mode", vectorize=True
        )  # (N, 6, J, 3)
        return Jd.reshape(len(qt), 6, -1).detach().numpy()
