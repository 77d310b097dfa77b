"""Registration against known truth: the twin, a second scanner model, another cell, symmetric
and wrong models. Right poses come back ok; a wrong pose never does."""

from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from iiir.frames import apply_transform, make_transform, perpendicular
from iiir.inspect.cell import Belt, Cell
from iiir.parts.library import list_parts, load_part
from iiir.registration import (
    Model,
    carry_normal,
    carry_target,
    estimate_viewpoint,
    load_model,
    model_symmetries,
    pose_errors,
    refine_surface,
    register,
    scan_stats,
    search,
    verify,
)
from iiir.registration.model import outward_triangles, scan_tree, wound_alike
from iiir.registration.scanstats import (
    FROM_GRID,
    MIN_GRID_ORDER,
    _lattice_ray,
    grid_elsewhere,
    grid_order,
    grid_viewpoint,
)
from iiir.registration.verify import MIN_EVIDENCE, MIN_LOG_LR, MIN_TWIN_LOG_LR, Scorer
from iiir.registration.visibility import seen_through
from iiir.studies import registration as evaluation
from iiir.twin.cell import scanner_for, twin_cell
from iiir.twin.depthcam import DepthCameraModel, depth_scan_part
from iiir.twin.scanner import scan_part

CELL = twin_cell()


@pytest.fixture(scope="module")
def models():
    return {}


def _model(models, name):
    if name not in models:
        models[name] = Model.from_part(load_part(name))
    return models[name]


def _register(model, scan, method=None, cell=CELL, **kw):
    """What `iiir register --cell` does: the cell's belt, cameras and scanner noise."""
    return register(model, scan.points_in_scanner, method, **cell.registration_inputs(), **kw)


def _errors(res, scan, model, part):
    sym = model_symmetries(model)
    return pose_errors(res.model2scanner, scan.model2scanner, model, part.target_in_model, sym)


def test_eq7_carries_the_target():
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    np.testing.assert_allclose(carry_target(T, [1.0, 0.0, 0.0]), [1.0, 3.0, 3.0])
    np.testing.assert_allclose(carry_normal(T, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plate_pose_is_recovered_within_its_statistical_bound(models, seed):
    """The plate's fixture shows faces in all directions, so its pose is fixed by the surfaces:
    the twin's Monte Carlo gives RMS errors of about 0.2 mm and 0.2 deg (notebook 02); allow
    three times that."""
    part = load_part("plate")
    scan = scan_part(part, seed=seed)
    res = _register(_model(models, "plate"), scan)
    assert res.method == "prior" and res.status == "ok", res.reason
    e = _errors(res, scan, _model(models, "plate"), part)
    assert e.target_mm < 0.6 and e.rotation_deg < 0.6
    assert res.pose_std.outline_held_directions == 0
    # the predicted std is of the size of the errors the Monte Carlo sees
    assert 0.05 < res.pose_std.translation_mm < 0.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_outline_fixes_what_a_flat_top_leaves_free(models, seed):
    """A box's top face alone, seen from above: the surfaces fix height and tilt, only the
    outline fixes x, y and yaw. From a start 2.5 mm and 1 deg off in those, the refinement
    comes back to within the top's sampling (1 mm samples along its edges); without the
    outline the surfaces leave the start's offset where it was."""
    model = _model(models, "box")
    top = model.points[model.normals[:, 2] > 0.99]
    rng = np.random.default_rng(seed)
    turn = Rotation.from_euler("xyz", [180, 0, rng.uniform(0, 360)], degrees=True)
    truth = make_transform(turn.as_matrix(), rng.uniform(-50, 50, 3) + [0, 0, 600])
    scan = apply_transform(truth, top + rng.normal(0, 0.1, top.shape) * [0, 0, 1])
    view = apply_transform(truth, (model.centroid + [0, 0, 800.0])[None])
    yaw = make_transform(Rotation.from_euler("z", 1.0, degrees=True).as_matrix(), [0, 0, 0])
    start = truth @ make_transform(np.eye(3), [2.0, -1.5, 0.0]) @ yaw

    def offset(outline):
        d = np.linalg.inv(truth) @ refine_surface(model, scan, start, view, outline=outline)[0]
        turned = np.degrees(Rotation.from_matrix(d[:3, :3]).magnitude())
        assert abs(d[2, 3]) < 0.05  # the surfaces fix the height either way
        return np.linalg.norm(d[:2, 3]), turned

    shift, turned = offset(outline=True)
    assert shift < 0.3 and turned < 0.4, (shift, turned)
    shift, turned = offset(outline=False)
    assert shift > 2.0 and turned > 0.9, (shift, turned)


@pytest.mark.parametrize("method", ["prior", "general"])
@pytest.mark.parametrize("name", ["bracket", "housing"])
def test_non_symmetric_parts_come_back_ok_and_right(models, name, method):
    part = load_part(name)
    scan = scan_part(part, seed=21)
    res = _register(_model(models, name), scan, method)
    assert res.status == "ok", res.reason
    e = _errors(res, scan, _model(models, name), part)
    assert e.rotation_deg < 2.0 and e.target_mm < 2.0


def test_symmetric_box_is_one_answer_with_its_symmetries(models):
    """The box's half turns are symmetries of the model itself: one answer, reported ok, the
    symmetries listed, the pose canonical: of the equivalent poses, the one whose inspection
    target faces the scanner most (the camera can be sent there)."""
    part = load_part("box")
    model = _model(models, "box")
    scan = scan_part(part, seed=4)
    res = _register(model, scan)
    assert res.status == "ok", res.reason
    turns = res.symmetries["turns"]
    assert len(turns) == 3 and all(t["angle_deg"] == pytest.approx(180.0, abs=0.5) for t in turns)
    e = _errors(res, scan, model, part)
    assert e.rotation_deg < 2.0 and e.translation_mm < 2.0
    view = CELL.viewpoints_in_scanner.mean(axis=0)

    def facing(T):
        p = carry_target(T, part.target_in_model)
        return carry_normal(T, part.normal_in_model) @ (view - p) / np.linalg.norm(view - p)

    assert facing(res.model2scanner) > 0.9
    for T in model_symmetries(model).equivalents(res.model2scanner):
        assert facing(res.model2scanner) >= facing(T) - 1e-3


def test_symmetries_of_known_shapes():
    """Known groups: a hexagonal prism (D6: 11 turns besides the identity), a cylinder (a
    continuous axis and a half turn across it), an asymmetric part (none)."""
    hexagon = o3d.geometry.TriangleMesh.create_cylinder(radius=30, height=80, resolution=6, split=1)
    cylinder = o3d.geometry.TriangleMesh.create_cylinder(radius=25, height=70, resolution=64)
    R = Rotation.from_euler("xyz", [0.3, 0.5, 0.2]).as_matrix()  # not along the frame's axes
    found = []
    for mesh in (hexagon, cylinder):
        V = np.asarray(mesh.vertices) @ R.T + [10.0, 20.0, 5.0]
        found.append(model_symmetries(Model.from_mesh("m", V, np.asarray(mesh.triangles), 1.0)))
    assert len(found[0].turns) == 11 and not found[0].continuous_axes
    axis = found[1].continuous_axes[0][0]
    assert abs(axis @ (R @ [0, 0, 1.0])) == pytest.approx(1.0, abs=1e-3)
    assert len(found[1].turns) == 1
    assert not model_symmetries(Model.from_part(load_part("bracket"))).any


def test_a_models_symmetries_are_the_same_in_every_process():
    """Open3D's ICP refines each turn with sums over threads in an order that varies: the
    box's refined turns differed in their last digits in each of 10 processes, and with them
    the canonical pose of one of its scans in 1 of 8 (one-off). Settled, two processes agree
    bit for bit (a hexagonal prism off the frame's axes: its turns are all refined)."""
    import subprocess
    import sys

    code = (
        "import hashlib, numpy as np, open3d as o3d\n"
        "from scipy.spatial.transform import Rotation\n"
        "from iiir.registration import Model, model_symmetries\n"
        "m = o3d.geometry.TriangleMesh.create_cylinder(radius=30, height=80, resolution=6)\n"
        "R = Rotation.from_euler('xyz', [0.3, 0.5, 0.2]).as_matrix()\n"
        "V = np.asarray(m.vertices) @ R.T + [10.0, 20.0, 5.0]\n"
        "s = model_symmetries(Model.from_mesh('m', V, np.asarray(m.triangles), 1.0))\n"
        "print(len(s.turns), hashlib.sha1(np.stack(s.turns).tobytes()).hexdigest())\n"
    )
    out = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        for _ in range(2)
    ]
    assert out[0].stdout.split()[0] == "11"
    assert out[0].stdout == out[1].stdout


@pytest.mark.parametrize(
    "name, seed, method",
    [("panel", 120, "prior"), ("panel", 127, "prior"), ("notched_block", 3, "general")],
)
def test_a_near_symmetric_twin_is_never_passed_as_ok(models, name, seed, method):
    """The panel's 1.5 mm boss lies below the twin's 2.3 mm noise, the block's notch is small:
    their turned twins explain the scans nearly as well. An ok must be the right pose, and the
    right pose must be among the candidates."""
    part = load_part(name)
    model = _model(models, name)
    scan = scan_part(part, seed=seed)
    res = _register(model, scan, method)
    errs = [
        pose_errors(c.model2scanner, scan.model2scanner, model, part.target_in_model)
        for c in res.candidates
    ]
    assert min(e.rotation_deg for e in errs) < 2.0
    if res.status == "ok":
        assert errs[0].rotation_deg < 2.0 and errs[0].target_mm < 2.0, res.reason
    else:
        assert res.status == "ambiguous", res.reason


@pytest.mark.parametrize("method", ["general", "prior"])
def test_the_notch_tells_the_block_from_its_twin(models, method):
    """The block's 6 mm notch lies within three of the twin's 2.3 mm noise stds, so the turned
    twin is off by little per point (evidence about 0.02 noise variances), but on many points
    that are not one patch: the likelihood ratio against the twin is very strong, and the
    right pose comes back ok."""
    part, model = load_part("notched_block"), _model(models, "notched_block")
    scan = scan_part(part, seed=101)
    res = _register(model, scan, method)
    assert res.status == "ok", res.reason
    assert _errors(res, scan, model, part).rotation_deg < 3.0
    runner_up = res.candidates[1]
    assert runner_up.evidence < MIN_EVIDENCE <= MIN_LOG_LR <= runner_up.likelihood_ratio


def test_the_design_effect_is_one_for_independent_noise_and_grows_where_residuals_run_together():
    """Points on the box's top face with independent noise count one each (the estimate's
    std is about sqrt(2 / cells), 0.13 here); a wave of the noise's amplitude, longer than a
    cell, makes its points run together: several of them count as one."""
    model = Model.from_part(load_part("box"))
    rng = np.random.default_rng(3)
    xy = rng.uniform([-45, -25], [45, 25], (3000, 2))
    top = model.points[:, 2].max()
    sigma = 0.5
    noise = rng.normal(0, sigma, 3000)
    for wave, low, high in ((0.0, 1.0, 1.6), (sigma, 5.0, np.inf)):
        z = top + noise + wave * np.sin(2 * np.pi * xy[:, 0] / 60.0)
        pts = np.column_stack([xy, z])
        scorer = Scorer(model, pts, np.array([[0, 0, 500.0]]), scan_stats(pts))
        assert low <= scorer.design_effect(np.eye(4), 3 * sigma) < high


def test_flying_pixels_at_a_depth_edge_are_not_seen_through():
    """Points behind the box's top face along rays that pass within a pixel footprint of its
    edge (a depth camera mixes the two depths there) are not free-space violations; the same
    points behind the middle of the face are."""
    model = Model.from_part(load_part("box"))
    top = model.points[:, 2].max()
    view = np.array([[0.0, 0.0, top + 500.0]])
    rng = np.random.default_rng(4)
    # rays to points just inside the top face's long edge (y = 30), then 20 mm farther
    at_edge = np.column_stack([rng.uniform(-40, 40, 50), np.full(50, 29.5), np.full(50, top)])
    middle = np.column_stack([rng.uniform(-40, 40, 50), rng.uniform(-10, 10, 50), np.full(50, top)])
    for rays_to, flying in ((at_edge, True), (middle, False)):
        d = rays_to - view
        behind = view + d * (1 + 20.0 / np.linalg.norm(d, axis=1, keepdims=True))
        plain = seen_through(model, np.eye(4), behind, view, gate=3.0)
        edge = seen_through(model, np.eye(4), behind, view, gate=3.0, edge_mm=2.0)
        assert plain.all()
        assert not edge.any() if flying else edge.all()


@pytest.mark.parametrize("method, seed", [("fast", 0), ("general", 17)])
def test_the_right_pose_of_a_near_symmetric_part_is_among_the_candidates(models, method, seed):
    """A depth-camera scan of the notched block whose turned twin explains it nearly as well
    (FPFH + FGR lands on the twin). The right pose must be scored, whatever the search's
    contenders are: the method's own pose is refined beside them, not in place of one, and
    the refined answer's twin is refined too. The twin never comes back ok; the right pose
    does."""
    part, model = load_part("notched_block"), _model(models, "notched_block")
    scan = depth_scan_part(part, seed=7919 * 2 + sum(map(ord, "notched_block")))
    sym = model_symmetries(model)

    def rotation_error(T):
        return pose_errors(T, scan.model2scanner, model, part.target_in_model, sym).rotation_deg

    res = register(model, scan.points_in_scanner, method, seed=seed)
    assert min(rotation_error(c.model2scanner) for c in res.candidates) < 2.0
    # the scan tells the two apart (the twin's 2 log LR is 380 or more, against 20 needed):
    # the right pose, ok
    assert res.status == "ok" and rotation_error(res.model2scanner) < 2.0, res.reason


@pytest.mark.parametrize(
    "scanned, model, methods",
    [
        ("bracket", "housing", ("prior", "general")),
        ("plate", "panel", ("prior", "general")),
        ("housing", "notched_block", ("prior", "general")),
    ],
)
def test_a_scan_of_the_wrong_part_is_never_ok(models, scanned, model, methods):
    """Against the wrong model never ok; against its own model the same scan is ok and right
    (the rule can say ok: a status that never did would pass the first half alone)."""
    part = load_part(scanned)
    scan = scan_part(part, seed=8)
    for method in methods:
        res = _register(_model(models, model), scan, method)
        assert res.status != "ok", (method, res.reason)
        own = _register(_model(models, scanned), scan, method)
        e = _errors(own, scan, _model(models, scanned), part)
        assert own.status == "ok" and e.rotation_deg < 2.0 and e.translation_mm < 2.0, (
            method,
            own.reason,
            e,
        )


@pytest.mark.parametrize("name", list_parts())
def test_a_depth_cameras_pixel_grid_is_seen_from_its_centre_only(name):
    """A depth camera's scan in its own frame lies on its pixel rays; moved into another frame,
    or taken by the stereo twin, it shows no grid from the frame's origin."""
    part = load_part(name)
    rng = np.random.default_rng(sum(map(ord, name)))
    for seed in (5, 6):
        scan = depth_scan_part(part, seed=seed).points_in_scanner
        assert grid_order(scan, np.zeros(3)) >= MIN_GRID_ORDER
        turn = Rotation.random(random_state=rng)
        world = make_transform(turn, rng.uniform(-500, 500, 3))
        assert grid_order(apply_transform(world, scan), np.zeros(3)) < MIN_GRID_ORDER
        stereo = scan_part(part, seed=seed).points_in_scanner
        assert grid_order(stereo, np.zeros(3)) < MIN_GRID_ORDER


def test_a_depth_cameras_centre_is_found_from_its_pixel_grid_in_any_frame():
    """Moved into a random world frame, a depth camera's scan still lies on the camera's
    pixel rays: the centre found from the grid of six patches lies along the camera's
    direction from the scan (within 3 deg; one-off over 48 exported scans of the six parts:
    41 found, at most 2.1 deg off and 43 % off in distance). A scan sampled on no grid (the
    stereo twin's) has none."""
    found = 0
    for name in list_parts():
        part = load_part(name)
        rng = np.random.default_rng(sum(map(ord, name)))
        for seed in (5, 6):
            scan = depth_scan_part(part, seed=seed).points_in_scanner
            world = make_transform(Rotation.random(random_state=rng), rng.uniform(-500, 500, 3))
            pts = apply_transform(world, scan)
            x = grid_viewpoint(pts)
            if x is None:
                continue
            found += 1
            camera, c = world[:3, 3], pts.mean(axis=0)
            u, w = (x - c) / np.linalg.norm(x - c), (camera - c) / np.linalg.norm(camera - c)
            assert np.degrees(np.arccos(min(u @ w, 1.0))) < 3.0, name
            assert abs(np.linalg.norm(x - c) / np.linalg.norm(camera - c) - 1) < 0.5, name
            assert grid_viewpoint(scan_part(part, seed=seed).points_in_scanner) is None
    assert found >= 9  # of 12


def _pixel_patch(tilt_deg, noise_mm, lateral_px, seed, focal_px=600.0, depth_mm=500.0):
    """A 17 x 17 pixel patch of a plane seen by a pinhole camera at the origin, around pixel
    (50, 30) (5.5 deg off the optical axis), its normal tilted from the patch's ray; noise
    along each pixel's ray and across the pixel grid. Returns (points, the patch's ray
    toward the camera)."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(42, 59), np.arange(22, 39))
    u = u.ravel() + rng.normal(0, lateral_px, u.size)
    v = v.ravel() + rng.normal(0, lateral_px, v.size)
    rays = np.stack([u / focal_px, v / focal_px, np.ones_like(u)], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    c = np.array([50 / focal_px, 30 / focal_px, 1.0])
    c /= np.linalg.norm(c)
    normal = Rotation.from_rotvec(np.radians(tilt_deg) * perpendicular(c)).apply(-c)
    t = depth_mm * (c @ normal) / (rays @ normal)
    return rays * (t + rng.normal(0, noise_mm, t.size))[:, None], -c


@pytest.mark.parametrize("tilt", [0.0, 30.0, 60.0])
@pytest.mark.parametrize("noise_mm, off_deg", [(0.1, 10.0), (1.0, 3.0)])
def test_a_patchs_ray_is_the_direction_its_points_scatter_along_about_their_pixel_grid(
    tilt, noise_mm, off_deg
):
    """Points on exact pixel rays (a depth camera's deprojection) at a noisy depth: about a
    smooth surface over their pixels they scatter along the ray only. Sought from as far off
    as the grid order leaves it (10 deg at a tenth of the 0.8 mm pixel in noise, 3 deg at
    more than a pixel: the twin's grid-order rays are 1.6 deg off at the median, 3.1 at the
    90th percentile), the ray comes back within four of its own standard errors, plus 0.1
    deg for the rays' spread over the patch (0.8 deg across it; one-off over 20 seeds: within
    2.9 standard errors, which were 0.04 to 0.06 deg). Scattered points show no lattice."""
    for seed in range(5):
        pts, ray = _pixel_patch(tilt, noise_mm, 0.0, seed)
        start = Rotation.from_rotvec(np.radians(off_deg) * perpendicular(ray)).apply(ray)
        found = _lattice_ray(pts, start)
        assert found is not None
        d, sd = found
        err = np.degrees(np.arccos(min(abs(d @ ray), 1.0)))
        assert err < 4.0 * sd + 0.1, (err, sd)
        assert sd < 0.2
    rng = np.random.default_rng(0)
    scattered = np.column_stack([rng.uniform(0, 14, (289, 2)), rng.normal(500, 0.1, 289)])
    assert _lattice_ray(scattered, np.array([0.0, 0.0, -1.0])) is None


@pytest.mark.parametrize("lateral_px", [0.05, DepthCameraModel().lateral_noise_px])
def test_a_depth_cameras_own_centre_is_never_put_elsewhere_by_its_grid(lateral_px):
    """In its own frame, a depth camera's scan has its centre at the origin: the grid's rays
    never miss it (a false 'elsewhere' would give the origin up for a failed pose), whether
    the pixels carry the twin's lateral noise (no lattice ray is then precise enough to say
    anything) or a twentieth of a pixel (the lattice's rays pass within their error)."""
    camera = replace(DepthCameraModel(), lateral_noise_px=lateral_px)
    for name in list_parts():
        for seed in (5, 6):
            scan = depth_scan_part(load_part(name), seed=seed, camera=camera).points_in_scanner
            assert not grid_elsewhere(scan, np.zeros(3)), (name, seed)


@pytest.mark.parametrize("name, seed", [("bracket", 9), ("panel", 20)])
def test_an_exported_scan_whose_surfaces_mislead_finds_its_camera_from_the_grid(models, name, seed):
    """Exported into a world frame, these two scans gave viewpoints 80 deg off: the bracket's
    from its surfaces, the panel's from a frame origin that happened to face it. From there
    the right pose was never reached (16 mm off; failed and ambiguous). The result not being
    ok, the camera is sought on the scan's pixel grid, found, and the scan registers from
    there. The panel's right pose beats its half-turned twin by 2 log LR 17, short of what
    tells twins apart (``MIN_TWIN_LOG_LR``): it is chosen, and ambiguous."""
    model = _model(models, name)
    ls = next(iter(evaluation.depth_scans([name], [seed])))
    res = register(model, ls.points)
    assert res.viewpoint["source"] == FROM_GRID, res.viewpoint
    if name == "panel":
        assert res.status == "ambiguous", res.reason
        assert 10.0 < res.candidates[1].likelihood_ratio < MIN_TWIN_LOG_LR
    else:
        assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, ls.truth, model, ls.target, model_symmetries(model))
    assert e.rotation_deg < 1.0 and e.translation_mm < 1.0, e


def test_an_exported_scan_whose_origin_looks_like_a_camera_registers(models):
    """A depth-camera scan exported into a world frame whose origin could have seen it (one
    surface per ray, surfaces facing it): taken for the viewpoint, the origin sees through
    the right pose. The scan shows no pixel grid from it, so the origin is given up and the
    viewpoint taken from the surfaces. In the camera's own frame the origin stands, and a
    wrong model that it sees through stays failed."""
    plate = _model(models, "plate")
    ls = next(iter(evaluation.depth_scans(["plate"], [15])))
    res = register(plate, ls.points)
    assert res.status == "ok" and "does not confirm it" in res.viewpoint["source"], res.reason
    e = pose_errors(res.model2scanner, ls.truth, plate, ls.target)
    assert e.rotation_deg < 1.0 and e.target_mm < 1.0, e
    wrong = next(iter(evaluation.wrong_model_scans([("housing", "bracket")], [2])))
    res = register(_model(models, "bracket"), wrong.points)
    assert res.status == "failed" and res.viewpoint["source"] == "the scan frame's origin"


def test_an_estimated_viewpoint_is_tried_from_both_sides(models):
    """A depth-camera scan of the box exported into a world frame: the viewpoint comes from
    the surfaces, and which side of them the scanner stood on is a guess. The search ranks
    first a pose on the wrong side (the box behind its top face as seen from below, 40 mm
    off); settled from its own side, the right pose fits the scan more closely and is
    taken."""
    box = _model(models, "box")
    ls = next(iter(evaluation.depth_scans(["box"], [16])))
    res = register(box, ls.points)
    assert res.viewpoint["source"].startswith("estimated") and res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, ls.truth, box, ls.target, model_symmetries(box))
    assert e.rotation_deg < 2.0 and e.target_mm < 2.0, e


def test_every_turned_twin_of_a_nearly_box_symmetric_part_is_scored(models):
    """A depth-camera scan of the notched block (exported, viewpoint from the surfaces) where
    the search finds only half-turned twins. The best twin's first turn is the other twin,
    which explains the scan as well; so its next turn, the right pose, is refined too. The
    notch then tells it from both twins, and it comes back ok."""
    block = _model(models, "notched_block")
    ls = next(iter(evaluation.depth_scans(["notched_block"], [22])))
    res = register(block, ls.points)
    assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, ls.truth, block, ls.target, model_symmetries(block))
    assert e.rotation_deg < 2.0 and e.target_mm < 2.0, e


def test_a_scan_cut_short_of_the_outline_does_not_pin_the_pose(models):
    """The box's top and sides leave it free to slide along its length; in a whole view the
    outline holds it (moved by 8 % of its size the model explains the scan clearly worse),
    but a scan cut short of both ends (an occlusion, the edge of the image) fits a slid box
    as well as the right one (one-off: the pose chosen was 15 mm off). That is ambiguous,
    never ok."""
    box = _model(models, "box")
    ls = next(iter(evaluation.depth_scans(["box"], [50])))
    whole = register(box, ls.points)
    assert whole.status == "ok" and whole.pose_std.outline_held_directions > 0, whole.reason
    rng = np.random.default_rng(0)
    centre = ls.points[rng.integers(len(ls.points))]
    radius = rng.uniform(0.35, 0.6) * np.linalg.norm(np.ptp(ls.points, axis=0))
    cut = register(box, ls.points[np.linalg.norm(ls.points - centre, axis=1) < radius])
    assert cut.status == "ambiguous" and "does not pin the pose down" in cut.reason, cut.reason


def _cut_short(seed: int, crop: int):
    """A depth-camera scan of the panel cut to part of its view."""
    ls = next(iter(evaluation.depth_scans(["panel"], [seed])))
    rng = np.random.default_rng(crop)
    centre = ls.points[rng.integers(len(ls.points))]
    radius = rng.uniform(0.35, 0.6) * np.linalg.norm(np.ptp(ls.points, axis=0))
    return ls, ls.points[np.linalg.norm(ls.points - centre, axis=1) < radius]


def test_a_near_symmetric_part_cut_short_is_told_from_its_twin(models):
    """The panel's half turn fits its plate; only the boss tells the two apart. Cut to part of
    the view, the loose contenders can lie 15 to 35 mm off along the plate, and the half turns
    of such a pose miss the right pose's basin: the right pose was never scored and its twin
    came back ok. The twins are turned from the finished pose, and again from a new best
    after finishing. On these 12 cut-short scans the code before that came back ok and wrong
    3 times (one-off); now none is, and the right pose is ok on 7 (23 of 48 such scans,
    none ok and wrong, one-off). Which of these borderline scans end ok and which ambiguous
    moves with the last digits of the arithmetic, and so from one processor to another
    (scan 53/35 was ok and right on one machine, ambiguous on another): the test asks for
    the rule, never a wrong ok, and a third of the scans ok and right, not for one scan."""
    panel = _model(models, "panel")
    sym = model_symmetries(panel)
    outcomes = []
    for seed in (51, 53):
        for crop in range(33, 39):
            ls, points = _cut_short(seed, crop)
            res = register(panel, points)
            e = pose_errors(res.model2scanner, ls.truth, panel, ls.target, sym)
            right = e.rotation_deg < 10.0 and e.translation_mm < 10.0
            assert res.status != "ok" or right, (seed, crop, e)
            outcomes.append((res.status, right))
    assert outcomes.count(("ok", True)) >= 4, outcomes


def test_twins_that_a_cut_short_scan_tells_apart_only_weakly_are_ambiguous_not_wrong(models):
    """Another cut of the panel. Whichever seed picks the scan's subsets, the right pose
    refined from the truth beats the twin by 2 log LR 21.7, but the refinements from the
    search end in slightly different optima along the plate, and the ratio between the two
    they reach runs from -15 to +17: at the bound for other rivals (``MIN_LOG_LR``, 10) the
    twin came back ok at seeds 4 and 5. Twins are told apart only from
    ``MIN_TWIN_LOG_LR`` on. At seed 8 the search never reached the right pose: the screen
    ranked the quarter turns of the near-square plate above its half turns, and the twin,
    77 ahead of the next pose, was ok and wrong whatever the bound. The half turns are
    near-symmetries of the panel and are refined first. The scan is ambiguous, or ok and
    right, at every seed."""
    panel = _model(models, "panel")
    ls, points = _cut_short(56, 38)
    sym = model_symmetries(panel)
    found = 0
    for seed in range(12):
        res = register(panel, points, seed=seed)
        e = pose_errors(res.model2scanner, ls.truth, panel, ls.target, sym)
        right = e.rotation_deg < 10.0 and e.translation_mm < 10.0
        assert res.status != "ok" or right, (seed, e)
        assert res.status != "failed", (seed, res.reason)
        found += any(
            pose_errors(c.model2scanner, ls.truth, panel, ls.target, sym).rotation_deg < 10.0
            for c in res.candidates
        )
    # and the right pose is among the candidates weighed, at 10 of the 12 seeds here
    assert found >= 8, found


@pytest.mark.parametrize("winding", ["inside out", "mixed"])
def test_a_cad_file_wound_inside_out_or_mixed_registers_as_the_part(tmp_path, winding):
    """CAD exports mix triangle windings or turn a part inside out; the face normals decide
    what a viewer sees. Read from a file, such a mesh is wound alike and outward again
    (one-off: the bracket inside out failed one of three depth-camera scans, 88.8 % on
    the model)."""
    part = load_part("bracket")
    F = part.triangles[:, ::-1]
    if winding == "mixed":
        flip = np.random.default_rng(0).random(len(F)) < 0.3
        F = np.where(flip[:, None], F, part.triangles)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(part.vertices), o3d.utility.Vector3iVector(F)
    )
    path = tmp_path / "bracket.ply"
    o3d.io.write_triangle_mesh(str(path), mesh)
    model = load_model(path)
    V, G = model.mesh
    a, b, c = (V[G[:, i]] for i in range(3))
    assert np.einsum("ij,ij->", a, np.cross(b, c)) / 6 == pytest.approx(part.volume_mm3, rel=1e-6)
    for seed in range(3):
        ls = next(iter(evaluation.depth_scans(["bracket"], [seed])))
        res = register(model, ls.points)
        e = pose_errors(res.model2scanner, ls.truth, model, ls.target, model_symmetries(model))
        assert res.status == "ok", res.reason
        assert e.rotation_deg < 2.0 and e.translation_mm < 2.0, e


def test_a_mesh_wound_alike_is_told_from_one_that_is_not():
    """A closed mesh wound alike runs through each edge once each way; one triangle turned,
    or a third triangle on an edge, breaks that. Wound alike, the triangles are left as
    they are (Open3D's orientation would change nothing); else Open3D winds them alike."""
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert wound_alike(tet) and wound_alike(tet[:, ::-1])
    turned = tet.copy()
    turned[1] = turned[1, ::-1]
    assert not wound_alike(turned)
    assert not wound_alike(np.vstack([tet, [[0, 1, 2]]]))  # an edge of three triangles
    assert np.array_equal(outward_triangles(V, tet[:, ::-1]), tet)  # turned outward whole
    fixed = outward_triangles(V, turned)
    assert wound_alike(fixed)
    a, b, c = (V[fixed[:, i]] for i in range(3))
    assert np.einsum("ij,ij->", a, np.cross(b, c)) / 6 == pytest.approx(1 / 6)


def test_a_wrong_model_that_explains_the_scan_is_told_apart_by_the_belt_alone(models):
    """From this view the bracket laid on its back (the web's 100 x 61 mm outer face up) shows
    what the box shows: without the belt it explains the box's scan at the scan's own noise
    and covers all it should, so no status rule can fail it. The belt prior does: the bracket
    would not rest on the belt there."""
    scan = scan_part(load_part("box"), seed=8)
    bracket = _model(models, "bracket")
    res = _register(bracket, scan, "general")
    assert res.fitness >= 0.99 and res.coverage >= 0.99
    assert res.candidates[0].sigma_mm <= 1.1 * res.scan["noise_mm"]
    assert _register(bracket, scan, "prior").status != "ok"


def test_the_papers_pipeline_is_graded_not_trusted(models):
    """RANSAC on FPFH under the twin's noise often lands far off; verification must say so.
    And where it lands right (a real bunny scan), its pose is accepted as it is."""
    part = load_part("housing")
    wrong = 0
    for seed in (0, 1, 2):
        scan = scan_part(part, seed=seed)
        res = _register(_model(models, "housing"), scan, "paper", seed=0)
        e = pose_errors(res.model2scanner, scan.model2scanner, _model(models, "housing"))
        right = e.rotation_deg < 2.0 and e.translation_mm < 2.0
        wrong += not right
        assert res.status != "ok" or right, (seed, e)
    assert wrong >= 1  # the grading was put to the test on these seeds
    bunny = evaluation.study_models(["bunny"])["bunny"]
    crop = [s for s in evaluation.bunny_scans(1) if s.name == "bun000/crop0"][0]
    res = register(bunny, crop.points, "paper", seed=0)
    e = pose_errors(res.model2scanner, crop.truth, bunny)
    assert res.status == "ok" and e.rotation_deg < 1.0, (res.reason, e)
    # the whole scan: the paper's pose is 0.4 deg off, and its refinement fits
    whole = [s for s in evaluation.bunny_scans(0) if s.name == "bun000"][0]
    res = register(bunny, whole.points, "paper", seed=0)
    assert res.status == "failed" and "near a fit, not on it" in res.reason, res.reason


@pytest.mark.parametrize("method", ["paper", "fast", "prior", "general"])
def test_same_seed_same_pose(models, method):
    scan = scan_part(load_part("plate"), seed=6)
    a = _register(_model(models, "plate"), scan, method, seed=3)
    b = _register(_model(models, "plate"), scan, method, seed=3)
    # bit for bit up to the order of multi-threaded sums (1e-13)
    np.testing.assert_allclose(a.model2scanner, b.model2scanner, atol=1e-9)
    assert a.status == b.status


# --------------------------------------------------------------------------- other scanners


@pytest.mark.parametrize("name, seed", [("bracket", 3), ("housing", 5), ("plate", 11)])
def test_a_depth_camera_scan_registers_without_any_cell(models, name, seed):
    """A second scanner model (the depth-camera twin: about 1 mm noise growing with depth,
    flying pixels, missing dark and steep areas, its own camera frame), nothing else given:
    the general method finds the pose within the accuracy its noise allows (the study of
    notebook 02: median 0.1 deg and 0.3 mm; allow ten times that)."""
    part = load_part(name)
    model = _model(models, name)
    scan = depth_scan_part(part, seed=seed)
    res = register(model, scan.points_in_scanner)
    assert res.method == "general" and res.status == "ok", res.reason
    assert res.viewpoint["source"] == "the scan frame's origin"
    e = pose_errors(res.model2scanner, scan.model2scanner, model, part.target_in_model)
    assert e.rotation_deg < 1.0 and e.target_mm < 3.0
    # the noise it measured on the scan is the depth camera's (1 mm at 500 mm, growing as z^2)
    depth = np.median(scan.points_in_scanner[:, 2])
    assert 0.5 < res.scan["noise_mm"] / (depth / 500.0) ** 2 < 2.0


def test_a_scan_in_an_arbitrary_frame_registers(models):
    """A depth scan exported into another frame, no viewpoint: the side the scanner saw it from
    is estimated, and the pose still comes back right."""
    part = load_part("housing")
    model = _model(models, "housing")
    scan = depth_scan_part(part, seed=42)
    rng = np.random.default_rng(1)
    world = make_transform(Rotation.random(random_state=rng), [400.0, -300.0, 250.0])
    res = register(model, apply_transform(world, scan.points_in_scanner))
    e = pose_errors(res.model2scanner, world @ scan.model2scanner, model, part.target_in_model)
    assert e.rotation_deg < 2.0 and e.target_mm < 3.0


def test_another_cell_with_another_belt_direction(models):
    """A cell laid out differently: the scanner mounted elsewhere and turned, the belt running
    along +Y at another height. Its description alone (no twin constant) gives the belt
    prior the right belt, and the pose comes back."""
    R = Rotation.from_euler("ZYX", [92.0, 1.5, 179.0], degrees=True)
    s2r = make_transform(R, [300.0, -900.0, 1150.0])
    belt = Belt(np.array([300.0, -900.0, 120.0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), 25)
    cell = Cell(s2r, belt, viewpoints_in_scanner=CELL.viewpoints_in_scanner, robot="abb_irb2400")
    part = load_part("bracket")
    scan = scan_part(part, seed=5, scanner=scanner_for(cell))
    res = _register(_model(models, "bracket"), scan, cell=cell)
    assert res.method == "prior" and res.status == "ok", res.reason
    e = _errors(res, scan, _model(models, "bracket"), part)
    assert e.rotation_deg < 2.0 and e.target_mm < 2.0
    # the twin's own belt would have put the part elsewhere: the prior must fail with it
    wrong = _register(_model(models, "bracket"), scan, "prior")
    assert wrong.status == "failed"


def test_scan_statistics_recover_a_known_noise_and_outlier_share():
    """A plane sampled on a 1 mm grid with 0.4 mm Gaussian noise and 3 % outliers 20 mm off."""
    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(0, 120.0), np.arange(0, 80.0)), -1).reshape(-1, 2)
    pts = np.column_stack([g, rng.normal(0.0, 0.4, len(g))])
    out = rng.random(len(pts)) < 0.03
    pts[out, 2] += rng.choice([-20.0, 20.0], out.sum())
    st = scan_stats(pts, max_points=3000)
    assert st.noise_mm == pytest.approx(0.4, rel=0.15)
    assert st.outlier_fraction == pytest.approx(0.03, abs=0.015)
    assert st.spacing_mm == pytest.approx(1.0, rel=0.25)


def test_cleaning_drops_exactly_the_points_with_fewer_than_six_neighbours_within_two_voxels():
    """Against the definition, checked point by point with a k-d tree: a dense plane, points
    on its sparse rim, lone outliers and a clump of five (each has four neighbours), for
    every voxel from below the spacing to far above it. A scan of seven points or fewer keeps
    the points within two voxels of all the others."""
    from scipy.spatial import cKDTree

    from iiir.registration.steps import clean_scan

    rng = np.random.default_rng(5)
    g = np.stack(np.meshgrid(np.arange(0, 60.0, 0.5), np.arange(0, 40.0, 0.5)), -1).reshape(-1, 2)
    plane = np.column_stack([g, rng.normal(0.0, 0.1, len(g))])
    rim = np.column_stack([rng.uniform(60, 80, 200), rng.uniform(0, 40, 200), np.zeros(200)])
    lone = rng.uniform(-100, 200, (30, 3))
    clump = np.array([150.0, 150.0, 150.0]) + rng.normal(0.0, 0.3, (5, 3))
    pts = np.vstack([plane, rim, lone, clump])
    tree = scan_tree(pts)
    for voxel in (0.2, 0.5, 1.0, 2.0, 5.0, 40.0):
        d = cKDTree(pts).query(pts, k=7)[0][:, -1]
        assert np.array_equal(clean_scan(pts, voxel), pts[d <= 2.0 * voxel])
        # the same with the scan's own tree given
        assert np.array_equal(clean_scan(pts, voxel, tree=tree), pts[d <= 2.0 * voxel])
    # all kept: the points themselves, whose tree then serves the cleaned scan
    assert clean_scan(pts, 1000.0, tree=tree) is pts
    assert scan_tree(clean_scan(pts, 1000.0), tree) is tree
    assert len(clean_scan(clump, 1.0)) == 5 and len(clean_scan(clump, 0.01)) == 0
    assert len(clean_scan(pts[:1], 1.0)) == 1


def test_viewpoint_of_a_camera_frame_scan_is_its_origin():
    scan = depth_scan_part(load_part("plate"), seed=2)
    v, how = estimate_viewpoint(scan.points_in_scanner)
    assert how == "the scan frame's origin" and np.allclose(v, 0)


def _noisy_depth_scan(name: str, seed: int, noise_mm: float):
    """A depth-camera scan with this depth noise at 500 mm, its table removed at three noise
    stds at 650 mm (as a user of a noisier camera would)."""
    cam = replace(DepthCameraModel(), noise_mm=noise_mm, table_margin_mm=3 * noise_mm * 1.3**2)
    return depth_scan_part(load_part(name), seed=seed, camera=cam)


def test_a_noisy_camera_frame_scans_viewpoint_is_its_origin(models):
    """At 2.5 mm depth noise (3.4 mm where the plate lies), more than the point spacing,
    normals over the default 12 neighbours count a tenth of the surfaces as grazing and the
    origin was given up; from the surfaces' viewpoint the plate was then registered ok 20 mm
    off. Normals over a patch a few noise stds wide see the origin, and the pose is right."""
    scan = _noisy_depth_scan("plate", 100_000 + sum(map(ord, "plate")), 2.5)
    v, how = estimate_viewpoint(scan.points_in_scanner)
    assert how == "the scan frame's origin" and np.allclose(v, 0)
    model = _model(models, "plate")
    res = register(model, scan.points_in_scanner)
    e = pose_errors(res.model2scanner, scan.model2scanner, model, None, model_symmetries(model))
    assert res.status == "ok"
    assert e.rotation_deg < 1.0 and e.translation_mm < 2.0


def test_noise_along_the_rays_of_an_oblique_face_is_not_seen_through():
    """A box's top face seen at 60 deg incidence, its points moved along their rays by 3 mm
    Gaussian depth noise: across the face that is 1.5 mm, and a gate of three times the
    residuals' std across it is met along the rays only by 1.5 std, and 6.5 % of the points
    came out "hidden". Measured along the rays, the gate takes the incidence into account
    and leaves 0.07 % of them; the same points 30 mm behind the face stay hidden."""
    model = Model.from_part(load_part("box"))
    top = model.points[:, 2].max()
    rng = np.random.default_rng(3)
    xy = rng.uniform([-30, -20], [30, 20], (3000, 2))
    on = np.column_stack([xy, np.full(3000, top)])
    view = np.array([[0.0, -600.0 * np.sin(np.radians(60)), top + 600.0 * np.cos(np.radians(60))]])
    d = on - view
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    noisy = on + u * rng.normal(0.0, 3.0, (len(on), 1))
    across = np.abs(noisy[:, 2] - top)
    gate = 3.0 * 1.4826 * float(np.median(across))
    assert gate == pytest.approx(3 * 3.0 * np.cos(np.radians(60)), rel=0.1)
    hidden = seen_through(model, np.eye(4), noisy, view, gate)
    assert hidden.mean() < 0.01
    behind = on + 30.0 * u
    assert seen_through(model, np.eye(4), behind, view, gate).all()


def test_open3d_warnings_are_caught_and_listed(models, capfd):
    """RANSAC's 'too few correspondences' warning goes into the result, not onto the console."""
    scan = depth_scan_part(load_part("box"), seed=1)
    capfd.readouterr()
    res = register(_model(models, "box"), scan.points_in_scanner, "paper")
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert any("Open3D" in w for w in res.warnings)


def test_bad_registration_inputs(models):
    model = _model(models, "plate")
    pts = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(ValueError, match="at least 10"):
        register(model, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        register(model, np.full((20, 3), np.nan))
    with pytest.raises(ValueError, match="away from its frame's origin"):
        register(model, np.vstack([pts[:5], np.zeros((30, 3))]))
    with pytest.raises(ValueError, match="unknown registration method"):
        register(model, pts, "magic")
    with pytest.raises(ValueError, match="voxel"):
        register(model, pts, voxel_size=0)
    with pytest.raises(ValueError, match="needs the belt"):
        register(model, pts, "prior")
    with pytest.raises(ValueError, match="viewpoint"):
        register(model, pts * 100, viewpoint=[1e300, 0.0, 0.0])
    # a scan in metres against a model in millimetres
    scan = depth_scan_part(load_part("plate"), seed=2).points_in_scanner
    with pytest.raises(ValueError, match="same units"):
        register(model, scan / 1000.0)
    with pytest.raises(ValueError, match="same units"):
        register(model, scan * 1000.0)
    with pytest.raises(ValueError, match="viewpoint"):
        register(model, pts * 100, viewpoint=[np.nan, 0.0, 0.0])


def test_pixels_without_a_return_at_the_origin_are_left_out(models):
    """A depth camera writes a pixel without a return as its frame's origin. With 30 % of
    such points added, a scan registers as it does without them (one-off: before, 6 of 6
    scans failed), and the result says how many were left out."""
    for part in ("bracket", "panel"):
        model = _model(models, part)
        ls = next(iter(evaluation.depth_scans([part], [0])))
        alone = register(model, ls.points)
        blank = np.zeros((int(0.3 * len(ls.points)), 3))
        res = register(model, np.vstack([ls.points, blank]))
        assert res.status == alone.status == "ok", res.reason
        assert res.scan["points_at_origin"] == len(blank)
        assert res.scan["points_given"] == len(ls.points) + len(blank)
        np.testing.assert_allclose(res.model2scanner, alone.model2scanner, atol=1e-6)


@pytest.mark.parametrize("units_per_mm", [0.001, 1000.0])
def test_the_units_do_not_matter(units_per_mm):
    """The same depth-camera scans and models in metres and in micrometres: the same status
    and, for mesh models, the same pose once scaled back (run-to-run threading noise aside).
    Every length the methods use is a share of the model or of the scan; none is a
    millimetre. A cloud model (samples, no mesh: its principal axes come from sparse samples)
    is refined by Open3D's ICP, whose own tolerances are not quite free of units: its pose is
    held to the truth, within the accuracy of the other depth-camera tests."""
    s = np.diag([units_per_mm] * 3 + [1.0])
    for name, seed, mesh in (("plate", 0, True), ("notched_block", 0, True), ("bracket", 1, False)):
        ls = next(evaluation.depth_scans([name], [seed], world_share=0.5))
        part = load_part(name)
        if mesh:
            mm = Model.from_mesh(name, part.vertices, part.triangles)
            scaled = Model.from_mesh(name, part.vertices * units_per_mm, part.triangles)
        else:
            pts, nrm = part.surface_samples(1.5)
            mm, scaled = Model(name, pts, nrm), Model(name, pts * units_per_mm, nrm)
        a = register(mm, ls.points, seed=1)
        b = register(scaled, ls.points * units_per_mm, seed=1)
        assert a.status == b.status == "ok", (name, a.reason, b.reason)
        back = np.linalg.inv(s) @ b.model2scanner @ s
        e = pose_errors(back, a.model2scanner if mesh else ls.truth, mm)
        bound = 0.1 if mesh else 1.0
        assert e.rotation_deg < bound and e.translation_mm < bound, (name, e)


def test_a_twin_is_a_rival_turned_by_more_than_the_bound_up_to_the_models_symmetries(models):
    """A half turn of the box about its axis is one of its symmetries: a rival so turned is a
    slide (its least turn is that of the move itself, 3 deg here), not a twin; the notched
    block has no such symmetry, and the same rival is a twin turned by 180 deg."""
    from iiir.registration.verify import TWIN_TURN_DEG, _turn_deg

    T = make_transform(
        Rotation.from_euler("xyz", [20, -30, 40], degrees=True).as_matrix(), [5, 0, 600]
    )
    for name, turn in [("box", 3.0), ("notched_block", 177.0)]:
        model = _model(models, name)
        sym = model_symmetries(model)
        c = model.centroid
        R = Rotation.from_euler("z", 177.0, degrees=True).as_matrix()
        rival = T @ make_transform(R, c - R @ c)
        assert _turn_deg(T, rival) == pytest.approx(177.0, abs=1e-6)
        assert _turn_deg(T, rival, sym) == pytest.approx(turn, abs=0.5), name
        assert (_turn_deg(T, rival, sym) > TWIN_TURN_DEG) == (name == "notched_block")


def test_a_plates_half_turns_are_its_near_twins_and_a_bunnys_turns_are_not(models):
    """The panel's half turns put it on itself within 0.1 % of its size (only the boss
    moves), its quarter turns 6 to 21 %; no turn of the bunny comes within 5 %."""
    from iiir.registration.settle import TWIN_ANGLES, near_twins

    panel = near_twins(_model(models, "panel"))
    assert panel.tolist() == [a == 180.0 for _ in range(3) for a in TWIN_ANGLES]
    assert not near_twins(evaluation.study_models(["bunny"])["bunny"]).any()


def _bunny_problem(name: str, view=None):
    """What ``register`` hands the methods for one real bunny scan (cleaned at the automatic
    voxel, its statistics; the viewpoint given, else estimated from the scan)."""
    from iiir.registration.problem import Problem
    from iiir.registration.scanstats import scan_spacing
    from iiir.registration.steps import auto_voxel, clean_scan

    bunny = evaluation.study_models(["bunny"])["bunny"]
    scan = [s for s in evaluation.bunny_scans(0) if s.name == name][0]
    voxel = auto_voxel(bunny, scan_spacing(scan.points))
    clean = clean_scan(scan.points, voxel)
    view = estimate_viewpoint(clean)[0] if view is None else view
    pr = Problem(bunny, clean, np.reshape(view, (-1, 3)), voxel, 0, scan_stats(clean))
    return scan, pr, pr.scorer(), model_symmetries(bunny)


def test_a_hopeless_turned_twin_stops_after_its_first_fit_and_stays_hopeless():
    """The real bunny's turned twins are about 7 behind its pose in evidence after their
    first surface fit and stay there when refined to the end. All nine of its quarter and
    half turns stop early, as other poses than the fully refined ones, and both lie far
    beyond the close margin (the rivals that grading weighs), so stopping them changes no
    status."""
    from iiir.registration.settle import (
        CLOSE_EVIDENCE,
        HOPELESS_TWIN_EVIDENCE,
        _evidence,
        _turned,
        refine_distinct,
    )

    scan = [s for s in evaluation.bunny_scans(0) if s.name == "bun000"][0]
    res = register(evaluation.study_models(["bunny"])["bunny"], scan.points, seed=0)
    assert res.status == "ok"
    best = res.model2scanner
    _, pr, scorer, sym = _bunny_problem("bun000", res.to_dict()["viewpoint"]["points"])
    early = 0
    for twin in _turned(pr, best):
        stopped = refine_distinct(pr, [twin], sym, done=[best], hopeless=(scorer, best))
        full = refine_distinct(pr, [twin], sym, done=[best])
        for T in full:
            assert _evidence(scorer, [best, T], T) > 10 * CLOSE_EVIDENCE
        for T in stopped:
            if not any(np.allclose(T, F) for F in full):
                early += 1
                assert _evidence(scorer, [best, T], T) > HOPELESS_TWIN_EVIDENCE
    assert early == 9


def test_a_hopeless_contender_stops_after_its_first_fit_behind_the_best_so_far():
    """The real bunny's view-search contenders, refined in turn: the first in full; a later
    one that its first fit leaves more than ``HOPELESS_TWIN_EVIDENCE`` behind the best so far
    stops there, and refined to the end it would have stayed beyond the close margin."""
    from iiir.registration.settle import (
        CLOSE_EVIDENCE,
        HOPELESS_TWIN_EVIDENCE,
        _evidence,
        refine_distinct,
    )

    _, pr, scorer, sym = _bunny_problem("bun045")
    hyps, _ = search.global_hypotheses(pr.model, pr.scan, [pr.viewpoint[0]], pr.voxel, 8, 0)
    stopped = refine_distinct(pr, hyps[:4], sym, hopeless=(scorer, None))
    full = refine_distinct(pr, hyps[:4], sym)
    assert np.array_equal(stopped[0], full[0])
    best = min(full, key=lambda T: scorer.candidates([T], False)[0][0].cost)
    early = [T for T in stopped if not any(np.allclose(T, F) for F in full)]
    assert early, "no contender stopped early"
    for T in early:
        assert _evidence(scorer, [*stopped, T], T) > HOPELESS_TWIN_EVIDENCE
    for T in full:
        assert T is best or _evidence(scorer, [best, T], T) > CLOSE_EVIDENCE


def _on_table(name: str, seed: int, margin_mm: float, noise_mm: float = 1.0):
    """A depth-camera scan of a part on a table that the user cut off ``margin_mm`` above
    its plane, and the table's plane in the camera frame (unit normal toward the camera)."""
    part = load_part(name)
    scan = depth_scan_part(
        part,
        seed=7919 * seed + sum(map(ord, name)),
        camera=DepthCameraModel(table_margin_mm=margin_mm, noise_mm=noise_mm),
    )
    yaw = Rotation.from_euler("z", scan.placement["yaw_deg"], degrees=True).as_matrix()
    rest = part.stable_poses()[scan.placement["stable_index"]].model2rest
    world2camera = scan.model2scanner @ np.linalg.inv(make_transform(yaw, np.zeros(3)) @ rest)
    n = world2camera[:3, 2]
    plane = np.append(n, -n @ world2camera[:3, 3])
    return part, scan, plane if plane[3] > 0 else -plane


def _support_inputs(model, scan_points, T, noise_mm):
    residuals = model.distance(apply_transform(np.linalg.inv(T), scan_points))
    return model, T, scan_points, residuals, 3.0 * noise_mm, np.zeros((1, 3))


def test_the_table_left_in_a_scan_is_the_parts_support_not_a_misfit(models):
    """A user cut the table off 1 mm above its plane: with 1 to 2.5 mm of depth noise,
    28 % of the plate's scan is still table, and the right pose failed, "only 72 % of the
    scan lies on the model" (one-off: 22 of 36 such scans failed, 18 of them right). The
    points off the model on a plane that the posed part rests on, in the open, are its
    support: left out of the fitness, the pose is ok. The plane found is the table's, raised
    by the noise tail that the cut left (it keeps only points above the margin)."""
    part, scan, table = _on_table("plate", 0, 1.0)
    model = _model(models, "plate")
    res = register(model, scan.points_in_scanner)
    assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, scan.model2scanner, model, None, model_symmetries(model))
    assert e.rotation_deg < 1.0 and e.translation_mm < 2.0, e
    plane = np.asarray(res.support["plane"])
    assert plane[:3] @ table[:3] > np.cos(np.radians(1.0))
    centre = scan.model2scanner[:3, 3]
    raised = (table[:3] @ centre + table[3]) - (plane[:3] @ centre + plane[3])
    noise = res.scan["noise_mm"]
    assert 1.0 < raised < 1.0 + 3 * noise, (raised, noise)
    # the share: about the scan's points on the table, off the part
    pts = scan.points_in_scanner
    off_part = model.distance(apply_transform(np.linalg.inv(scan.model2scanner), pts)) > 5.0
    on_table = off_part & (pts @ table[:3] + table[3] < 1.0 + 5 * noise)
    assert abs(res.support["share"] - on_table.mean()) < 0.05, (res.support, on_table.mean())
    # with the table cut as the twin's user cuts it (5 mm), there is no support to leave out
    _, clean, _ = _on_table("plate", 0, 5.0)
    assert register(model, clean.points_in_scanner).support == {}


def test_a_model_in_metres_rests_on_the_same_faces_and_its_table_is_found():
    """A model that is not a library part has no units given: its resting faces' margin is a
    share of its size, so the plate's and the bunny's mesh in metres rest on the faces they
    rest on in millimetres. With a margin of 1 whatever the units, the plate in metres had
    none, and its scan with the table left in it failed ("only 72.1 % of the scan lies on
    the model"); now it is ok, with the support and pose it has in millimetres."""
    from iiir.datasets import load_bunny

    part, scan, _ = _on_table("plate", 0, 1.0)
    bunny = load_bunny("bun000")
    for V, F in ((part.vertices, part.triangles), (bunny.mesh_vertices, bunny.mesh_triangles)):
        mm, m = Model.from_mesh("mm", V, F), Model.from_mesh("m", V / 1000.0, F)
        normals = [np.array([p.face_normal_in_model for p in x.stable_poses()]) for x in (mm, m)]
        assert len(normals[0]) >= 5
        np.testing.assert_allclose(normals[0], normals[1], atol=1e-9)
    mm = Model.from_mesh("plate", part.vertices, part.triangles)
    m = Model.from_mesh("plate", part.vertices / 1000.0, part.triangles)
    a = register(mm, scan.points_in_scanner, seed=1)
    b = register(m, scan.points_in_scanner / 1000.0, seed=1)
    assert a.status == b.status == "ok", (a.reason, b.reason)
    assert b.support["share"] == pytest.approx(a.support["share"], abs=0.01)
    s = np.diag([1000.0] * 3 + [1.0])
    e = pose_errors(s @ b.model2scanner @ np.linalg.inv(s), a.model2scanner, mm)
    assert e.rotation_deg < 0.1 and e.translation_mm < 0.1, e


def test_the_support_plane_is_found_again_the_same_and_within_its_noise():
    """A tilted plane of 1,500 points with 1 mm noise among 1,000 points of clutter: the plane
    comes back within the noise's bound (its normal's std over 1,500 points of a 100 mm patch
    is about 1e-3 rad; five of it allowed) with its points, and the same generator seed gives
    the same plane bit for bit."""
    rng = np.random.default_rng(4)
    n = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
    u = perpendicular(n)
    uv = rng.uniform(-50, 50, (1500, 2))
    on = uv[:, :1] * u + uv[:, 1:] * np.cross(n, u) + rng.normal(0, 1.0, (1500, 1)) * n
    on += 7.0 * n
    pts = np.vstack([on, rng.uniform(-60, 60, (1000, 3))])
    plane, idx = verify.ransac_plane(pts, 3.0, 500, np.random.default_rng(1))
    again, idx2 = verify.ransac_plane(pts, 3.0, 500, np.random.default_rng(1))
    assert np.array_equal(plane, again) and np.array_equal(idx, idx2)
    sign = np.sign(plane[:3] @ n)
    assert np.degrees(np.arccos(min(1.0, sign * plane[:3] @ n))) < np.degrees(5e-3)
    assert abs(sign * plane[3] + 7.0) < 0.5
    assert np.mean(idx < 1500) > 0.9 and np.count_nonzero(idx < 1500) > 0.98 * 1500


def test_a_support_is_under_the_part_touching_it_and_in_the_open(models):
    """What is not a support: the table under a part floating above it; a face of the part
    itself, left off the model by a pose slid along it (the part lies behind its own faces);
    a plane whose points the posed part would hide from the scanner."""
    part, scan, table = _on_table("plate", 0, 1.0)
    model = _model(models, "plate")
    noise = scan_stats(scan.points_in_scanner).noise_mm
    T = scan.model2scanner
    assert verify.find_support(*_support_inputs(model, scan.points_in_scanner, T, noise))
    lifted = make_transform(np.eye(3), 4 * 3 * noise * table[:3]) @ T
    assert (
        verify.find_support(*_support_inputs(model, scan.points_in_scanner, lifted, noise)) is None
    )
    # the box's top face, slid along by 40 % of the box
    box = _model(models, "box")
    ls = next(iter(evaluation.depth_scans(["box"], [2], world_share=0.0)))
    noise = scan_stats(ls.points).noise_mm
    up = ls.truth[:3, :3] @ np.array([0.0, 0.0, 1.0])
    along = perpendicular(up[None])[0]
    slid = make_transform(np.eye(3), 0.4 * box.scale_mm * along) @ ls.truth
    args = _support_inputs(box, ls.points, slid, noise)
    assert np.mean(args[3] >= args[4]) > 0.1  # much of the scan is off the slid model
    assert verify.find_support(*args) is None
    # the table under the box: its points where the box hides them from the scanner are seen
    # through the box; in the open around it, they are its support
    _, on_table, table = _on_table("box", 2, 5.0)
    T = on_table.model2scanner
    centre = T[:3, 3] - (T[:3, 3] @ table[:3] + table[3]) * table[:3]
    u = perpendicular(table[:3][None])[0]
    g = np.linspace(-1.0, 1.0, 81) * box.scale_mm
    grid = (centre + g[:, None, None] * u + g[None, :, None] * np.cross(table[:3], u)).reshape(
        -1, 3
    )
    hidden = seen_through(box, T, grid, np.zeros((1, 3)), 1.0)
    off = box.distance(apply_transform(np.linalg.inv(T), grid)) > 3 * 3.0 * noise
    assert np.mean(hidden & off) > 0.05
    assert verify.find_support(*_support_inputs(box, grid[hidden & off], T, noise)) is None
    found = verify.find_support(*_support_inputs(box, grid[~hidden & off], T, noise))
    assert found is not None and found.share > 0.9
    assert found.plane[:3] @ table[:3] > np.cos(np.radians(0.1))
    # tilted by 10 deg, the box no longer rests on the plane with one of its faces
    tilt = make_transform(Rotation.from_rotvec(np.radians(10) * u).as_matrix(), np.zeros(3))
    tilted = make_transform(tilt[:3, :3], centre - tilt[:3, :3] @ centre) @ T
    args = _support_inputs(box, grid[~hidden & off], tilted, noise)
    assert verify.find_support(*args) is None


def test_a_twin_upside_down_does_not_win_on_the_table_left_in_the_scan(models):
    """The notched block on a table cut 0.5 mm above its plane, with 0.5 mm of depth noise:
    the block turned upside down puts its notch against the table, where the notch's walls
    explain the table's points near the block's foot, and it won by 2 log LR 113 and came
    back ok (one-off, before the support was left out). It rests on no face of its own
    there, so the support is sought at the other candidates too; the right one rests on it,
    and without the table's points the scan tells the right pose from its twin."""
    _, scan, _ = _on_table("notched_block", 3, 0.5, noise_mm=0.5)
    model = _model(models, "notched_block")
    res = register(model, scan.points_in_scanner, seed=3)
    e = pose_errors(res.model2scanner, scan.model2scanner, model, None, model_symmetries(model))
    assert res.status == "ok", res.reason
    assert e.rotation_deg < 1.0 and e.translation_mm < 2.0, e
    assert res.support["share"] > 0.1


def test_the_sweeps_screen_is_the_two_way_cost_of_each_hypothesis(models):
    """The screen's two matrix products give each (view, roll) hypothesis the two-way cost that
    placing it point by point gives (to the grids' single precision), and keep the same best
    tenth."""
    bracket = _model(models, "bracket")
    scan = next(iter(evaluation.depth_scans(["bracket"], [3]))).points
    voxel = bracket.scale_mm / 40.0
    views = search.model_views(bracket, voxel)
    mgrid = search.model_grid(bracket, voxel)
    sgrid = search.DistanceGrid.of_points(scan, 0.75 * voxel, 4.0 * voxel)
    axis = perpendicular(np.array([0.3, -0.2, 0.9]))
    rolls = Rotation.from_rotvec(np.outer(np.linspace(0, 2 * np.pi, 30, endpoint=False), axis))
    rolls = rolls.as_matrix()
    T_v = search._turns(np.stack([v.direction for v in views]), axis)
    centres = np.stack([v.centre for v in views])
    c_s = scan.mean(axis=0)
    S = search._take(scan, 30, 0)
    M = search.view_samples(bracket, voxel, 0)[:, :15]
    R = np.einsum("rij,vjk->vrik", rolls, T_v).reshape(-1, 3, 3)
    t = (c_s - np.einsum("vrij,vj->vri", R.reshape(len(views), 30, 3, 3), centres)).reshape(-1, 3)
    one_by_one = search._two_way_cost(R, t, S, np.repeat(M, 30, axis=0), mgrid, sgrid, 2 * voxel)
    screen = search._sweep_screen(S - c_s, rolls, T_v, centres, M, c_s, mgrid, sgrid, 2 * voxel)
    assert np.allclose(screen, one_by_one, rtol=1e-5, atol=1e-9 * voxel**2)
    best = len(R) // 10
    a, b = np.argsort(one_by_one, kind="stable"), np.argsort(screen, kind="stable")
    assert len(set(a[:best]) ^ set(b[:best])) <= 2


def test_a_distance_grid_reads_the_nearest_sample_and_its_border_beyond(rng):
    """The nearest sample of every point, the border's for points outside the grid."""
    grid = search.DistanceGrid(np.array([-1.0, 2.0, 0.5]), 0.5, rng.random((7, 5, 9)), 1.0)
    p = rng.uniform([-3.0, 0.0, -1.5], [4.0, 6.0, 6.0], (2000, 3))
    idx = np.clip(np.rint((p - grid.lo) / grid.res).astype(int), 0, np.array(grid.D.shape) - 1)
    assert np.array_equal(grid.nearest(p), grid.D[tuple(idx.T)])
    assert np.array_equal(grid.nearest(p.reshape(40, 50, 3)), grid.D[tuple(idx.T)].reshape(40, 50))


def _fine_sphere(radius_mm: float = 40.0, resolution: int = 40) -> Model:
    """A sphere of many small triangles: most of its distance grid lies beyond the margin."""
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius_mm, resolution)
    return Model.from_mesh("sphere", np.asarray(mesh.vertices), np.asarray(mesh.triangles))


@pytest.mark.parametrize("name", ["sphere", "bracket"])
def test_a_models_distance_grid_is_its_capped_distances_to_the_last_bit(models, name):
    """The grid queries only the samples near the surface and gives the others the cap: the
    same grid as every sample queried and capped, on a fine mesh (a sphere, where the
    capped samples are many) and on a CAD part."""
    model = _fine_sphere() if name == "sphere" else _model(models, name)
    for voxel in (model.scale_mm / 40.0, model.scale_mm / 23.0):
        res, margin = 0.75 * voxel, search.GRID_MARGIN * voxel
        grid = search.DistanceGrid.of_model(model, res, margin)
        axes = [
            np.arange(grid.lo[i], grid.lo[i] + res * (n - 0.5), res)
            for i, n in enumerate(grid.D.shape)
        ]
        G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        every = np.minimum(model.distance(G), margin).reshape(grid.D.shape).astype(np.float32)
        assert np.array_equal(grid.D, every)
    if name == "sphere":
        assert 0.2 < np.mean(grid.D == np.float32(margin)) < 0.9  # the cap is taken unqueried


@pytest.mark.parametrize("name", ["sphere", "bunny", "plate"])
def test_a_models_distance_floor_never_exceeds_its_distance(models, name, rng):
    """The vertex distance less the longest edge lies below the exact distance, near the
    surface and far off it; for the fine meshes it comes close far off it."""
    if name == "bunny":
        model = evaluation.study_models(["bunny"])["bunny"]
    else:
        model = _fine_sphere() if name == "sphere" else _model(models, name)
    P = model.points[rng.integers(len(model.points), size=3000)]
    for spread in (0.002, 0.05, 0.5):
        p = P + rng.normal(0.0, spread * model.scale_mm, P.shape)
        floor, exact = model.distance_floor(p), model.distance(p)
        assert np.all(floor <= exact)
        if name != "plate" and spread == 0.5:
            assert np.median(exact - floor) < 0.1 * np.median(exact)


@pytest.mark.parametrize("name", ["bracket", "sphere"])
def test_the_views_rays_cast_in_one_batch_see_what_each_directions_own_rays_see(models, name):
    """The visible samples of every direction, from one batch of rays, are those that each
    direction's rays cast on their own find, and none faces away or lies hidden: a ray from
    each reaches no part of the mesh."""
    model = _fine_sphere() if name == "sphere" else _model(models, name)
    pts, nrm = model.coverage_samples(model.scale_mm / 40.0)
    directions = search.fibonacci_sphere(24)
    batch = search.visible_from(model, pts, nrm, directions)
    for v, idx in zip(directions, batch, strict=True):
        assert np.array_equal(idx, search.visible_from(model, pts, nrm, v[None])[0])
        assert len(idx) and np.all(nrm[idx] @ v > np.cos(np.radians(search.VIEW_INCIDENCE_DEG)))
        rays = np.hstack([pts[idx] + 0.01 * model.scale_mm * v, np.broadcast_to(v, (len(idx), 3))])
        hit = model.scene().cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        assert not np.any(np.isfinite(hit))
    if name == "sphere":  # a convex surface: every facing sample is seen
        for v, idx in zip(directions, batch, strict=True):
            facing = np.flatnonzero(nrm @ v > np.cos(np.radians(search.VIEW_INCIDENCE_DEG)))
            assert np.array_equal(idx, facing)


def test_the_distance_floor_holds_at_the_triangles_centres():
    """At the centre of an equilateral triangle the mesh is at distance 0 and its corners
    at 1/sqrt(3) of an edge: the floor must give up at least that much (a flat-faced
    icosahedron, all edges alike)."""
    mesh = o3d.geometry.TriangleMesh.create_icosahedron(50.0).subdivide_midpoint(2)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    model = Model.from_mesh("icosahedron", V, F)
    centres = V[F].mean(axis=1)
    assert np.all(model.distance_floor(centres) <= model.distance(centres))


def test_a_scorer_takes_a_k_d_tree_only_when_it_was_built_over_its_own_scan(models):
    """Given a tree over another scan, a scorer builds its own: the coverage is the same."""
    box = _model(models, "box")
    ls = next(iter(evaluation.depth_scans(["box"], [2])))
    stats = scan_stats(ls.points)
    view = np.zeros((1, 3))
    other = scan_tree(ls.points[::2].copy())
    own = scan_tree(ls.points)
    plain = Scorer(box, ls.points, view, stats).coverage_distances(ls.truth)
    wrong = Scorer(box, ls.points, view, stats, tree=other)
    assert wrong._tree() is not other
    assert np.array_equal(wrong.coverage_distances(ls.truth), plain)
    right = Scorer(box, ls.points, view, stats, tree=own)
    assert right._tree() is own and np.array_equal(right.coverage_distances(ls.truth), plain)
