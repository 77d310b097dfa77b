"""Pose refinement: iiir's exact-surface fit against Open3D's tensor ICP and small_gicp.

Every refiner starts from the same poses, the true pose moved by 2 deg about
a random axis through the model's centroid and 3 mm in a random direction (a
coarse stage's residual error), and gets the same cleaned scan, the same
voxel and, where it takes one, the same viewpoint. The model side (samples,
normals, covariances, trees, voxel maps) is built once and not timed; the
scan side (subsampling, normals, covariances) is timed with the fit.

- ``iiir``: :func:`iiir.registration.refine_surface`, ray residuals against
  the mesh and the outline where the faces leave the pose free, on up to
  ``FINISH_POINTS`` scan points (what ``register`` finishes a pose with);
- ``o3d-tensor``: Open3D's tensor point-to-plane ICP onto the model's
  samples and their normals, correspondences within two voxels;
- ``gicp`` and ``vgicp``: small_gicp's GICP and voxelised GICP (its own
  covariances of both clouds), correspondences within two voxels, on the
  machine's cores.

Sets: twin scans of the plate (the accuracy target), of the other parts
without a symmetry, and depth-camera-twin scans of the same parts (camera
frame: the viewpoint is the origin). Per set and refiner: the median time,
rotation and target errors, and the time ratio to iiir. small_gicp is the
``bench`` extra; without it those rows are left out.

Usage: python benchmarks/bench_refinement.py [--scans N]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from iiir.frames import invert_transform, make_transform
from iiir.registration import pose_errors, quiet_open3d, refine_surface
from iiir.registration.scanstats import estimate_viewpoint, scan_spacing
from iiir.registration.steps import auto_voxel, clean_scan, subsample
from iiir.registration.verify import FINISH_POINTS
from iiir.studies import registration as ev

try:
    import small_gicp
except ImportError:  # the bench extra is not installed
    small_gicp = None

PARTS = ("plate", "bracket", "housing")
THREADS = os.cpu_count() or 1


def start_pose(model, truth, rng):
    """The truth moved by 2 deg about a random axis through the centroid and 3 mm."""
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    R = Rotation.from_rotvec(np.radians(2.0) * axis / np.linalg.norm(axis)).as_matrix()
    c = model.centroid
    turn = make_transform(R, c - R @ c)
    move = make_transform(np.eye(3), 3.0 * shift / np.linalg.norm(shift))
    return truth @ turn @ move


class Refiners:
    """The refiners with their model side built once (untimed)."""

    def __init__(self, model, voxel):
        self.model, self.voxel = model, voxel
        target = o3d.t.geometry.PointCloud(o3d.core.Tensor(model.points.astype(np.float32)))
        target.point.normals = o3d.core.Tensor(model.normals.astype(np.float32))
        self.o3d_target = target
        if small_gicp is not None:
            self.sg_target, self.sg_tree = small_gicp.preprocess_points(
                model.points, downsampling_resolution=0.5 * voxel, num_threads=THREADS
            )
            self.sg_voxels = small_gicp.GaussianVoxelMap(voxel)
            self.sg_voxels.insert(self.sg_target)

    def names(self):
        return ["iiir", "o3d-tensor"] + (["gicp", "vgicp"] if small_gicp is not None else [])

    def run(self, name, scan, T0, viewpoint):
        if name == "iiir":
            return refine_surface(self.model, scan, T0, viewpoint, max_points=FINISH_POINTS)[0]
        pts = subsample(scan, FINISH_POINTS)
        init = invert_transform(T0)  # scan frame -> model frame: the scan is the source
        if name == "o3d-tensor":
            src = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts.astype(np.float32)))
            res = o3d.t.pipelines.registration.icp(
                src,
                self.o3d_target,
                2.0 * self.voxel,
                o3d.core.Tensor(init),
                o3d.t.pipelines.registration.TransformationEstimationPointToPlane(),
                o3d.t.pipelines.registration.ICPConvergenceCriteria(1e-6, 1e-6, 30),
            )
            return invert_transform(res.transformation.numpy())
        src = small_gicp.preprocess_points(
            pts, downsampling_resolution=0.5 * self.voxel, num_threads=THREADS
        )[0]
        if name == "gicp":
            res = small_gicp.align(
                self.sg_target, src, self.sg_tree, init, registration_type="GICP",
                max_correspondence_distance=2.0 * self.voxel, num_threads=THREADS,
                max_iterations=30,
            )  # fmt: skip
        else:
            res = small_gicp.align(
                self.sg_voxels, src, init, max_correspondence_distance=2.0 * self.voxel,
                num_threads=THREADS, max_iterations=30,
            )  # fmt: skip
        return invert_transform(res.T_target_source)


def measure(scans, models, seed=0):
    """Per scan and refiner: (set, refiner, seconds, rotation deg, target mm)."""
    rng = np.random.default_rng(seed)
    rows, refiners = [], {}
    for ls in scans:
        model = models[ls.model]
        with quiet_open3d():
            voxel = auto_voxel(model, scan_spacing(ls.points))
            scan = clean_scan(ls.points, voxel)
            view = ls.viewpoint if ls.viewpoint is not None else estimate_viewpoint(scan)[0]
            key = (ls.model, round(voxel, 6))
            if key not in refiners:
                refiners[key] = Refiners(model, voxel)
                for name in refiners[key].names():  # warm up, untimed
                    refiners[key].run(name, scan, ls.truth, view)
            T0 = start_pose(model, ls.truth, rng)
            group = "plate" if ls.model == "plate" else "others"
            for name in refiners[key].names():
                t = time.perf_counter()
                T = refiners[key].run(name, scan, T0, view)
                seconds = time.perf_counter() - t
                e = pose_errors(T, ls.truth, model, ls.target)
                rows.append((f"{ls.source}, {group}", name, seconds, e.rotation_deg, e.target_mm))
    return rows


def report(rows):
    head = ("set", "refiner", "ms", "x iiir", "rot deg", "target mm")
    print("{:24s} {:11s} {:>7s} {:>7s} {:>8s} {:>9s}".format(*head))
    for group in dict.fromkeys(r[0] for r in rows):
        sub = [r for r in rows if r[0] == group]
        base = np.median([r[2] for r in sub if r[1] == "iiir"])
        for name in dict.fromkeys(r[1] for r in sub):
            mine = [r for r in sub if r[1] == name]
            t = np.median([r[2] for r in mine])
            print(
                f"{group:24s} {name:11s} {t * 1e3:7.1f} {t / base:7.2f} "
                f"{np.median([r[3] for r in mine]):8.3f} {np.median([r[4] for r in mine]):9.3f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=5, help="scans per part and set (default 5)")
    args = parser.parse_args()
    if small_gicp is None:
        print("small_gicp is not installed (pip install -c constraints.txt '.[bench]'): left out")
    seeds = range(args.scans)
    scans = [*ev.twin_scans(PARTS, seeds), *ev.depth_scans(PARTS, seeds, world_share=0.0)]
    report(measure(scans, ev.study_models(PARTS)))


if __name__ == "__main__":
    main()
