"""Trajectory IK: iiir's solver against pytorch-kinematics' PseudoInverseIK, same run, both arms.

The trajectories: 600 camera poses (10 s at 60 Hz) following the paper's plate
target on the belt at 33.8 mm/s, the camera 250 mm along the plate's normal
(theta = -45 deg, phi = 28.7 deg), on the ABB IRB 2400 (the part at y = 650 mm) and on the
UR5 (a smaller arm: the part at y = 400 mm, 100 mm up). iiir solves each with
``Robot.ik_trajectory``: the arm's closed form (``iiir.kinematics.ik.closed_form``: the IRB 2400's
spherical wrist, the UR5's parallel axes) of every pose at once, on the branch of the start,
unwrapped along the path, polished by Newton where needed, with the batched numerical solver
(warm-started, one branch) as its fallback. The baseline of the ``speedup`` lines is
``pytorch_kinematics.PseudoInverseIK`` *seeded*: both solvers get the same one start
configuration (the first pose's solution), nothing else, the same tolerances (0.001 mm and
1e-5 rad) and the same torch thread count (one, the faster setting for both on small
tensors). The same solver with 10 random retries per pose within the joint limits (early
stop on the first converged retry) is printed as ``speedup_random_retries_<arm>``: it
knows less than iiir (no start), so that ratio flatters iiir. The anchor for compiled
solvers is roboticstoolbox-python's per-pose ``ik_LM`` (C++), each pose started from the
previous pose's solution (warm along the path, the same start for the first), when it is
installed (``pip install -e '.[bench]' -c constraints.txt``). Prints the median times,
success rates and worst residuals and the time per pose; the last lines are
``speedup_<arm>: X`` per arm and ``speedup: X``, the smaller of the two (seeded baseline
median over iiir median); each arm's line says what share of the poses each solver solved
to the same tolerance (iiir's worst residual) and, where the shares differ, that the ratio
is NOT over the same poses. Before them, per arm, the robot's own following window
(``iiir.inspect.timing.robot_window``) with the closed form tracked through its branches against the
numerical solver alone: ``window_speedup_<arm>``.

Usage: python benchmarks/bench_ik.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import pytorch_kinematics as pk
import torch

from iiir.frames import normal_from_angles
from iiir.inspect.targeting import camera_pose
from iiir.inspect.timing import robot_window
from iiir.kinematics import ik
from iiir.kinematics.ik import pose_residuals, torch_threads
from iiir.kinematics.robot import ROBOTS_DIR, Robot

#: Where each arm follows the plate: the target's start (mm, in R).
STARTS = {"abb_irb2400": (-300.0, 650.0, 45.0), "ur5": (-170.0, 400.0, 100.0)}


def trajectory(name: str, n: int = 600, rate_hz: float = 60.0, speed: float = 33.8) -> np.ndarray:
    normal = normal_from_angles(-45.0, 28.7)
    x0, y, z = STARTS[name]
    return np.array(
        [camera_pose([x0 + speed * k / rate_hz, y, z], normal, 250.0) for k in range(n)]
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


def rtb_anchor(robot: Robot, flange_poses: np.ndarray, q_start: np.ndarray):
    """roboticstoolbox-python's compiled ik_LM per pose, warm along the path: (joints, success,
    seconds), or None when it is not installed."""
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import roboticstoolbox as rtb

            arm = rtb.Robot.URDF(str(ROBOTS_DIR / f"{robot.name}.urdf"))
    except ImportError:
        return None
    ets = arm.ets()
    target = flange_poses.copy()
    target[:, :3, 3] /= 1000.0
    q = np.empty((len(target), robot.dof))
    ok = np.zeros(len(target), bool)
    prev = np.asarray(q_start, float)
    t0 = time.perf_counter()
    for k, T in enumerate(target):
        sol = ets.ik_LM(T, q0=prev, ilimit=30, slimit=20, tol=1e-14, joint_limits=True)
        q[k], ok[k] = sol.q, bool(sol.success)
        if ok[k]:
            prev = q[k]
    return q, ok, time.perf_counter() - t0


def measure(name: str, repeats: int) -> dict:
    robot = Robot(name)
    poses = trajectory(name)
    flange = poses @ robot.flange2camera
    q_start = robot.ik(flange[:1]).joints[0]  # the one start both solvers get
    t_iiir, t_base, t_seed, t_rtb = [], [], [], []
    rtb_out = None
    for rep in range(repeats):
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
        rtb_out = rtb_anchor(robot, flange, q_start)
        if rtb_out is not None:
            t_rtb.append(rtb_out[2])
    n = len(poses)
    med_i, med_b, med_s = np.median(t_iiir), np.median(t_base), np.median(t_seed)
    steps = np.abs(np.diff(res.joints, axis=0)).max()

    def line(label, med, ok, q):
        pos, rot = pose_residuals(robot.fk(q), flange)
        return (
            f"  {label:<24} median {med * 1e3:8.1f} ms ({med / n * 1e6:6.1f} us/pose), "
            f"success {ok.mean():6.1%}, worst {pos[ok].max():.2e} mm {rot[ok].max():.2e} rad"
        )

    print(f"{name}: {n} camera poses, 10 s at 60 Hz, part at 33.8 mm/s")
    print(line("iiir ik_trajectory:", med_i, res.success, res.joints), f"step {steps:.4f} rad")
    print(line("PseudoInverseIK seeded:", med_s, ok_seed, q_seed))
    print(line("PseudoInverseIK x10:", med_b, ok_base, q_base))
    if rtb_out is not None:
        print(line("rtb ik_LM (compiled):", np.median(t_rtb), rtb_out[1], rtb_out[0]))
    else:
        print("  rtb ik_LM (compiled):    not installed")
    pos, rot = pose_residuals(robot.fk(res.joints), flange)
    tol = (float(pos[res.success].max()), float(rot[res.success].max()))

    def solved(ok, q):
        """The share of poses a solver solved to iiir's worst residual (mm, rad)."""
        p, r = pose_residuals(robot.fk(q), flange)
        return float(np.mean(ok & (p <= max(tol[0], 1e-6)) & (r <= max(tol[1], 1e-9))))

    return {
        "seeded": med_s / med_i,
        "random": med_b / med_i,
        "iiir_solved": float(res.success.mean()),
        "seeded_solved": solved(ok_seed, q_seed),
        "random_solved": solved(ok_base, q_base),
    }


def _same(r: dict, base: str) -> str:
    """What the speedup line compares: the share of poses each side solved to the same
    tolerance (iiir's worst residual), and whether they are the same."""
    a, b = r["iiir_solved"], r[f"{base}_solved"]
    same = "the same poses" if abs(a - b) < 1e-9 else "NOT the same poses"
    return f"(solved to iiir's tolerance: iiir {a:.1%}, baseline {b:.1%}; {same})"


def window(repeats: int) -> None:
    """The robot's own following window of the first pose of each arm's trajectory
    (``iiir.inspect.timing.robot_window``: 241 samples over 120 s, solved both ways from three
    seeds), with the closed form tracked through its branches against the numerical
    solver alone (the closed forms switched off)."""
    for name in STARTS:
        robot = Robot(name)
        cam0 = trajectory(name, n=1)[0]
        times, windows = {}, {}
        for label, forms in (("closed form", ik.CLOSED_FORMS), ("numerical", ())):
            saved, ik.CLOSED_FORMS = ik.CLOSED_FORMS, forms
            try:
                ts = []
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    windows[label] = robot_window(robot, cam0, 33.8)
                    ts.append(time.perf_counter() - t0)
            finally:
                ik.CLOSED_FORMS = saved
            times[label] = np.median(ts)
        a, b = windows["closed form"], windows["numerical"]
        print(
            f"{name} robot window: closed form {times['closed form'] * 1e3:.0f} ms, numerical "
            f"{times['numerical'] * 1e3:.0f} ms (window {a.t1:.1f}-{a.t2:.1f} s against "
            f"{b.t1:.1f}-{b.t2:.1f} s); window_speedup_{name}: "
            f"{times['numerical'] / times['closed form']:.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    ratios = {name: measure(name, args.repeats) for name in STARTS}
    window(args.repeats)
    for name, r in ratios.items():
        print(f"speedup_random_retries_{name}: {r['random']:.1f} {_same(r, 'random')}")
    for name, r in ratios.items():
        print(f"speedup_{name}: {r['seeded']:.1f} {_same(r, 'seeded')}")
    print(f"speedup: {min(r['seeded'] for r in ratios.values()):.1f}", flush=True)
    if "roboticstoolbox" in sys.modules:
        os._exit(0)  # its nanobind extension prints reference-leak reports at interpreter exit


if __name__ == "__main__":
    main()
