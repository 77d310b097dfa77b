"""Signature analysis: known-truth signatures of synthetic shapes, the invariances, training
and recognition, the improved recognizer on real MPEG-7 silhouettes, bad input, the CLI."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from iiir.cli import main
from iiir.config import SHARED_DATA_DIR
from iiir.signatures import baselines as sig_base
from iiir.signatures import blobs as sig_blobs
from iiir.signatures import improved as sig_improved
from iiir.signatures import model as sig_model
from iiir.signatures import paper as sig_paper
from iiir.signatures import result as sig_result

MPEG7 = SHARED_DATA_DIR / "shapes" / "mpeg7_ce1_partB"
needs_mpeg7 = pytest.mark.skipif(not MPEG7.is_dir(), reason="MPEG-7 silhouettes not present")


def disc(radius=80, centre=(150, 140), size=(300, 300)):
    img = np.zeros(size, np.uint8)
    cv2.circle(img, centre, radius, 255, -1)
    return img


def rectangle(w=240, h=100, angle=0.0, size=400):
    """A w x h rectangle (pixels) turned by ``angle`` degrees about the image centre."""
    img = np.zeros((size, size), np.uint8)
    box = cv2.boxPoints(((size / 2, size / 2), (w, h), angle))
    cv2.fillPoly(img, [np.round(box).astype(np.int32)], 255)
    return img


def polygon(points, size=300):
    img = np.zeros((size, size), np.uint8)
    cv2.fillPoly(img, [np.asarray(points, np.int32)], 255)
    return img


def shapes():
    """Four synthetic parts, none a turned copy of another."""
    return {
        "disc": disc(70),
        "bar": rectangle(220, 70, size=300),
        "triangle": polygon([(40, 250), (260, 250), (90, 50)]),
        "ell": polygon([(50, 50), (110, 50), (110, 190), (250, 190), (250, 250), (50, 250)]),
    }


def poses(img, n, rng, mirror=False):
    return [
        sig_blobs.pose_variant(
            img, rng.uniform(0, 360), rng.uniform(0.6, 1.4), rng.uniform(-9, 9, 2), mirror
        )
        for _ in range(n)
    ]


# --------------------------------------------------------------------------- known truth


def test_disc_polar_signature_is_its_radius_and_its_descriptors_a_circles():
    b = sig_blobs.blob_from_image(disc(80))
    r = sig_blobs.polar_signature(b, normalize=False)
    # the outline runs through pixel centres: within one pixel of the drawn radius
    assert np.all(np.abs(r - 80) <= 1.0)
    np.testing.assert_allclose(sig_blobs.polar_signature(b), r / np.sqrt(b.area))
    assert abs(b.descriptors["compactness"] - 1) < 0.02
    assert abs(b.descriptors["roundness"] - 1) < 0.02
    assert b.descriptors["eccentricity"] < 0.05
    assert b.descriptors["bays"] == 0
    np.testing.assert_allclose(b.centroid, [150, 140], atol=0.05)


@pytest.mark.parametrize("angle", [0.0, 30.0, 117.0])
def test_rectangle_polar_and_offset_signatures(angle):
    w, h = 240, 100
    b = sig_blobs.blob_from_image(rectangle(w, h, angle))
    # the MIA lies along the long side
    along = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    assert abs(abs(b.mia @ along) - 1) < 1e-3
    th = 2 * np.pi * np.arange(sig_blobs.N_RULERS) / sig_blobs.N_RULERS
    with np.errstate(divide="ignore"):
        truth = np.minimum(w / 2 / np.abs(np.cos(th)), h / 2 / np.abs(np.sin(th)))
    polar = sig_blobs.polar_signature(b, normalize=False)
    # rounding the corners to pixels moves the outline by up to a pixel (1.5 on a slant)
    assert np.max(np.abs(polar - truth)) <= 1.6
    lin = sig_blobs.linear_offset_signature(b, normalize=False)
    assert np.all(np.abs(lin - h) <= 2.0)
    assert abs(b.descriptors["eccentricity"] - np.sqrt(1 - (h / w) ** 2)) < 0.01
    assert abs(b.descriptors["compactness"] - 4 * np.pi * w * h / (2 * (w + h)) ** 2) < 0.01


def test_bays_counts_deep_notches_only():
    u = polygon(
        [(40, 40), (110, 40), (110, 200), (190, 200), (190, 40), (260, 40), (260, 260), (40, 260)]
    )
    assert sig_blobs.blob_from_image(u).descriptors["bays"] == 1
    assert sig_blobs.blob_from_image(rectangle(200, 120)).descriptors["bays"] == 0


def test_edge_angle_to_mia_and_arc_radius():
    b = sig_blobs.blob_from_image(rectangle(240, 100, 30.0))
    box = cv2.boxPoints(((200, 200), (240, 100), 30.0))  # corners in order round the box
    lengths = [np.linalg.norm(box[(i + 1) % 4] - box[i]) for i in range(4)]
    long_i = int(np.argmax(lengths))
    inset = lambda p, q: (p + 0.2 * (q - p), q + 0.2 * (p - q))  # noqa: E731
    a, c = inset(box[long_i], box[(long_i + 1) % 4])
    assert sig_blobs.edge_angle_to_mia(b, a, c) < 0.5
    a, c = inset(box[(long_i + 1) % 4], box[(long_i + 2) % 4])
    assert abs(sig_blobs.edge_angle_to_mia(b, a, c) - 90) < 0.5
    d = sig_blobs.blob_from_image(disc(60))
    o = d.centroid
    r = sig_blobs.arc_radius(d, o + [60, 0], o + [0, 60], o + [-60, 0])
    assert abs(r - 60) < 1.0


# --------------------------------------------------------------------------- invariances


@needs_mpeg7
def test_polar_signature_does_not_depend_on_position_turn_or_scale():
    key = sig_blobs.read_image(MPEG7 / "key-1.png")
    ref = sig_blobs.polar_signature(sig_blobs.blob_from_image(key))
    for angle in range(0, 360, 45):
        for scale in (0.7, 1.3):
            v = sig_blobs.pose_variant(key, angle, scale, (6, -4))
            p = sig_blobs.polar_signature(sig_blobs.blob_from_image(v))
            # resampling a silhouette moves its outline by about a pixel: rulers of ~100 px
            assert np.median(np.abs(p - ref) / ref) < 0.01


@needs_mpeg7
def test_improved_signature_distance_ignores_start_turn_scale_and_mirror():
    key = sig_blobs.read_image(MPEG7 / "key-1.png")
    other = sig_blobs.read_image(MPEG7 / "fork-1.png")
    t = np.stack(
        [sig_improved.improved_signature(sig_blobs.blob_from_image(x)) for x in (key, other)]
    )
    rng = np.random.default_rng(3)
    for mirror in (False, True):
        for v in poses(key, 6, rng, mirror):
            d = sig_improved.signature_distances(
                sig_improved.improved_signature(sig_blobs.blob_from_image(v))[None], t
            )[0]
            assert d[0] < 0.2 * d[1]


def test_correlate_finds_the_shift_and_the_mirror():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(1, 4, 128))
    spectra = sig_improved.template_spectra(t)
    q = np.roll(t[0], 37, axis=-1)
    d, s, m = sig_improved.correlate(q[None], spectra)
    assert d[0, 0] < 1e-5 * np.sum(t**2) and not m[0, 0]  # float32 spectra
    np.testing.assert_allclose(np.roll(q, -int(s[0, 0]), axis=-1), t[0])
    qm = np.roll(t[0][:, ::-1], 5, axis=-1)
    d, s, m = sig_improved.correlate(qm[None], spectra)
    assert d[0, 0] < 1e-5 * np.sum(t**2) and m[0, 0]


# --------------------------------------------------------------------------- training, recognition


def test_training_table_and_the_paper_rule():
    rng = np.random.default_rng(1)
    train = {k: poses(v, 5, rng) for k, v in shapes().items()}
    objects = [
        sig_paper.train_object(k, [sig_blobs.blob_from_image(i) for i in v])
        for k, v in train.items()
    ]
    bar = objects[1]
    assert bar.instances == 5
    np.testing.assert_array_less(bar.polar_min - 1e-12, bar.polar_mean)
    np.testing.assert_array_less(bar.polar_mean, bar.polar_max + 1e-12)
    np.testing.assert_allclose(bar.dispersion, (bar.polar_max - bar.polar_min) / bar.polar_mean)
    # the same disc shown again turned and moved, at one scale: every ruler its radius
    shown = [sig_blobs.pose_variant(shapes()["disc"], a, 1.0, (3, -2)) for a in (0, 50, 140, 260)]
    rows = sig_paper.polar_table([sig_blobs.blob_from_image(i) for i in shown], 10)
    assert len(rows) == 10 and all(r[5] == 1 for r in rows)
    assert all(abs(r[3] - 70) <= 1.5 and r[4] <= 3 / 70 for r in rows)
    # new poses of each trained part are recognized at the default 95 %; a star is void
    for name, img in shapes().items():
        for v in poses(img, 3, rng, mirror=False):
            rec = sig_paper.recognize_paper(objects, sig_blobs.blob_from_image(v), 0.08)
            assert rec.name == name, (name, rec)
    star = polygon(
        [
            (150 + r * np.cos(a), 150 + r * np.sin(a))
            for a, r in zip(
                np.linspace(0, 2 * np.pi, 10, endpoint=False), [120, 50] * 5, strict=True
            )
        ]
    )
    assert sig_paper.recognize_paper(objects, sig_blobs.blob_from_image(star), 0.08).name is None
    # at 0 % verification anything in the class passes; at 100 % every ruler must
    blob = sig_blobs.blob_from_image(poses(shapes()["bar"], 1, rng)[0])
    assert sig_paper.recognize_paper(objects, blob, 0.0, 0.0).name == "bar"
    with pytest.raises(ValueError, match="verification"):
        sig_paper.recognize_paper(objects, blob, 0.1, 120)


def test_model_recognizes_new_poses_rejects_unknown_and_round_trips(tmp_path):
    rng = np.random.default_rng(2)
    train = {k: poses(v, 6, rng) + poses(v, 2, rng, mirror=True) for k, v in shapes().items()}
    model = sig_model.train(train)
    assert model.improved.calibration["leave_one_object_out_void"] >= sig_result.TARGET_VOID
    for name, img in shapes().items():
        for v in poses(img, 3, rng, mirror=True):
            assert model.recognize(v).name == name
    path = model.save(tmp_path / "m.json")
    again = sig_model.SignatureModel.load(path)
    v = poses(shapes()["ell"], 1, rng)[0]
    a, b = model.recognize(v), again.recognize(v)
    assert (a.name, a.object_class) == (b.name, b.object_class)
    assert abs(a.score - b.score) < 1e-4 * max(1.0, a.score)  # templates stored as float32
    p1, p2 = model.recognize(v, "paper"), again.recognize(v, "paper")
    assert p1 == p2


def test_candidate_screen_keeps_the_nearest_and_another_object():
    rng = np.random.default_rng(4)
    names = [f"o{k}" for k in range(40) for _ in range(5)]
    t = rng.normal(size=(200, 4, 128))
    z = np.exp(2j * np.pi * np.arange(128) / 128) * (1 + 0.1 * rng.normal(size=(200, 128)))
    rec = sig_improved.ImprovedRecognizer(names, t, z / np.linalg.norm(z, axis=1, keepdims=True))
    q = np.roll(t[17], 11, axis=-1) + 0.01 * rng.normal(size=(4, 128))
    idx, shift, mirrored = rec.candidates(q)
    full = sig_improved.correlate(q[None], sig_improved.template_spectra(t))[0][0]
    assert idx[0] == 17 == int(np.argmin(full))
    assert {names[i] for i in idx} - {names[17]}
    idx, d = rec.distances(q, np.roll(rec.shapes[17], 11))
    assert idx[int(np.argmin(d))] == 17


@needs_mpeg7
def test_improved_recognizer_on_real_silhouettes_held_out():
    """Train on instances 1-7 of 50 MPEG-7 classes; instances 8-10 are new shapes of known
    classes and the other 10 classes unknown parts."""
    files = sig_blobs.read_training_images(MPEG7)
    classes = sorted(files)
    rng = np.random.default_rng(0)
    unknown = set(rng.choice(classes, 10, replace=False))
    number = lambda p: int(p.stem.rsplit("-", 1)[1])  # noqa: E731
    train = {
        c: [sig_blobs.read_image(p) for p in files[c] if number(p) <= 7]
        for c in classes
        if c not in unknown
    }
    model = sig_model.train(train, calibrate_paper=False)
    known = [(c, sig_blobs.read_image(p)) for c in train for p in files[c] if number(p) > 7]
    right = np.mean([model.recognize(img).name == c for c, img in known])
    void = np.mean(
        [model.recognize(sig_blobs.read_image(p)).name is None for c in unknown for p in files[c]]
    )
    # leave-one-out on this training set estimates both; 150 known and 100 unknown images
    # give a binomial spread of about 3 and 4 points
    cal = model.improved.calibration
    assert right >= cal["leave_one_out_top1"] - 0.1, (right, cal)
    assert void >= cal["leave_one_object_out_void"] - 0.15, (void, cal)
    assert right >= 0.8 and void >= 0.75
    baseline = sig_base.MatchShapesRecognizer(
        [c for c in train for _ in train[c]],
        [sig_blobs.blob_from_image(i) for c in train for i in train[c]],
    )
    baseline.calibrate()
    base_right = np.mean(
        [baseline.recognize(sig_blobs.blob_from_image(img)).name == c for c, img in known]
    )
    assert right > base_right


# --------------------------------------------------------------------------- bad input


def test_bad_images():
    with pytest.raises(ValueError, match="empty"):
        sig_blobs.blob_from_image(np.zeros((40, 40), np.uint8))
    speck = np.zeros((40, 40), np.uint8)
    speck[5, 5] = 255
    with pytest.raises(ValueError, match="no blob"):
        sig_blobs.blob_from_image(speck)
    with pytest.raises(ValueError, match="8-bit"):
        sig_blobs.blob_from_image(np.zeros((40, 40), np.uint16))
    # a dark part on a light ground is found the same as a light one on a dark ground
    img = rectangle(200, 80)
    a, b = sig_blobs.blob_from_image(img), sig_blobs.blob_from_image(255 - img)
    assert abs(a.area - b.area) / a.area < 0.03


def test_several_blobs_recognize_the_largest_and_say_so():
    img = rectangle(200, 80)
    cv2.circle(img, (40, 40), 15, 255, -1)
    b = sig_blobs.blob_from_image(img)
    assert b.blobs == 2 and abs(b.area - 199 * 79) < 300
    assert "largest" in sig_result.Recognition("x", "x", 1.0, blobs=2).to_dict("a.png")["note"]


# --------------------------------------------------------------------------- the CLI


@pytest.fixture
def trained(tmp_path):
    rng = np.random.default_rng(5)
    folder = tmp_path / "train"
    folder.mkdir()
    for name, img in shapes().items():
        for k, v in enumerate(poses(img, 5, rng), 1):
            cv2.imwrite(str(folder / f"{name}-{k}.png"), v)
    model = tmp_path / "model.json"
    assert main(["signature", "train", str(folder), "--out", str(model)]) == 0
    return tmp_path, model, rng


def test_cli_train_and_recognize(trained, capsys):
    tmp, model, rng = trained
    capsys.readouterr()
    img = tmp / "bar.png"
    cv2.imwrite(str(img), poses(shapes()["bar"], 1, rng)[0])
    assert main(["signature", "recognize", str(model), str(img), str(img)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 2
    assert out[0]["image"] == str(img) and out[0]["name"] == "bar"
    assert {"image", "name", "class", "score"} <= set(out[0])
    assert (
        main(
            [
                "signature",
                "recognize",
                str(model),
                str(img),
                "--method",
                "paper",
                "--tolerance",
                "0.1",
                "--verification",
                "90",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out[0]["name"] == "bar" and out[0]["in_tolerance_percent"] >= 90


def test_cli_train_from_sub_folders(tmp_path, capsys):
    rng = np.random.default_rng(6)
    for name, img in list(shapes().items())[:3]:
        (tmp_path / name).mkdir()
        for k, v in enumerate(poses(img, 4, rng)):
            cv2.imwrite(str(tmp_path / name / f"view{k}.png"), v)
    assert main(["signature", "train", str(tmp_path), "--out", str(tmp_path / "m.json")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["objects"] == 3 and summary["instances"] == 12


def test_cli_bad_input(trained, capsys, tmp_path):
    tmp, model, _ = trained
    capsys.readouterr()
    empty = tmp / "empty.png"
    cv2.imwrite(str(empty), np.zeros((30, 30), np.uint8))
    junk = tmp / "junk.png"
    junk.write_text("not an image")
    foreign = tmp / "cell.json"
    foreign.write_text(json.dumps({"format": "something else"}))
    cases = [
        (["signature", "recognize", str(model), str(empty)], "empty"),
        (["signature", "recognize", str(model), str(junk)], "unreadable"),
        (["signature", "recognize", str(model), str(tmp / "none.png")], "not found"),
        (["signature", "recognize", str(foreign), str(empty)], "not an iiir signature model"),
        (["signature", "recognize", str(model), str(empty), "--tolerance", "0.1"], "paper"),
        (
            [
                "signature",
                "recognize",
                str(model),
                str(empty),
                "--method",
                "paper",
                "--verification",
                "101",
            ],
            "0 to 100",
        ),
        (["signature", "train", str(tmp / "nowhere"), "--out", str(tmp / "x.json")], "not found"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not (tmp / "x.json").exists()
