"""The bundled parts, built by constructive solid geometry (manifold3d).

Each part is one closed surface without internal faces (exact boolean union
and difference), written as a binary PLY with its ``part.json``. Run
``python -m iiir.parts.shapes`` to rebuild ``datasets/parts/`` (then update
``datasets/SHA256SUMS``); the tests check that the files match this code.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import manifold3d as mf
import numpy as np
import open3d as o3d

from iiir import paper
from iiir.frames import normal_from_angles
from iiir.io import atomic_path, write_json
from iiir.parts.library import PARTS_DIR

SEGMENTS = 64
CHAMFER_MM = 12.0


def _box(size, center_xy=(0.0, 0.0), z0=0.0) -> mf.Manifold:
    """A box of ``size`` (x, y, z) whose bottom face is centred at (cx, cy, z0)."""
    sx, sy, sz = size
    return mf.Manifold.cube((sx, sy, sz), False).translate(
        (center_xy[0] - sx / 2, center_xy[1] - sy / 2, z0)
    )


def _cylinder(radius, height, center_xy=(0.0, 0.0), z0=0.0) -> mf.Manifold:
    return mf.Manifold.cylinder(height, radius, radius, SEGMENTS).translate(
        (center_xy[0], center_xy[1], z0)
    )


def plate_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Axes (u, v, n) of the paper's plate at yaw 0: n at theta = -45, phi = 28.7 deg (Fig. 10).

    u is horizontal, v points up the slope, n is the plate's outward normal.
    """
    n = normal_from_angles(paper.PLATE_THETA_DEG, paper.PLATE_PHI_DEG)
    u = np.cross([0.0, 0.0, 1.0], n)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u), n


def _plate() -> tuple[mf.Manifold, dict[str, Any]]:
    base_h, plate = 20.0, (80.0, 60.0, 4.0)
    u, v, n = plate_frame()
    # the plate's centre, so that its lowest edge sinks 0.5 mm into the base
    half_height = plate[1] / 2 * v[2] + plate[2] / 2 * n[2]
    centre = np.array([0.0, 0.0, base_h - 0.5 + half_height])
    corners = np.array(
        [
            centre + a * plate[0] / 2 * u + b * plate[1] / 2 * v + c * plate[2] / 2 * n
            for a in (-1, 1)
            for b in (-1, 1)
            for c in (-1, 1)
        ]
    )
    # the fixture: the plate's convex hull with its vertical shadow on the base (a wedge)
    shadow = corners.copy()
    shadow[:, 2] = base_h - 0.5
    wedge = mf.Manifold.hull_points(np.vstack([corners, shadow]))
    # 12 mm, 45-degree chamfers on two edges of the base: with the plate's face
    # they give the fixture visible faces whose normals span all directions,
    # so a scan from above pins its pose down in every direction (and in yaw)
    base = _box((120.0, 90.0, base_h))
    for normal in ([-1.0, 0.0, 1.0], [0.0, 1.0, 1.0]):
        nrm = np.array(normal) / np.sqrt(2.0)
        edge = np.array([-60.0 if normal[0] else 0.0, 45.0 if normal[1] else 0.0, base_h])
        on_plane = edge - CHAMFER_MM * np.array([normal[0], normal[1], 0.0])
        base = base.trim_by_plane(-nrm, float(-nrm @ on_plane))
    solid = base + wedge
    target = centre + plate[2] / 2 * n
    radius = float(np.sqrt(paper.MARK_AREA_MM2 / np.pi))
    return solid, {
        "description": "The paper's inspection object (Figs. 9-10): an 80 x 60 x 4 mm plate on a "
        "wedge fixture, its normal at theta = -45 deg from X and phi = 28.7 deg from the XY "
        "plane when resting on the belt at yaw 0, with a printed circular mark of area "
        "301.69 mm^2 (radius 9.80 mm) at its centre, the inspection target.",
        "target": {"point_mm": target, "normal": n, "standoff_mm": 250.0, "image_x_axis": u},
        "placement": {"rest": "model", "yaw_deg": [0.0, 0.0]},
        "mark": {
            "shape": "circle",
            "area_mm2": paper.MARK_AREA_MM2,
            "radius_mm": radius,
            "center_mm": target,
            "normal": n,
            "u_axis": u,
            "v_axis": np.cross(n, u),
            "face_size_mm": [plate[0], plate[1]],
        },
    }


def _bracket() -> tuple[mf.Manifold, dict[str, Any]]:
    base = _box((100.0, 60.0, 16.0))
    web = _box((100.0, 8.0, 45.0), (0.0, 26.0), 16.0)
    rib_pts = np.array(
        [[x, y, z] for x in (-45.0, -39.0) for (y, z) in ((22.5, 16.0), (22.5, 48.0), (-5.0, 16.0))]
    )
    rib = mf.Manifold.hull_points(rib_pts + [[0, 0, -0.5]])
    boss = _cylinder(9.0, 14.5, (30.0, -10.0), 15.5) - _cylinder(4.0, 40.0, (30.0, -10.0), 5.0)
    solid = base + web + rib + boss
    return solid, {
        "description": "An L-bracket with a stiffening rib and a bored boss: no symmetry.",
        "target": {
            "point_mm": [-10.0, -15.0, 16.0],
            "normal": [0.0, 0.0, 1.0],
            "standoff_mm": 200.0,
        },
        "placement": {"rest": "model", "yaw_deg": [-180.0, 180.0]},
    }


def _housing() -> tuple[mf.Manifold, dict[str, Any]]:
    body = _box((90.0, 70.0, 35.0))
    dome = _cylinder(22.0, 20.5, (15.0, 5.0), 34.5)
    tab = _box((20.5, 12.0, 18.0), (55.0, -29.0), 0.0)
    pocket = _box((20.0, 20.0, 10.0), (-25.0, -15.0), 27.0)
    solid = body + dome + tab - pocket
    return solid, {
        "description": "A housing with an off-centre cylindrical dome, a side tab and a pocket.",
        "target": {"point_mm": [15.0, 5.0, 55.0], "normal": [0.0, 0.0, 1.0], "standoff_mm": 200.0},
        "placement": {"rest": "model", "yaw_deg": [-180.0, 180.0]},
    }


def _panel() -> tuple[mf.Manifold, dict[str, Any]]:
    solid = _box((140.0, 90.0, 16.0)) + _cylinder(8.0, 2.0, (40.0, 20.0), 15.5)
    return solid, {
        "description": "A nearly planar panel, 140 x 90 x 16 mm, with one 1.5 mm high boss: "
        "seen from above it is a plane, so its pose in that plane is barely determined.",
        "target": {
            "point_mm": [-30.0, -10.0, 16.0],
            "normal": [0.0, 0.0, 1.0],
            "standoff_mm": 200.0,
        },
        "placement": {"rest": "model", "yaw_deg": [-180.0, 180.0]},
    }


def _notched_block() -> tuple[mf.Manifold, dict[str, Any]]:
    solid = _box((100.0, 60.0, 40.0)) - _box((10.0, 10.0, 6.0), (45.0, 25.0), 34.0)
    return solid, {
        "description": "A 100 x 60 x 40 mm block with a 10 x 10 x 6 mm notch at one top corner: "
        "nearly symmetric (the notch alone tells a 180 deg turn apart).",
        "target": {"point_mm": [0.0, 0.0, 40.0], "normal": [0.0, 0.0, 1.0], "standoff_mm": 200.0},
        "placement": {"rest": "model", "yaw_deg": [-180.0, 180.0]},
    }


def _box_part() -> tuple[mf.Manifold, dict[str, Any]]:
    return _box((100.0, 60.0, 40.0)), {
        "description": "A plain 100 x 60 x 40 mm box: truly symmetric, so a scan of it fits "
        "two (and more) clearly different poses equally well.",
        "target": {"point_mm": [20.0, 10.0, 40.0], "normal": [0.0, 0.0, 1.0], "standoff_mm": 200.0},
        "placement": {"rest": "model", "yaw_deg": [-180.0, 180.0]},
    }


BUILDERS = {
    "plate": _plate,
    "bracket": _bracket,
    "housing": _housing,
    "panel": _panel,
    "notched_block": _notched_block,
    "box": _box_part,
}


def build_part(name: str) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(vertices, triangles, spec) of a bundled part."""
    solid, spec = BUILDERS[name]()
    if solid.status() != mf.Error.NoError or solid.is_empty():
        raise RuntimeError(f"building {name} failed: {solid.status()}")
    mesh = solid.to_mesh()
    V = np.asarray(mesh.vert_properties, dtype=float)[:, :3]
    F = np.asarray(mesh.tri_verts, dtype=np.int64)
    return V, F, {"name": name, **spec, "mesh": f"{name}.ply"}


def write_part(folder: Path, name: str) -> Path:
    """Write one bundled part (mesh and spec) into ``folder/name/``."""
    V, F, spec = build_part(name)
    dest = Path(folder) / name
    dest.mkdir(parents=True, exist_ok=True)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F))
    with atomic_path(dest / spec["mesh"]) as tmp:
        if not o3d.io.write_triangle_mesh(str(tmp), mesh, write_ascii=False, compressed=False):
            raise OSError(f"could not write {dest / spec['mesh']}")
    write_json(dest / "part.json", spec)
    return dest


def main(argv: list[str] | None = None) -> int:
    folder = Path(argv[0]) if argv else PARTS_DIR
    for name in BUILDERS:
        print("wrote", write_part(folder, name))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
