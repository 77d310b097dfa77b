"""The Yamaha YK250X SCARA of Kwon et al.: a pytorch-kinematics chain, closed-form
inverse kinematics, and joint-space moves with speed and acceleration limits.

The chain is ``iiir/kinematics/robots/scara/yamaha_yk250x.urdf`` (its sources are cited there);
joints: two arm rotations (rad), the quill's Z (m in the URDF, mm here) and its roll.
Positions are the quill's end in the robot frame, mm.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytorch_kinematics as pk
import torch
import yaml

SCARA_DIR = Path(__file__).resolve().parent / "robots" / "scara"
M_TO_MM = 1000.0


@dataclass(frozen=True)
class Move:
    """A synchronized joint move: every joint starts and stops together (trapezoidal)."""

    q0: np.ndarray
    q1: np.ndarray
    duration: float  # s

    def at(self, t) -> np.ndarray:
        """Joints at time(s) t from the move's start (the same profile shape for all joints)."""
        s = _unit_profile(np.clip(np.asarray(t, float) / max(self.duration, 1e-12), 0.0, 1.0))
        return self.q0 + np.multiply.outer(s, self.q1 - self.q0)


def _unit_profile(u: np.ndarray) -> np.ndarray:
    """A trapezoidal profile over unit time: a quarter accelerating, a quarter braking."""
    a = 1.0 / (0.25 * 0.75)  # unit distance in unit time with 1/4 ramps
    return np.where(
        u < 0.25,
        0.5 * a * u**2,
        np.where(u < 0.75, 0.5 * a * 0.0625 + a * 0.25 * (u - 0.25), 1 - 0.5 * a * (1 - u) ** 2),
    )


class Scara:
    """The YK250X: FK (pytorch-kinematics), IK (closed form), move times."""

    def __init__(self, name: str = "yamaha_yk250x"):
        path = SCARA_DIR / f"{name}.urdf"
        if not path.is_file():
            raise ValueError(f"unknown SCARA {name!r}")
        self.name = name
        self.chain = pk.build_serial_chain_from_urdf(path.read_text(), "tool0").to(
            dtype=torch.float64
        )
        lower, upper = self.chain.get_joint_limits()
        self.lower, self.upper = np.array(lower, float), np.array(upper, float)
        self.lower[2] *= M_TO_MM
        self.upper[2] *= M_TO_MM
        spec = yaml.safe_load((SCARA_DIR / f"{name}.yaml").read_text())
        self.max_velocity = np.array(spec["max_velocity"], float) * [1, 1, M_TO_MM, 1]
        self.max_acceleration = np.array(spec["max_acceleration"], float) * [1, 1, M_TO_MM, 1]
        self.max_speed_mm_s = float(spec["max_speed_mm_s"])
        self.repeatability_mm = float(spec["repeatability_mm"])
        # the arm lengths from the chain itself: stretched out, and with the elbow square
        self.reach_mm = float(self.fk([0, 0, 0, 0])[0, 0])
        self.l1, self.l2 = (float(v) for v in self.fk([0, np.pi / 2, 0, 0])[0, :2])

    def scaled(self, speed_factors=(1.0,) * 4, acceleration_factors=(1.0,) * 4) -> Scara:
        """The same arm with each joint's speed and acceleration limits scaled: a real arm's
        measured limits against its catalogue's."""
        other = copy.copy(self)
        other.max_velocity = self.max_velocity * np.asarray(speed_factors, float)
        other.max_acceleration = self.max_acceleration * np.asarray(acceleration_factors, float)
        return other

    def fk(self, q) -> np.ndarray:
        """(N, 4): the quill's x, y, z (mm) and roll (rad) for joints (N, 4) (Z in mm)."""
        q = np.atleast_2d(np.asarray(q, float)).copy()
        q[:, 2] /= M_TO_MM
        T = self.chain.forward_kinematics(torch.as_tensor(q)).get_matrix().numpy()
        yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
        return np.column_stack([T[:, :3, 3] * M_TO_MM, yaw])

    def ik(self, xyz, roll: float = 0.0, elbow: str = "right") -> np.ndarray:
        """Joints (4,) that put the quill at xyz (mm) with the given roll; ``ValueError`` when
        out of reach or of the joints' ranges."""
        x, y, z = (float(v) for v in np.asarray(xyz, float).ravel()[:3])
        r2 = x * x + y * y
        c2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if not -1.0 <= c2 <= 1.0:
            raise ValueError(f"({x:.1f}, {y:.1f}) mm is out of the SCARA's reach")
        sols = []
        for sign in (1.0, -1.0) if elbow == "right" else (-1.0, 1.0):
            q2 = sign * np.arccos(c2)
            q1 = np.arctan2(y, x) - np.arctan2(self.l2 * np.sin(q2), self.l1 + self.l2 * np.cos(q2))
            q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
            q4 = roll - q1 - q2
            q = np.array([q1, q2, z, q4])
            if np.all(q >= self.lower - 1e-9) and np.all(q <= self.upper + 1e-9):
                sols.append(q)
        if not sols:
            raise ValueError(f"({x:.1f}, {y:.1f}, {z:.1f}) mm is outside the joints' ranges")
        return sols[0]

    def move(self, q0, q1, speed_percent: float = 100.0) -> Move:
        """The synchronized move from q0 to q1 at a speed setting (1-100 % of each joint's
        limit; accelerations at their limits): its duration is the slowest joint's."""
        if not 1 <= speed_percent <= 100:
            raise ValueError(f"the speed setting must be 1 to 100 %, got {speed_percent}")
        q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
        d = np.abs(q1 - q0)
        v = self.max_velocity * speed_percent / 100.0
        a = self.max_acceleration
        # trapezoid (or triangle) time per joint, then the profile shared by all
        t_tri = 2 * np.sqrt(d / a)
        t_trap = d / v + v / a
        t = np.where(d * a < v * v, t_tri, t_trap)
        return Move(q0, q1, float(np.max(t)) if len(t) else 0.0)
