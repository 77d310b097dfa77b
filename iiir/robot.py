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

import functools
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
    for k, T in enumerate(P):
        check_transform(T, f"{name}[{k}]", rigid=True)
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

    def fk(self, q, frame: str = "flange") -> np.ndarray:
        """Poses (N, 4, 4, mm) of the flange (``tool0``) or the camera for joints (N, 6) rad."""
        T = self.chain.forward_kinematics(self._tensor(q)).get_matrix().numpy().copy()
        T[:, :3, 3] *= M_TO_MM
        return T @ self.camera2flange if frame == "camera" else T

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

    def _newton(self, q: np.ndarray, targets: np.ndarray, iterations: int = 30) -> np.ndarray:
        """Damped Gauss-Newton on all poses at once; returns the joints (N, 6)."""
        q = q.copy()
        tgt_p = targets[:, :3, 3] / M_TO_MM
        tgt_R = targets[:, :3, :3]
        for _ in range(iterations):
            J, T = self.chain.jacobian(torch.as_tensor(q), ret_eef_pose=True)
            J, T = J.numpy(), T.numpy()
            e = np.empty((len(q), 6))
            e[:, :3] = tgt_p - T[:, :3, 3]
            e[:, 3:] = Rotation.from_matrix(
                tgt_R @ np.transpose(T[:, :3, :3], (0, 2, 1))
            ).as_rotvec()
            err = np.linalg.norm(e, axis=1)
            active = err > 1e-12
            if not active.any():
                break
            Ja = J[active]
            JJt = Ja @ np.transpose(Ja, (0, 2, 1))
            lam = (1e-3 * err[active] ** 2)[:, None, None] * np.eye(6)  # Levenberg-Marquardt
            step = np.transpose(Ja, (0, 2, 1)) @ np.linalg.solve(JJt + lam, e[active][:, :, None])
            q[active] += step[:, :, 0]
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

    def ik(
        self, poses, frame: str = "flange", q0=None, restarts: int = 16, seed: int = 0
    ) -> IKResult:
        """IK of independent poses: Gauss-Newton from ``q0`` (N, 6) or, where that fails, from
        seeded random restarts within the limits; the solution nearest ``q0`` (or the limits'
        middle) among the successful ones is kept."""
        targets = self._flange_targets(poses, frame)
        n = len(targets)
        home = (self.lower + self.upper) / 2
        start = np.broadcast_to(home if q0 is None else np.asarray(q0, float), (n, self.dof))
        q = self._newton(np.array(start), targets)
        res = self._result(self._wrap(q, start), targets)
        rng = np.random.default_rng(seed)
        for _ in range(restarts):
            todo = ~res.success
            if not todo.any():
                break
            guess = rng.uniform(self.lower, self.upper, (int(todo.sum()), self.dof))
            q_new = self._wrap(self._newton(guess, targets[todo]), start[todo])
            new = self._result(q_new, targets[todo])
            q = res.joints.copy()
            q[np.flatnonzero(todo)[new.success]] = q_new[new.success]
            res = self._result(q, targets)
        return res

    def ik_trajectory(
        self, poses, frame: str = "flange", q_start=None, keyframe_step: int = 16
    ) -> IKResult:
        """IK for a whole trajectory in one call, on one configuration branch.

        Keyframes every ``keyframe_step`` poses are solved in sequence, each
        warm-started from the one before (the first from ``q_start`` or a
        multi-start solve that prefers the arm's mid-range); the poses between
        keyframes start from the interpolated keyframe solutions and are
        solved together. Any pose whose solution jumps from its neighbour's
        (a branch flip) is solved again from its neighbour's.
        """
        targets = self._flange_targets(poses, frame)
        n = len(targets)
        if q_start is None:
            first = self.ik(targets[:1])
            q_prev = first.joints[0]
        else:
            q_prev = np.asarray(q_start, dtype=float).reshape(self.dof)
        keys = np.unique(np.r_[np.arange(0, n, keyframe_step), n - 1])
        q_keys = np.empty((len(keys), self.dof))
        for i, k in enumerate(keys):
            q_k = self._newton(q_prev[None], targets[k : k + 1])[0]
            q_k = self._wrap(q_k[None], q_prev[None])[0]
            q_keys[i] = q_k
            if self._result(q_k[None], targets[k : k + 1]).success[0]:
                q_prev = q_k
        # interpolate between keyframes and solve all poses together
        idx = np.arange(n)
        q0 = np.stack([np.interp(idx, keys, q_keys[:, j]) for j in range(self.dof)], axis=1)
        q = self._wrap(self._newton(q0, targets), q0)
        # repair branch jumps sequentially from the neighbour
        res = self._result(q, targets)
        for i in range(1, n):
            if np.max(np.abs(q[i] - q[i - 1])) > 0.25 or not res.success[i]:
                qi = self._newton(q[i - 1][None], targets[i : i + 1])[0]
                q[i] = self._wrap(qi[None], q[i - 1][None])[0]
        return self._result(q, targets)

    # ----------------------------------------------------------------- closed form

    @functools.cached_property
    def _wrist_geometry(self) -> dict[str, float]:
        """Dimensions (m) of a spherical-wrist arm read from the chain's joint origins."""
        if self.name != "abb_irb2400":
            raise ValueError(f"no closed-form IK for {self.name}: its wrist is not spherical")
        offs = []
        for frame in self.chain._serial_frames:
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
