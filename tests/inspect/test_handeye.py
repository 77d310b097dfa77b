"""Eye-in-hand calibration on the real photos of a dot grid (ROS-Industrial's
industrial_calibration example set, bundled in datasets/dotgrid): the grid must land on one
place in the robot's base from every photo, at most half as spread as OpenCV's best."""

import json

import cv2
import numpy as np
import pytest

from iiir.cli import main
from iiir.datasets import DOTGRID_DIR
from iiir.inspect import commission as ic
from iiir.inspect.cell import Intrinsics
from iiir.inspect.handeye import grid_object, read_set

#: The spacing the photos support (notebook 08's study; the print says 20 mm, the set's YAML
#: 25.4 mm).
SPACING = 24.8


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("he") / "handeye.json"
    assert main(["handeye", str(DOTGRID_DIR), "--spacing", str(SPACING), "--out", str(out)]) == 0
    return json.loads(out.read_text())


def _independent_centres(img, order_like):
    """The dots found by OpenCV's own circle-grid detector (not iiir's), put in the order of
    iiir's detection by nearest neighbours (the correspondence only)."""
    params = cv2.SimpleBlobDetector_Params()
    params.filterByArea, params.minArea, params.maxArea = True, 20, 5000
    det = cv2.SimpleBlobDetector_create(params)
    ok, c = cv2.findCirclesGrid(img, (10, 10), cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=det)
    if not ok:
        return None
    c = c.reshape(-1, 2)
    d = np.linalg.norm(order_like[:, None] - c[None], axis=2)
    pick = d.argmin(axis=1)
    if len(set(pick.tolist())) != len(c) or d.min(axis=1).max() > 5.0:
        return None
    return c[pick]


def test_the_grid_lands_on_one_place_twice_as_well_as_opencvs_best(result):
    """Recomputed from the JSON's intrinsics and camera2flange alone, with OpenCV's own dot
    centres: each photo's grid pose (solvePnP), carried into the base by its flange pose;
    the mean distance of the grid's centre from its mean against Park's, Tsai's, ... on the
    same photos and the same detections."""
    data = read_set(DOTGRID_DIR)
    i = result["intrinsics"]
    intr = Intrinsics(i["fx"], i["fy"], i["cx"], i["cy"], tuple(i["dist"]), 640, 480)
    c2f = np.array(result["camera2flange"])
    obj = grid_object(SPACING)
    centre = np.r_[obj[:, :2].mean(axis=0), 0.0]
    from iiir import dotgrid

    grids, flanges = [], []
    for img, F in zip(data.images, data.flange2base, strict=True):
        g = _independent_centres(img, dotgrid.find_grid(img).reshape(-1, 2))  # the order only
        if g is not None:
            grids.append(g)
            flanges.append(F)
    assert len(grids) >= 12
    mine = []
    for g, F in zip(grids, flanges, strict=True):
        ok, r, t = cv2.solvePnP(obj, g.reshape(-1, 1, 2), intr.K(), intr.distortion())
        mine.append(F @ c2f @ ic._pose(r, t))
    ours = ic.spread_mm(np.array(mine), centre)
    rms, K, dist, rv, tv = cv2.calibrateCamera(
        [obj.astype(np.float32)] * len(grids),
        [g.reshape(-1, 1, 2).astype(np.float32) for g in grids],
        (640, 480),
        None,
        None,
    )
    t2c = [ic._pose(r, t) for r, t in zip(rv, tv, strict=True)]
    theirs = {
        m: ic.spread_mm(ic.target_in_robot(flanges, X, t2c), centre)["mean"]
        for m, X in ic.hand_eye(flanges, t2c).items()
    }
    assert ours["mean"] <= 0.5 * min(theirs.values()), (ours, theirs)


def test_the_json_has_the_fields_other_tools_read(result):
    for key in ("intrinsics", "camera2flange", "target2base", "photos", "spread_mm"):
        assert key in result
    assert set(result["intrinsics"]) == {"fx", "fy", "cx", "cy", "dist"}
    assert np.array(result["camera2flange"]).shape == (4, 4)
    assert np.array(result["target2base"]).shape == (4, 4)
    assert set(result["spread_mm"]) == {"mean", "worst"}
    assert len(result["photos"]) == 15
    assert all({"image", "used", "residual_px"} <= set(p) for p in result["photos"])
    # the spacing the photos support, found from the data (the print's 20 mm and the YAML's
    # 25.4 mm are both off)
    assert abs(result["spacing_supported_mm"] - SPACING) < 0.3


def test_bad_sets_are_refused_in_one_line(tmp_path, capsys):
    assert main(["handeye", str(tmp_path), "--spacing", "24.8"]) == 2
    assert "cal_data.yaml" in capsys.readouterr().err
    assert main(["handeye", str(DOTGRID_DIR), "--spacing", "-1"]) == 2
    assert "spacing" in capsys.readouterr().err
