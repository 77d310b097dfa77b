"""The part library: bundled parts load and validate; bad parts are refused with a reason."""

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from iiir import paper
from iiir.frames import angles_from_normal
from iiir.parts import shapes
from iiir.parts.library import PARTS_DIR, list_parts, load_part


def test_the_library_has_the_required_parts():
    names = list_parts()
    assert "plate" in names and "box" in names and len(names) >= 5


@pytest.mark.parametrize("name", list_parts())
def test_bundled_parts_are_closed_and_their_targets_on_the_surface(name):
    part = load_part(name)
    assert part.volume_mm3 > 0
    assert part.stable_poses()
    np.testing.assert_allclose(np.linalg.norm(part.normal_in_model), 1.0, atol=1e-9)
    # Eq. (6): the camera sits d along the normal
    np.testing.assert_allclose(
        part.camera_in_model(), part.target_in_model + part.standoff_mm * part.normal_in_model
    )


@pytest.mark.parametrize("name", list_parts())
def test_bundled_files_match_the_code_that_builds_them(name):
    V, F, spec = shapes.build_part(name)
    part = load_part(name)
    assert len(part.triangles) == len(F)
    np.testing.assert_allclose(np.sort(part.vertices, axis=0), np.sort(V, axis=0), atol=1e-4)
    written = json.loads((PARTS_DIR / name / "part.json").read_text())
    np.testing.assert_allclose(written["target"]["point_mm"], spec["target"]["point_mm"])


def test_the_plate_has_the_papers_normal_and_mark_when_resting():
    plate = load_part("plate")
    model2belt = plate.model2belt(0.0, 0.0, 0.0)
    theta, phi = angles_from_normal(model2belt[:3, :3] @ plate.normal_in_model)
    assert theta == pytest.approx(paper.PLATE_THETA_DEG, abs=1e-6)
    assert phi == pytest.approx(paper.PLATE_PHI_DEG, abs=1e-6)
    assert np.pi * plate.mark["radius_mm"] ** 2 == pytest.approx(paper.MARK_AREA_MM2)
    # resting on its base: lowest point on the belt
    V = plate.vertices @ model2belt[:3, :3].T + model2belt[:3, 3]
    assert V[:, 2].min() == pytest.approx(0.0, abs=1e-9)


def test_a_box_resting_anyhow_has_six_stable_faces():
    from iiir.parts.library import STABILITY_MARGIN_MM, stable_poses

    V, _, _ = shapes.build_part("box")
    assert len(stable_poses(V, V.mean(axis=0), STABILITY_MARGIN_MM)) == 6


def test_the_faces_dropped_unexamined_all_fail_the_face_by_face_test(rng, monkeypatch):
    """The single facets of a curved hull that the stable-pose search drops all at once are
    ones that its own test, face by face, rejects: with every face tested one by one, the
    same stable poses come out, bit for bit (random hulls at four scales, three margins)."""
    from iiir.parts import library as parts_lib

    def rows(poses):
        return [
            (p.model2rest.tobytes(), p.face_normal_in_model.tobytes(), p.area_mm2) for p in poses
        ]

    dropped = 0
    for scale in (0.001, 1.0, 3.0, 100.0):
        P = rng.normal(size=(2000, 3)) * np.array([30.0, 20.0, 8.0]) * scale
        com = P.mean(axis=0) + rng.normal(0.0, 0.5 * scale, 3)
        for margin in (0.0, 0.3 * scale, 1.0 * scale):
            fast = parts_lib.stable_poses(P, com, margin)
            with monkeypatch.context() as m:
                m.setattr(parts_lib, "_may_hold", lambda V, c, faces, margin: list(faces.items()))
                one_by_one = parts_lib.stable_poses(P, com, margin)
            assert rows(fast) == rows(one_by_one) and len(fast) >= 1, (scale, margin)
        hull = ConvexHull(P)
        faces: dict[tuple, list[int]] = {}
        for simplex, eq in zip(hull.simplices, hull.equations, strict=True):
            faces.setdefault(tuple(np.round(eq, 6)), []).extend(simplex.tolist())
        kept = [key for key, _ in parts_lib._may_hold(P, com, faces, 0.3 * scale)]
        assert kept == [key for key in faces if key in set(kept)]  # in order
        dropped += len(faces) - len(kept)
    assert dropped > 0  # it does drop some


def _write_part(tmp_path, spec, mesh_src="box"):
    folder = tmp_path / "mypart"
    folder.mkdir()
    src = PARTS_DIR / mesh_src / f"{mesh_src}.ply"
    (folder / "mesh.ply").write_bytes(src.read_bytes())
    (folder / "part.json").write_text(json.dumps({"mesh": "mesh.ply", **spec}))
    return folder


def test_a_dropped_in_part_loads(tmp_path):
    folder = _write_part(
        tmp_path,
        {"target": {"point_mm": [0, 0, 40], "normal": [0, 0, 1], "standoff_mm": 150}},
    )
    part = load_part(folder)
    assert part.name == "mypart" and part.standoff_mm == 150


@pytest.mark.parametrize(
    "target, message",
    [
        ({"point_mm": [0, 0, 45], "normal": [0, 0, 1], "standoff_mm": 150}, "from the surface"),
        ({"point_mm": [0, 0, 40], "normal": [0, 0, 2], "standoff_mm": 150}, "unit length"),
        ({"point_mm": [0, 0, 40], "normal": [0, 0, -1], "standoff_mm": 150}, "into the part"),
        ({"point_mm": [0, 0, 40], "normal": [0, 0, 1], "standoff_mm": -1}, "standoff"),
        ({"point_mm": [0, "x", 40], "normal": [0, 0, 1], "standoff_mm": 1}, "point_mm"),
    ],
)
def test_bad_targets_are_refused(tmp_path, target, message):
    with pytest.raises(ValueError, match=message):
        load_part(_write_part(tmp_path, {"target": target}))


def test_an_open_or_missing_mesh_is_refused(tmp_path):
    folder = tmp_path / "open"
    folder.mkdir()
    (folder / "mesh.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    )
    spec = {
        "mesh": "mesh.ply",
        "target": {"point_mm": [0, 0, 0], "normal": [0, 0, 1], "standoff_mm": 100},
    }
    (folder / "part.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match="not a closed surface"):
        load_part(folder)
    with pytest.raises(ValueError, match="unknown part"):
        load_part("no_such_part")
    (folder / "part.json").write_text(json.dumps({**spec, "mesh": "gone.stl"}))
    with pytest.raises(ValueError, match="not found"):
        load_part(folder)
