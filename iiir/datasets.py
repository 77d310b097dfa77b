"""Bundled real data: the Stanford bunny's range scans with their reference alignment, and
the MPEG-7 CE-Shape-1 silhouettes.

``datasets/bunny/`` holds two real range scans (Cyberware 3030MS, metres, each
in its own scanner frame), the reconstructed mesh in the common (world) frame,
and ``bun.conf``, the reference alignment of each scan: x_world = R(q)^T x_scan
+ t with q = (qx, qy, qz, qw). Stanford 3D Scanning Repository, Stanford
Computer Graphics Laboratory; free for research with credit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from iiir.config import DATASETS_DIR
from iiir.frames import make_transform

BUNNY_DIR = DATASETS_DIR / "bunny"
#: MPEG-7 CE-Shape-1 Part B (Latecki, Lakaemper and Eckhardt, CVPR 2000): 600 binary
#: silhouettes, 60 classes x instances 1-10, named ``CLASS-N.png``.
MPEG7_DIR = DATASETS_DIR / "mpeg7" / "mpeg7_ce1_partB"
#: ROS-Industrial industrial_calibration's ``test_set_10x10``: 15 photos of a printed 10 x 10
#: dot grid from a robot wrist camera, with the flange poses (Apache-2.0).
DOTGRID_DIR = DATASETS_DIR / "dotgrid"
#: The range scanner's optical centre in each scan's frame (mm): the scans
#: cover 98 % of the mesh surface visible from here and ~0 % from the opposite side.
BUNNY_VIEWPOINT_MM = np.array([0.0, 110.0, 2000.0])


@dataclass(frozen=True)
class BunnyScan:
    """A real range scan (mm, its scanner frame), the mesh (mm, world) and the reference pose."""

    name: str
    points_in_scanner: np.ndarray
    mesh_vertices: np.ndarray
    mesh_triangles: np.ndarray
    model2scanner: np.ndarray  # the reference alignment, world (model) to scan
    viewpoint_in_scanner: np.ndarray


def read_bunny_conf() -> dict[str, np.ndarray]:
    """``scan name -> scan2world`` (4x4, mm) from ``bun.conf``."""
    out = {}
    for line in (BUNNY_DIR / "bun.conf").read_text().splitlines():
        parts = line.split()
        if len(parts) == 9 and parts[0] == "bmesh":
            t = np.array([float(v) for v in parts[2:5]]) * 1000.0
            q = [float(v) for v in parts[5:9]]
            R = Rotation.from_quat(q).as_matrix()
            out[parts[1].removesuffix(".ply")] = make_transform(R.T, t)
    return out


def load_bunny(scan: str = "bun045", mesh: str = "bun_zipper_res2") -> BunnyScan:
    """One bunny scan with the mesh and the reference ``model2scanner`` (all in mm)."""
    conf = read_bunny_conf()
    if scan not in conf:
        raise ValueError(f"unknown bunny scan {scan!r}; choose one of {', '.join(conf)}")
    pts = np.asarray(o3d.io.read_point_cloud(str(BUNNY_DIR / f"{scan}.ply")).points) * 1000.0
    m = o3d.io.read_triangle_mesh(str(BUNNY_DIR / f"{mesh}.ply"))
    scan2world = conf[scan]
    world2scan = np.linalg.inv(scan2world)
    return BunnyScan(
        scan,
        pts,
        np.asarray(m.vertices) * 1000.0,
        np.asarray(m.triangles).copy(),
        world2scan,
        BUNNY_VIEWPOINT_MM.copy(),
    )
