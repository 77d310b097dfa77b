"""How the arm's own errors move its camera: joint zero offsets and link-length errors
(the sensitivity by autograd through pytorch-kinematics), and an executed path against the plan."""

from __future__ import annotations

import numpy as np
import pytorch_kinematics as pk
import torch

from iiir.kinematics.ik import M_TO_MM, single_threaded
from iiir.kinematics.robot import Robot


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
