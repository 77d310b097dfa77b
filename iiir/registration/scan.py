"""A scan as a method receives it: points in the scanner's frame, read from a file.

PLY, PCD and XYZ files in the scanner's own frame and units (mm for iiir's own
files). What the twin knows of a scan it made (its true pose) is not here: it
lies in a separate ``<stem>.truth.json`` that only :mod:`iiir.twin.scanner` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from iiir.frames import check_points
from iiir.io import atomic_path
from iiir.native import quiet_open3d

SCAN_EXTENSIONS = (".ply", ".pcd", ".xyz", ".xyzn", ".pts")


@dataclass(frozen=True)
class Scan:
    """A scan in the scanner frame S."""

    points_in_scanner: np.ndarray
    #: rows of the file that were NaN in all three coordinates (left out: see read_scan)
    points_nan: int = 0

    def __len__(self) -> int:
        return len(self.points_in_scanner)

    def save(self, path: str | Path) -> Path:
        return write_scan(path, self.points_in_scanner)

    @classmethod
    def load(cls, path: str | Path) -> Scan:
        return read_scan(path)


def write_scan(path: str | Path, points_in_scanner: np.ndarray) -> Path:
    """Write points as PLY, PCD or XYZ (by the extension), atomically."""
    path = Path(path)
    if path.suffix.lower() not in SCAN_EXTENSIONS:
        raise ValueError(f"unknown scan extension {path.suffix!r}; use .ply, .pcd or .xyz")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points_in_scanner)))
    with atomic_path(path) as tmp:
        if not o3d.io.write_point_cloud(str(tmp), cloud, write_ascii=False):
            raise OSError(f"could not write {path}")
    return path


def read_scan(path: str | Path) -> Scan:
    """Read a scan (PLY, PCD or XYZ; the scanner's frame).

    A row that is NaN in all three coordinates is a pixel without a return (how an organized
    cloud of a depth camera, a PCL ``is_dense 0`` file, marks one): it is left out and
    counted (``Scan.points_nan``). Raises ``ValueError`` for an unknown extension, an
    unreadable or empty file, or other NaN or inf coordinates.
    """
    p = Path(path)
    if p.suffix.lower() not in SCAN_EXTENSIONS:
        raise ValueError(f"scan {p}: unknown extension {p.suffix!r}; use .ply, .pcd or .xyz")
    if not p.is_file():
        raise ValueError(f"scan not found: {p}")
    with quiet_open3d():
        pcd = o3d.io.read_point_cloud(str(p), remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pcd.points)
    blank = np.all(np.isnan(pts), axis=1)
    if len(pts) == 0 or blank.all():
        raise ValueError(f"scan {p} is unreadable or holds no points")
    # checked with the blank rows in place, so that an error names the file's own row
    check_points(np.where(blank[:, None], 0.0, pts), f"scan {p}")
    return Scan(pts[~blank].copy(), points_nan=int(blank.sum()))
