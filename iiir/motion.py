"""Executed motion: how the robot's real joints depart from the planned ones, and what that
does to the camera.

The planned joint trajectory is what IK returns for the planned camera poses;
the executed one passes through the robot's error sources: a servo that lags
its command (a first-order response with time constant ``tau_s``), joint
encoders that quantise angles to ``counts_per_rev``, and kinematic errors
(joint zero offsets and link-length errors) by which the real arm differs
from its model. The camera's actual pose is the forward kinematics of the
executed joints on the real arm.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from .robot import Robot


def servo_response(q_cmd: np.ndarray, dt: float, tau_s: float) -> np.ndarray:
    """Joints that follow their command through a first-order lag (time constant tau_s).

    Discretised exactly for a command held over each step:
    q[k] = a q[k-1] + (1 - a) q_cmd[k-1], a = exp(-dt / tau), starting at rest
    on the first command.
    """
    q_cmd = np.asarray(q_cmd, dtype=float)
    if tau_s <= 0:
        return q_cmd.copy()
    a = np.exp(-dt / tau_s)
    # y[k] - a y[k-1] = (1 - a) x[k-1], with y[0] = x[0]
    y = lfilter([0.0, 1.0 - a], [1.0, -a], q_cmd - q_cmd[0], axis=0)
    return y + q_cmd[0]


def quantise(q: np.ndarray, counts_per_rev: float | None) -> np.ndarray:
    """Joint angles as encoders with ``counts_per_rev`` counts per joint revolution read them."""
    if not counts_per_rev:
        return np.asarray(q, dtype=float).copy()
    step = 2 * np.pi / counts_per_rev
    return np.round(np.asarray(q, dtype=float) / step) * step


def joint_offset_position_error(robot: Robot, q: np.ndarray, sigma_rad: float) -> np.ndarray:
    """RMS camera position error (mm) from independent joint zero-offset errors of std sigma:
    sigma sqrt(trace(J_p J_p^T)), the Jacobian from pytorch-kinematics' autograd-free form."""
    J = robot.jacobian(q, "camera")[:, :3]
    return sigma_rad * np.sqrt(np.einsum("nij,nij->n", J, J))


def link_offset_position_error(robot: Robot, q: np.ndarray, sigma_mm: float) -> np.ndarray:
    """RMS camera position error (mm) from independent errors of std sigma (mm) in every
    component of every joint origin (link lengths and offsets), by autograd."""
    S = robot.offset_sensitivity(q, "camera")[:, :3]
    return sigma_mm * np.sqrt(np.einsum("nij,nij->n", S, S))


def camera_motion_error(
    robot: Robot, q_executed: np.ndarray, camera_planned: np.ndarray, dt: float
) -> dict[str, np.ndarray]:
    """Position error of the executed camera against the plan, and its rate.

    Returns ``position_error_mm`` (N, 3), its norm, and ``relative_speed_mm_s``
    (N,): the speed of the executed camera relative to the planned one (central
    differences), which is what blurs and moves an image of a part the plan follows.
    """
    actual = robot.fk(q_executed, "camera")[:, :3, 3]
    err = actual - np.asarray(camera_planned)[:, :3, 3]
    rate = np.gradient(err, dt, axis=0)
    return {
        "position_error_mm": err,
        "position_error_norm_mm": np.linalg.norm(err, axis=1),
        "relative_speed_mm_s": np.linalg.norm(rate, axis=1),
    }
