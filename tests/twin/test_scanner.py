"""The scanner twin: it sees what is visible, with the noise it claims, and saves what it saw."""

import dataclasses

import numpy as np
import open3d as o3d
import pytest

from iiir.frames import apply_transform, invert_transform
from iiir.parts.library import load_part
from iiir.registration.scan import Scan, read_scan
from iiir.twin.scanner import ScannerModel, TwinScan, scan_part


@pytest.fixture(scope="module")
def box():
    return load_part("box")


def test_noiseless_scan_lies_on_the_visible_top(box):
    scan = scan_part(
        box,
        seed=0,
        placement={"x_mm": 0, "y_mm": 0, "yaw_deg": 0},
        scanner=dataclasses.replace(ScannerModel().noiseless(), belt_margin_sigma=0),
    )
    in_model = apply_transform(invert_transform(scan.model2scanner), scan.points_in_scanner)
    on_part = in_model[:, 2] > 1.0  # the belt itself is kept when there is no noise margin
    # seen from above, only the top face (z = 40 in M) of the box is visible
    np.testing.assert_allclose(in_model[on_part, 2], 40.0, atol=1e-3)
    assert np.all(np.abs(in_model[on_part, 0]) <= 50 + 1e-3)


def test_depth_noise_matches_the_model(box):
    """Residual std of the top face along Z_S against the model's noise at that depth:
    N ~ 5000 points, so the sample std is within 4 / sqrt(2N) ~ 4 % of the truth."""
    scanner = dataclasses.replace(ScannerModel(), outlier_fraction=0.0)
    scan = scan_part(box, seed=3, placement={"x_mm": 0, "y_mm": 0, "yaw_deg": 0}, scanner=scanner)
    in_model = apply_transform(invert_transform(scan.model2scanner), scan.points_in_scanner)
    top = np.abs(in_model[:, 2] - 40.0) < 10.0
    expected = scanner.noise_at(scan.points_in_scanner[top, 2])[:, 2]
    ratio = np.std(in_model[top, 2]) / np.sqrt(np.mean(expected**2))
    assert abs(ratio - 1.0) < 4 / np.sqrt(2 * top.sum())


def test_same_seed_same_scan(box):
    a = scan_part(box, seed=5)
    b = scan_part(box, seed=5)
    np.testing.assert_array_equal(a.points_in_scanner, b.points_in_scanner)
    c = scan_part(box, seed=6)
    assert c.points_in_scanner.shape != a.points_in_scanner.shape or not np.array_equal(
        c.points_in_scanner, a.points_in_scanner
    )


@pytest.mark.parametrize("x, y, yaw", [(10.0, -20.0, 30.0), (-35.0, 15.0, -12.0)])
def test_the_placement_is_where_the_scan_shows_the_part(box, x, y, yaw):
    """The box's 100 x 60 mm top face (z = 40 mm), found in the scan's points carried into the
    belt frame: its centre over the placed (x, y) within 1 mm (some 5,000 points of 2 mm
    noise put the mean within a tenth of that), its long side turned by the yaw within 1 deg
    (principal axes of the face's points; outliers along the rays trimmed)."""
    from iiir.twin import scene

    placement = {"x_mm": x, "y_mm": y, "yaw_deg": yaw, "stable_index": 0}
    scan = scan_part(box, seed=5, placement=placement)
    in_robot = apply_transform(scene.TRUE_SCANNER2ROBOT, scan.points_in_scanner)
    in_belt = apply_transform(invert_transform(scene.belt2robot(0.0)), in_robot)
    top = in_belt[np.abs(in_belt[:, 2] - 40.0) < 8.0, :2]
    top = top[np.linalg.norm(top - np.median(top, axis=0), axis=1) < 70.0]
    assert len(top) > 3000
    np.testing.assert_allclose(top.mean(axis=0), [x, y], atol=1.0)
    _, vectors = np.linalg.eigh(np.cov((top - top.mean(axis=0)).T))
    long_side = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1]))
    assert abs((long_side - yaw + 90.0) % 180.0 - 90.0) < 1.0


def test_save_and_read_round_trip(tmp_path, box):
    scan = scan_part(box, seed=1)
    for ext in (".ply", ".pcd", ".xyz"):
        path, truth = scan.save(tmp_path / f"scan{ext}")
        back = TwinScan.load(path)
        assert np.array_equal(Scan.load(path).points_in_scanner, back.points_in_scanner)
        assert not hasattr(Scan.load(path), "model2scanner")  # a method's scan holds no truth
        np.testing.assert_allclose(back.points_in_scanner, scan.points_in_scanner, atol=1e-4)
        np.testing.assert_allclose(back.model2scanner, scan.model2scanner)
        np.testing.assert_allclose(back.viewpoints_in_scanner, scan.viewpoints_in_scanner)


def test_bad_scan_files(tmp_path):
    with pytest.raises(ValueError, match="unknown extension"):
        read_scan(tmp_path / "scan.txt")
    with pytest.raises(ValueError, match="not found"):
        read_scan(tmp_path / "scan.ply")
    empty = tmp_path / "empty.xyz"
    empty.write_text("")
    with pytest.raises(ValueError, match="no points"):
        read_scan(empty)
    nan = tmp_path / "nan.xyz"
    nan.write_text("1 2 3\nnan 2 3\n")
    with pytest.raises(ValueError, match="NaN"):
        read_scan(nan)
    nan.write_text("nan nan nan\n" * 3)
    with pytest.raises(ValueError, match="no points"):
        read_scan(nan)
    nan.write_text("nan nan nan\n1 2 3\nnan nan nan\n1 nan 3\n")  # the file's row 3
    with pytest.raises(ValueError, match=r"NaN or inf \(first at row 3\)"):
        read_scan(nan)


def test_an_organized_clouds_pixels_without_a_return_are_left_out_and_counted(tmp_path):
    """A depth camera's organized cloud marks a pixel without a return by a point NaN in all
    three coordinates (PCL's is_dense 0): those rows are left out and counted, the others
    read as they are."""
    rng = np.random.default_rng(3)
    pts = rng.normal(0.0, 50.0, (40, 3)) + [0.0, 0.0, 600.0]
    rows = np.vstack([pts[:10], np.full((7, 3), np.nan), pts[10:], np.full((2, 3), np.nan)])
    path = tmp_path / "organized.pcd"
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(rows))
    assert o3d.io.write_point_cloud(str(path), cloud, write_ascii=True)
    scan = read_scan(path)
    assert scan.points_nan == 9
    np.testing.assert_allclose(scan.points_in_scanner, pts, atol=1e-9)
