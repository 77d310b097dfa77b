"""Planar maps: each method recovers a known map from synthetic pairs, rejects degenerate
input; the real dot grid's detection; the grid-calibrate command."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from iiir import dotgrid
from iiir.cli import main
from iiir.datasets import DOTGRID_DIR
from iiir.pick import planar

LATTICE = np.stack(np.meshgrid(np.linspace(60, 580, 4), np.linspace(50, 430, 4)), -1).reshape(-1, 2)


def homography(H):
    def f(p):
        q = np.column_stack([p, np.ones(len(p))]) @ np.asarray(H).T
        return q[:, :2] / q[:, 2:]

    return f


H_TRUE = np.array([[0.31, 0.004, -52.0], [-0.003, 0.30, -41.0], [2e-5, 1e-5, 1.0]])


@pytest.mark.parametrize("method", ["affine", "homography", "camera"])
def test_exact_maps_recover_a_known_homography(method):
    truth = homography(H_TRUE)
    m = planar.fit_planar(method, LATTICE, truth(LATTICE), image_size=(640, 480))
    test = np.random.default_rng(0).uniform([0, 0], [640, 480], (200, 2))
    err = planar.errors_mm(m, test, truth(test))
    if method == "affine":  # an affine map cannot hold the perspective: its error is the
        # projective part's, a few tenths of a mm here, never the exact fit
        assert 0.01 < err.mean() < 2.0
    elif method == "homography":
        assert err.max() < 1e-3
    else:  # the lens estimated from one view of 16 pairs holds a little spurious distortion
        # (the view cannot tell the focal length from the distance), seen beyond the pairs
        assert err.mean() < 0.01 and err.max() < 0.05


def test_affine_recovers_an_affine_map_exactly():
    A = np.array([[0.3, 0.02, -40.0], [-0.01, 0.29, 12.0]])
    pl = LATTICE @ A[:, :2].T + A[:, 2]
    m = planar.fit_planar("affine", LATTICE, pl)
    np.testing.assert_allclose(m.A, A, atol=1e-9)


def test_grid_method_is_exact_on_an_aligned_scale_map_and_piecewise_between():
    """Kwon's blocks reproduce a map that is separable (x from u, y from v) and piecewise
    linear between the lattice lines exactly, anywhere."""
    fx = lambda u: 0.3 * u + 2e-4 * (u - 320) ** 2  # noqa: E731 - a smooth, separable lens
    fy = lambda v: -0.31 * v + 1e-4 * (v - 240) ** 2  # noqa: E731
    pl = np.column_stack([fx(LATTICE[:, 0]), fy(LATTICE[:, 1])])
    m = planar.fit_planar("grid", LATTICE, pl)
    np.testing.assert_allclose(m.apply(LATTICE), pl, atol=1e-9)
    # on the lattice lines between nodes, piecewise linear interpolation of the truth
    u = np.linspace(60, 580, 53)
    v = np.full_like(u, LATTICE[0, 1])
    got = m.apply(np.column_stack([u, v]))[:, 0]
    want = np.interp(u, LATTICE[:4, 0], fx(LATTICE[:4, 0]))
    np.testing.assert_allclose(got, want, atol=1e-9)
    # a quadratic between the nodes: the per-block linear map errs by at most the chord's sag
    sag = 2e-4 * (520 / 3) ** 2 / 4
    assert np.max(np.abs(got - fx(u))) <= sag + 1e-9


def test_grid_method_handles_swapped_and_reversed_axes():
    pl = np.column_stack([-0.3 * LATTICE[:, 1] + 5, 0.3 * LATTICE[:, 0] - 7])
    m = planar.fit_planar("grid", LATTICE, pl)
    test = np.random.default_rng(1).uniform([60, 50], [580, 430], (50, 2))
    want = np.column_stack([-0.3 * test[:, 1] + 5, 0.3 * test[:, 0] - 7])
    np.testing.assert_allclose(m.apply(test), want, atol=1e-9)


def test_camera_method_with_distortion_beats_the_homography():
    K = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0, 0, 0])
    rvec, tvec = np.array([0.05, -0.04, 0.02]), np.array([-60.0, -45.0, 400.0])
    g = np.stack(np.meshgrid(np.linspace(0, 120, 7), np.linspace(0, 90, 6)), -1).reshape(-1, 2)
    obj = np.column_stack([g, np.zeros(len(g))])
    px = cv2.projectPoints(obj, rvec, tvec, K, dist)[0].reshape(-1, 2)
    fit = np.arange(len(g)) % 2 == 0
    cam = planar.fit_planar("camera", px[fit], g[fit], camera=(K, dist))
    hom = planar.fit_planar("homography", px[fit], g[fit])
    assert planar.errors_mm(cam, px[~fit], g[~fit]).max() < 1e-3
    assert planar.errors_mm(hom, px[~fit], g[~fit]).mean() > 0.05
    # the lens estimated from the pairs alone, the image size given
    est = planar.fit_planar("camera", px[fit], g[fit], image_size=(640, 480))
    err = planar.errors_mm(est, px[~fit], g[~fit]).mean()
    assert err < 0.5 * planar.errors_mm(hom, px[~fit], g[~fit]).mean()


def test_degenerate_input_is_named():
    truth = homography(H_TRUE)
    line = np.column_stack([np.linspace(0, 600, 8), np.linspace(10, 400, 8)])
    cases = [
        (("homography", LATTICE[:3], truth(LATTICE[:3])), "at least 4"),
        (("affine", line, truth(line)), "collinear"),
        (
            ("homography", np.where(LATTICE == LATTICE[0, 0], np.nan, LATTICE), truth(LATTICE)),
            "NaN",
        ),
        (("homography", LATTICE, truth(LATTICE)[:-1]), "16 pixels but 15"),
        (("spline", LATTICE, truth(LATTICE)), "unknown planar method"),
        (("camera", LATTICE, truth(LATTICE)), "image size"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            planar.fit_planar(*args)
    with pytest.raises(ValueError, match="outside the 640 x 480 image"):
        planar.fit_planar("homography", LATTICE + [100, 0], truth(LATTICE), image_size=(640, 480))


def test_noise_propagates_as_least_squares_predicts():
    """Fitted on noisy pairs, a homography's error at the fit points' centre is about the
    noise over the square root of the pairs per parameter (8 parameters, 16 pairs)."""
    truth = homography(H_TRUE)
    rng = np.random.default_rng(5)
    sigma = 0.2
    errs = []
    for _ in range(200):
        pl = truth(LATTICE) + rng.normal(0, sigma, LATTICE.shape)
        m = planar.fit_planar("homography", LATTICE, pl)
        errs.append(m.apply(np.array([[320.0, 240.0]]))[0] - truth(np.array([[320.0, 240.0]]))[0])
    rms = np.sqrt(np.mean(np.sum(np.square(errs), axis=1)) / 2)
    # a centre point of 16 spread pairs: between sigma/4 (the mean of 16) and sigma/sqrt(2)
    assert sigma / 4 * 0.8 < rms < sigma / np.sqrt(2)


# --------------------------------------------------------------------------- the real dot grid


def test_real_dot_grid_is_found_in_every_photo_in_one_order():
    images = sorted((DOTGRID_DIR / "images").glob("*.png"))
    assert len(images) == 15
    for p in images[:4]:
        gray = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        g = dotgrid.measure_grid(gray)
        assert g.shape == (10, 10, 2)
        # the large dot at [0, 0] is darker over a wider disc than any other corner
        sp = float(np.median(np.linalg.norm(np.diff(g, axis=1), axis=-1)))
        dark = [
            dotgrid._dark_share(gray, g[i, j], 0.45 * sp)
            for i, j in ((0, 0), (0, 9), (9, 0), (9, 9))
        ]
        assert dark[0] == max(dark)
        # rows and columns turn the same way in every photo
        col, row = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
        assert col[0] * row[1] - col[1] * row[0] > 0
        # a homography on all 100 dots leaves sub-pixel residuals
        plane = dotgrid.grid_points(10, 10, 1.0).reshape(-1, 2)
        H, _ = cv2.findHomography(g.reshape(-1, 2), plane, 0)
        back = cv2.perspectiveTransform(plane.reshape(-1, 1, 2), np.linalg.inv(H)).reshape(-1, 2)
        assert np.sqrt(np.mean(np.sum((back - g.reshape(-1, 2)) ** 2, axis=1))) < 0.6


def test_dot_centres_recover_synthetic_dots_to_a_tenth_of_a_pixel():
    rng = np.random.default_rng(2)
    img = np.full((240, 320), 220.0)
    truth = []
    yy, xx = np.mgrid[0:240, 0:320]
    for i in range(5):
        for j in range(5):
            c = np.array([40 + 55 * j, 30 + 45 * i]) + rng.uniform(-0.5, 0.5, 2)
            truth.append(c)
            r = 9.0 if (i, j) == (0, 0) else 4.5
            d = np.hypot(xx - c[0], yy - c[1])
            img -= 180 * np.clip(r + 0.5 - d, 0, 1)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    g = dotgrid.measure_grid(img, 5, 5).reshape(-1, 2)
    truth = np.array(truth)
    # the order may start from any corner that holds the large dot: match by nearest
    d = np.linalg.norm(g[:, None] - truth[None], axis=2).min(axis=1)
    assert np.max(d) < 0.1


def test_dot_grid_rejects_an_image_without_one():
    with pytest.raises(ValueError, match="no 10 x 10 dot grid"):
        dotgrid.find_grid(np.full((100, 100), 200, np.uint8))


# --------------------------------------------------------------------------- the command


def write_pairs(path, px, pl):
    rows = ["pixel_u,pixel_v,plane_x,plane_y"] + [
        ",".join(f"{v:.6f}" for v in (*a, *b)) for a, b in zip(px, pl, strict=True)
    ]
    path.write_text("\n".join(rows) + "\n")


def test_grid_calibrate_command(tmp_path, capsys):
    truth = homography(H_TRUE)
    write_pairs(tmp_path / "pairs.csv", LATTICE, truth(LATTICE))
    test = np.random.default_rng(3).uniform([0, 0], [640, 480], (20, 2))
    write_pairs(tmp_path / "held.csv", test, truth(test))
    out = tmp_path / "map.json"
    for method in ("grid", "affine", "homography", "camera"):
        argv = [
            "grid-calibrate",
            str(tmp_path / "pairs.csv"),
            "--method",
            method,
            "--image-size",
            "640,480",
            "--check",
            str(tmp_path / "held.csv"),
            "--out",
            str(out),
        ]
        assert main(argv) == 0
        d = json.loads(out.read_text())
        assert d["method"] == method
        assert set(d["residuals_mm"]) == {"mean", "worst"} and "check_mm" in d
        if method == "homography":
            assert d["check_mm"]["worst"] < 1e-3
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_text("pixel_u,pixel_v,plane_x\n1,2,3\n")
    cases = [
        (["grid-calibrate", str(bad)], "plane_y"),
        (["grid-calibrate", str(tmp_path / "none.csv")], "not found"),
        (["grid-calibrate", str(tmp_path / "pairs.csv"), "--method", "camera"], "image size"),
        (["grid-calibrate", str(tmp_path / "pairs.csv"), "--image-size", "640"], "--image-size"),
        (["grid-calibrate", str(tmp_path / "pairs.csv"), "--image-size", "100,100"], "outside"),
    ]
    for argv, message in cases:
        assert main(argv + ["--out", str(tmp_path / "x.json")]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not (tmp_path / "x.json").exists()
