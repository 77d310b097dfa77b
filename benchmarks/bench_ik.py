"""Trajectory IK: iiir's solver against pytorch-kinematics' PseudoInverseIK, same run.

The trajectory: 600 camera poses (10 s at 60 Hz) following the paper's plate
target on the belt at 33.8 mm/s, the camera 250 mm along the plate's normal
(theta = -45 deg, phi = 28.7 deg), on the ABB IRB 2400. iiir solves it with
``Robot.ik_trajectory``: for this spherical wrist the closed form of every pose at once, on
the branch of the start, unwrapped along the path, polished by Newton where needed, with the
batched numerical solver (warm-started, one branch) as its fallback. The baseline of the last line
is ``pytorch_kinematics.PseudoInverseIK`` *seeded*: both solvers get the same one start
configuration (the first pose's solution), nothing else, the same tolerances (0.001 mm and
1e-5 rad) and the same torch thread count (one, the faster setting for both on small
tensors). The same solver with 10 random retries per pose within the joint limits (early
stop on the first converged retry) is printed as an extra line, ``speedup_random_retries``:
it knows less than iiir (no start), so that ratio flatters iiir. Prints the median times,
success rates and worst residuals, the time per pose, and the closed-form IK as a speed
reference; the last line is ``speedup: X`` (seeded baseline median over iiir median).

Usage: python benchmarks/bench_ik.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pytorch_kinematics as pk
import torch

from iiir.frames import normal_from_angles
from iiir.robot import Robot, pose_errors, torch_threads
from iiir.targeting import camera_pose


def trajectory(n: int = 600, rate_hz: float = 60.0, speed: float = 33.8) -> np.ndarray:
    normal = normal_from_angles(-45.0, 28.7)
    return np.array(
        [camera_pose([-300.0 + speed * k / rate_hz, 650.0, 45.0], normal, 250.0) for k in range(n)]
    )


def baseline(robot: Robot, flange_poses: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """PseudoInverseIK with 10 retries: (joints, success) per pose."""
    torch.manual_seed(seed)
    limits = torch.tensor(np.stack([robot.lower, robot.upper], axis=1))
    ik = pk.PseudoInverseIK(
        robot.chain,
        num_retries=10,
        joint_limits=limits,
        pos_tolerance=1e-6,  # m: 0.001 mm
        rot_tolerance=1e-5,
        early_stopping_any_converged=True,
    )
    target = flange_poses.copy()
    target[:, :3, 3] /= 1000.0
    sol = ik.solve(pk.Transform3d(matrix=torch.tensor(target)))
    err = sol.err_pos + sol.err_rot
    err[~sol.converged] = np.inf
    best = torch.argmin(err, dim=1)
    q = sol.solutions[torch.arange(len(best)), best].numpy()
    return q, sol.converged_any.numpy()


def seeded_baseline(
    robot: Robot, flange_poses: np.ndarray, q_start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """PseudoInverseIK started from ``q_start`` alone, the start iiir gets: (joints, success)."""
    limits = torch.tensor(np.stack([robot.lower, robot.upper], axis=1))
    ik = pk.PseudoInverseIK(
        robot.chain,
        retry_configs=torch.tensor(np.asarray(q_start, float)[None]),
        joint_limits=limits,
        pos_tolerance=1e-6,
        rot_tolerance=1e-5,
        early_stopping_any_converged=True,
    )
    target = flange_poses.copy()
    target[:, :3, 3] /= 1000.0
    sol = ik.solve(pk.Transform3d(matrix=torch.tensor(target)))
    return sol.solutions[:, 0].numpy(), sol.converged_any.numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    robot = Robot("abb_irb2400")
    poses = trajectory()
    flange = poses @ robot.flange2camera
    q_start = robot.ik(flange[:1]).joints[0]  # the one start both solvers get
    t_iiir, t_base, t_seed, t_cf = [], [], [], []
    for rep in range(args.repeats):
        t0 = time.perf_counter()
        res = robot.ik_trajectory(poses, "camera", q_start=q_start)
        t_iiir.append(time.perf_counter() - t0)
        with torch_threads(1):
            t0 = time.perf_counter()
            q_seed, ok_seed = seeded_baseline(robot, flange, q_start)
            t_seed.append(time.perf_counter() - t0)
        with torch_threads(1):
            t0 = time.perf_counter()
            q_base, ok_base = baseline(robot, flange, rep)
            t_base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        robot.ik_closed_form(poses, "camera")
        t_cf.append(time.perf_counter() - t0)
    pos_b, rot_b = pose_errors(robot.fk(q_base), flange)
    pos_s, rot_s = pose_errors(robot.fk(q_seed), flange)
    n = len(poses)
    med_i, med_b, med_c = np.median(t_iiir), np.median(t_base), np.median(t_cf)
    med_s = np.median(t_seed)
    steps = np.abs(np.diff(res.joints, axis=0)).max()
    print(f"trajectory: {n} camera poses, 10 s at 60 Hz, part at 33.8 mm/s, {robot.name}")
    print(
        f"iiir ik_trajectory:   median {med_i * 1e3:8.1f} ms ({med_i / n * 1e6:6.1f} us/pose), "
        f"success {res.success.mean():.1%}, worst {res.position_error_mm.max():.2e} mm "
        f"{res.orientation_error_rad.max():.2e} rad, largest joint step {steps:.4f} rad"
    )
    print(
        f"PseudoInverseIK seeded: median {med_s * 1e3:6.1f} ms ({med_s / n * 1e6:6.1f} us/pose), "
        f"success {ok_seed.mean():.1%}, worst {pos_s[ok_seed].max():.2e} mm "
        f"{rot_s[ok_seed].max():.2e} rad (over converged poses)"
    )
    print(
        f"PseudoInverseIK x10:  median {med_b * 1e3:8.1f} ms ({med_b / n * 1e6:6.1f} us/pose), "
        f"success {ok_base.mean():.1%}, worst {pos_b[ok_base].max():.2e} mm "
        f"{rot_b[ok_base].max():.2e} rad (over converged poses)"
    )
    print(
        f"closed form (8 branches, numpy): median {med_c * 1e3:.1f} ms "
        f"({med_c / n * 1e6:.1f} us/pose); compiled per-pose solvers take tens of us per pose"
    )
    print(f"speedup_random_retries: {med_b / med_i:.1f}")
    print(f"speedup: {med_s / med_i:.1f}")


if __name__ == "__main__":
    main()
