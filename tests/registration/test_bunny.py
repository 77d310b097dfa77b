"""Real data: the Stanford bunny's range scans registered to its mesh, against the reference."""

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from iiir.datasets import BUNNY_DIR, load_bunny
from iiir.frames import apply_transform, make_transform, perpendicular
from iiir.registration import Model, pose_errors, register
from iiir.registration.scanstats import (
    ESTIMATED,
    MIN_GRID_ORDER,
    grid_elsewhere,
    grid_order,
)


@pytest.mark.parametrize("scan", ["bun000", "bun045"])
def test_bunny_scan_registers_to_the_reference_alignment(scan):
    b = load_bunny(scan)
    model = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
    res = register(model, b.points_in_scanner, "fast", viewpoint=b.viewpoint_in_scanner)
    assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, b.model2scanner, model)
    # the reference is itself an ICP alignment with ~0.1 mm median residual (see the notebook)
    assert e.rotation_deg < 0.2 and e.translation_mm < 0.3
    # the real scanner's noise is an order of magnitude below the twin's
    assert 0.05 < res.noise_mm < 0.5


def test_bunny_reference_convention():
    b = load_bunny("bun045")
    model = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
    p = (b.points_in_scanner - b.model2scanner[:3, 3]) @ b.model2scanner[:3, :3]
    assert np.median(model.distance(p)) < 0.3
    with pytest.raises(ValueError, match="unknown bunny scan"):
        load_bunny("bun999")


def _render(V, F, model2camera, noise_mm, seed, pixel_mm=0.5, distance_mm=700.0):
    """A range image of a mesh: rays from the camera's centre on a pixel grid of ``pixel_mm``
    at the mesh, Gaussian noise along the rays, no return from surfaces steeper than 75 deg."""
    scene = o3d.t.geometry.RaycastingScene()
    Vc = V @ model2camera[:3, :3].T + model2camera[:3, 3]
    scene.add_triangles(
        o3d.core.Tensor(Vc.astype(np.float32)), o3d.core.Tensor(F.astype(np.uint32))
    )
    u, v = np.meshgrid(np.arange(-200, 201), np.arange(-200, 201))
    d = np.stack([u * pixel_mm / distance_mm, v * pixel_mm / distance_mm, np.ones(u.shape)], -1)
    d = d.reshape(-1, 3) / np.linalg.norm(d.reshape(-1, 3), axis=1, keepdims=True)
    hit = scene.cast_rays(o3d.core.Tensor(np.hstack([np.zeros_like(d), d]).astype(np.float32)))
    t, n = hit["t_hit"].numpy(), hit["primitive_normals"].numpy()
    ok = np.isfinite(t) & (np.abs(np.sum(n * d, axis=1)) > np.cos(np.radians(75.0)))
    rng = np.random.default_rng(seed)
    return d[ok] * (t[ok] + rng.normal(0.0, noise_mm, ok.sum()))[:, None]


# turntable steps about the bunny's up axis (y), the top and the chin: the sides the two
# bundled real scans (bun000, bun045) do not show
OTHER_SIDES = {
    "090": ("y", 90.0),
    "180": ("y", 180.0),
    "270": ("y", 270.0),
    "315": ("y", 315.0),
    "top": ("x", 90.0),
    "chin": ("x", -60.0),
}


def _side(side):
    """The coarse reconstruction seen from one of ``OTHER_SIDES`` (:func:`_render`, 0.2 mm
    noise) in the camera's frame, with the res2 model and the truth."""
    b = load_bunny("bun000")
    model = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
    coarse = o3d.io.read_triangle_mesh(str(BUNNY_DIR / "bun_zipper_res3.ply"))
    V, F = np.asarray(coarse.vertices) * 1000.0, np.asarray(coarse.triangles)
    axis, angle = OTHER_SIDES[side]
    R = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler(axis, angle, degrees=True).as_matrix()
    truth = make_transform(R, [0.0, 0.0, 700.0] - R @ V.mean(axis=0))
    return model, _render(V, F, truth, 0.2, seed=len(side)), truth


@pytest.mark.parametrize("frame", ["camera", "centred"])
@pytest.mark.parametrize("side", list(OTHER_SIDES))
def test_the_bunny_seen_from_its_other_sides_registers(side, frame):
    """Views the bundled scans do not hold, with a surface that is not the model's: the coarser
    reconstruction (res3) rendered as a range image with 0.2 mm noise, registered to the res2
    model with no viewpoint given, in the camera's frame or, as the Stanford scans are, in a
    turned frame whose origin lies in the bunny (the viewpoint then comes from the surfaces).
    The pose comes back ok to well within the scan's noise over its extent (one-off: 0.03 to
    0.26 deg and 0.17 to 0.24 mm)."""
    model, scan, truth = _side(side)
    if frame == "centred":
        turn = Rotation.random(random_state=len(side)).as_matrix()
        moved = make_transform(turn, -turn @ scan.mean(axis=0) + [3.0, -2.0, 4.0])
        scan, truth = apply_transform(moved, scan), moved @ truth
    res = register(model, scan)
    if frame == "centred":
        assert res.viewpoint["source"].startswith(ESTIMATED), res.viewpoint["source"]
    assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, truth, model)
    assert e.rotation_deg < 1.0 and e.translation_mm < 1.0


@pytest.mark.parametrize("side", list(OTHER_SIDES))
def test_a_low_noise_range_images_lattice_rays_pass_through_its_camera(side):
    """Moved into a random frame, a range image with 0.2 mm of noise on 0.5 mm pixels shows
    its grid from far off its centre, so the grid order alone points its patches' rays
    anywhere within about 15 deg. The scatter of their points about the pixel lattice gives
    at least three rays to within 0.5 deg (one-off: four to six, their median missing the
    camera by at most 0.45 deg): they pass through the camera, and put a point turned 10 deg
    from it about the scan elsewhere."""
    _, scan, _ = _side(side)
    rng = np.random.default_rng(len(side))
    world = make_transform(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-500, 500, 3))
    pts = apply_transform(world, scan)
    camera, c = world[:3, 3], pts.mean(axis=0)
    turned = Rotation.from_rotvec(np.radians(10.0) * perpendicular(camera - c)).apply(camera - c)
    assert not grid_elsewhere(pts, camera)
    assert grid_elsewhere(pts, c + turned)


@pytest.mark.parametrize(
    "side, origin", [("top", (0.0, -200.0, 50.0)), ("chin", (150.0, 0.0, -100.0))]
)
def test_a_low_noise_scan_in_a_frame_whose_origin_looks_like_its_scanner_registers(side, origin):
    """Exported into a frame whose origin lies 180 to 210 mm beside the camera (given in the
    camera's frame), facing the scan as a scanner would: the origin passes for the
    viewpoint, and the scan's grid order from it is as high as a depth camera's from its
    own centre. From there the posed model hides part of the scan (the old code reported
    these right poses failed). The pixel lattice's rays miss the origin, so it is given
    up for the surfaces' estimate, and the right pose is ok."""
    model, scan, truth = _side(side)
    turn = Rotation.from_euler("xyz", [10.0, -20.0, 30.0], degrees=True).as_matrix()
    moved = make_transform(turn, -turn @ np.asarray(origin))
    scan, truth = apply_transform(moved, scan), moved @ truth
    assert grid_order(scan, np.zeros(3)) >= MIN_GRID_ORDER
    assert grid_elsewhere(scan, np.zeros(3))
    res = register(model, scan)
    assert res.status == "ok", res.reason
    assert res.viewpoint["source"].startswith(ESTIMATED), res.viewpoint["source"]
    e = pose_errors(res.model2scanner, truth, model)
    assert e.rotation_deg < 1.0 and e.translation_mm < 1.0
