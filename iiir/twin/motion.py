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

from dataclasses import dataclass, replace

import numpy as np
import pytorch_kinematics as pk
import torch
from scipy.signal import lfilter

from iiir.kinematics.ik import M_TO_MM, single_threaded
from iiir.kinematics.robot import Robot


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
    S = offset_sensitivity(robot, q, "camera")[:, :3]
    return sigma_mm * np.sqrt(np.einsum("nij,nij->n", S, S))


@single_threaded
def offset_sensitivity(robot, q, frame: str = "camera") -> np.ndarray:
    """d(pose)/d(joint origin translations) by autograd through pytorch-kinematics.

    Returns (N, 6, 3 * J): rows the camera (or flange) position (mm) and
    orientation (rotation vector, rad); columns the x, y, z translation of
    each moving joint's origin from its parent (mm), in the URDF's order.
    This is how errors in the robot's link lengths move the camera.
    """
    qt = torch.as_tensor(np.asarray(q, dtype=float), dtype=torch.float64).reshape(-1, robot.dof)
    # the chain's frames from the base to the flange, through pytorch-kinematics' public
    # API: each joint's origin (where the perturbation enters), its motion, the link
    chain = robot.chain
    frames = [chain.find_frame(n) for n in chain.get_frame_names(exclude_fixed=False)]
    moving = [f for f in frames if f.joint.joint_type != "fixed"]
    delta = torch.zeros(len(moving), 3, dtype=torch.float64, requires_grad=True)
    tool = torch.as_tensor(
        robot.camera2flange if frame == "camera" else np.eye(4), dtype=torch.float64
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


# --------------------------------------------------------------------------- error sources


@dataclass(frozen=True)
class ErrorModel:
    """The error sources of one simulated inspection, each named and switchable.

    Attributes (the defaults are the twin's, chosen as ``ERROR_SOURCES`` documents)
    -----------------------------------------------------------------------
    calibration : plan with scanner2robot fitted to a simulated Table-1
        calibration experiment (N = 100) instead of the true one
    registration : plan with the registered pose and the normal found in the
        scan instead of the true pose and normal
    belt_speed_bias : relative error of the belt's mean speed against the plan's V
    belt_speed_fluctuation : relative std of the belt's speed fluctuation (an
        Ornstein-Uhlenbeck process with correlation time ``belt_correlation_s``)
    belt_direction_deg : the belt's true direction turned from the plan's about Z
    latency_s : the controller's command delay
    servo_tau_s : the joints' first-order response time constant
    encoder_counts : encoder counts per joint revolution (None: exact)
    timing_jitter_s : std of the image time stamps' error
    joint_offset_deg : std of the real arm's joint zero offsets (fixed per run)

    Where the magnitudes come from. Derived: the calibration (a simulated
    N = 100 experiment with Table 1's scanner noise) and the registration
    (the twin scan with the same noise). Physical reasoning: belt tracking
    within 0.2 deg; a 0.2 % mean speed error of the drive; 20 ms command
    latency and an 8 ms servo time constant (a position-controlled industrial
    arm); 20-bit encoders per joint revolution; 1 ms image time stamps; 0.01
    deg joint zero offsets (an uncalibrated arm's). Fitted: the belt's speed
    fluctuation, 1.75 % with a 0.5 s correlation time, chosen so that the
    paper's method on the twin reproduces Table 2's mean relative speed of
    0.3358 mm/s (notebook 05); nothing else is fitted.
    """

    calibration: bool = True
    registration: bool = True
    belt_speed_bias: float = 0.002
    belt_speed_fluctuation: float = 0.0175
    belt_correlation_s: float = 0.5
    belt_direction_deg: float = 0.2
    latency_s: float = 0.02
    servo_tau_s: float = 0.008
    encoder_counts: float | None = 2**20
    timing_jitter_s: float = 0.001
    joint_offset_deg: float = 0.01

    @classmethod
    def none(cls) -> ErrorModel:
        """Every error source off: the camera follows the part exactly."""
        return cls(False, False, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, None, 0.0, 0.0)

    def only(self, name: str) -> ErrorModel:
        """This model's value of one source, every other source off."""
        if name not in ERROR_SOURCES:
            raise ValueError(
                f"unknown error source {name!r}; choose one of {', '.join(ERROR_SOURCES)}"
            )
        keep = ERROR_SOURCES[name]
        off = ErrorModel.none()
        return replace(off, **{k: getattr(self, k) for k in keep})


#: The error sources and the fields that make each, with where its magnitude comes from.
ERROR_SOURCES: dict[str, tuple[str, ...]] = {
    "calibration": ("calibration",),  # derived: a simulated Table-1 calibration
    "registration": ("registration",),  # derived: the twin scan and the registration
    "belt_speed": ("belt_speed_bias", "belt_speed_fluctuation", "belt_correlation_s"),  # fitted
    "belt_direction": ("belt_direction_deg",),  # physical: a belt tracking to 0.2 deg
    "latency_and_servo": ("latency_s", "servo_tau_s"),  # physical: 20 ms, 8 ms
    "encoders": ("encoder_counts",),  # physical: 20-bit per joint revolution
    "timing_jitter": ("timing_jitter_s",),  # physical: 1 ms time stamps
    "joint_offsets": ("joint_offset_deg",),  # physical: 0.01 deg zero offsets
}


def belt_displacement(
    times_s: np.ndarray, speed_mm_s: float, errors: ErrorModel, rng: np.random.Generator
) -> np.ndarray:
    """Distance (mm) the belt has carried the part at each time (increasing times from 0).

    The speed is V (1 + bias + f(t)), f an Ornstein-Uhlenbeck process of std
    ``belt_speed_fluctuation`` and correlation time ``belt_correlation_s``,
    integrated on a 5 ms grid.
    """
    t = np.asarray(times_s, dtype=float)
    grid = np.arange(0.0, max(float(t.max()), 0.0) + 0.01, 0.005)
    f = np.zeros(len(grid))
    sigma, tau = errors.belt_speed_fluctuation, errors.belt_correlation_s
    if sigma > 0:
        a = np.exp(-0.005 / tau)  # the exact AR(1) form of the process on the grid
        kick = rng.normal(0.0, sigma * np.sqrt(1 - a**2), len(grid))
        kick[0] = rng.normal(0.0, sigma)  # start in the stationary state
        f = lfilter([1.0], [1.0, -a], kick)
    v = speed_mm_s * (1.0 + errors.belt_speed_bias + f)
    s = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * 0.005)])
    return np.interp(t, grid, s)
