"""The 6R robot: a differentiable model from pytorch-kinematics, limits and rates.

Forward kinematics and Jacobians come from pytorch-kinematics (float64),
batched over configurations; the robot descriptions (``iiir/kinematics/robots/*.urdf``,
metres) are converted to mm here, at the boundary: every pose in and out of
this module is a 4x4 transform in the robot base frame R in mm.

The inspection camera is a tool on the flange: ``camera2flange`` (mm,
OpenCV camera axes: Z the optical axis). The default mounts the camera 100 mm
out along the flange's Z, looking along it, its image X along the flange's X.

The IK solvers sit beside the robot in :mod:`iiir.kinematics.ik` (:meth:`Robot.ik`,
:meth:`Robot.ik_trajectory` and :meth:`Robot.ik_closed_form` call them); what
the robot can follow along the belt is the timing stage's
(:func:`iiir.inspect.timing.reachable_span`); how its link errors reach the camera is
:func:`iiir.kinematics.sensitivity.offset_sensitivity`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch
import yaml

from iiir.frames import check_transform, invert_transform, make_transform
from iiir.kinematics import ik as _ik
from iiir.kinematics.ik import M_TO_MM, single_threaded

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"
ROBOTS = ("abb_irb2400", "ur5")
#: Default camera tool: 100 mm out along the flange's Z, looking along it.
DEFAULT_CAMERA2FLANGE = make_transform(np.eye(3), [0.0, 0.0, 100.0])


def list_robots() -> list[str]:
    return list(ROBOTS)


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

    @single_threaded
    def fk(self, q, frame: str = "flange") -> np.ndarray:
        """Poses (N, 4, 4, mm) of the flange (``tool0``) or the camera for joints (N, 6) rad."""
        T = self.chain.forward_kinematics(self._tensor(q)).get_matrix().numpy().copy()
        T[:, :3, 3] *= M_TO_MM
        return T @ self.camera2flange if frame == "camera" else T

    @single_threaded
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

    # ----------------------------------------------------------------- IK (iiir.kinematics.ik)

    #: IK of independent poses (:func:`iiir.kinematics.ik.solve`)
    ik = _ik.solve
    #: IK of a following trajectory on one branch (:func:`iiir.kinematics.ik.solve_trajectory`)
    ik_trajectory = _ik.solve_trajectory
    #: All eight analytic branches (N, 8, 6), NaN where one has none
    #: (:func:`iiir.kinematics.ik.closed_form`)
    ik_closed_form = _ik.closed_form

    @property
    def has_closed_form(self) -> bool:
        """Whether :meth:`ik_closed_form` solves this arm
        (:data:`iiir.kinematics.ik.CLOSED_FORMS`)."""
        return _ik.has_closed_form(self)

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
