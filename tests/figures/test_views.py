"""The interactive views draw exactly the data they are given."""

import numpy as np
import pytest

from iiir.figures import views
from iiir.frames import make_transform


def _cube():
    V = np.array([[x, y, z] for x in (0, 10) for y in (0, 10) for z in (0, 10)], float)
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 5, 7], [4, 7, 6]])
    return V, F


def test_registration_view_places_the_model_at_its_pose():
    V, F = _cube()
    T = make_transform(np.eye(3), [100.0, -50.0, 800.0])
    scan = V + T[:3, 3]
    fig = views.registration_view(scan, V, F, T, [105, -45, 810], [0, 0, -1], [105, -45, 500])
    by = {t.name: t for t in fig.data}
    model = by["registered model"]
    np.testing.assert_allclose(np.column_stack([model.x, model.y, model.z]), V + T[:3, 3])
    np.testing.assert_allclose(by["normal"].z, [810, 770])  # 40 mm along the normal
    assert fig.layout.scene.aspectmode in ("data", "manual")


def test_long_scenes_keep_legible_proportions():
    t = np.linspace(0, 10, 50)
    cam = np.column_stack([np.linspace(-1500, 1500, 50), np.full(50, 20.0), np.full(50, 900.0)])
    cam[:, 2] += np.linspace(0, 30, 50)
    fig = views.camera_path_view(cam, t)
    r = fig.layout.scene.aspectratio
    assert fig.layout.scene.aspectmode == "manual"
    assert r.x == pytest.approx(1.0) and r.y == pytest.approx(0.25) and r.z == pytest.approx(0.25)
    assert "stretched" in fig.layout.title.text
    compact = views.camera_path_view(cam[:, [0, 0, 0]] * [1, 0.8, 0.5], t)
    assert compact.layout.scene.aspectmode == "data"


def test_plant_view_shows_every_station_and_its_state():
    st = [
        {"name": "insp1", "cell": "iiir", "state": "lost", "parts": 3},
        {"name": "pick1", "cell": "kwon", "state": "idle", "parts": 7},
    ]
    fig = views.plant_view(st)
    names = [t.name for t in fig.data if t.name]
    assert names == ["supervisor", "insp1: lost", "pick1: idle"]
    texts = " ".join(t.text[0] for t in fig.data if t.text is not None)
    assert "3 steps" in texts and "7 steps" in texts
