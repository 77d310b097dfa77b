"""The labelled registration study: its rows and summary say what they claim."""

import numpy as np

from iiir.studies import registration as ev
from iiir.twin.cell import twin_cell


def test_wrong_model_rows_know_where_the_scanned_part_is():
    scans = list(ev.wrong_model_scans([("notched_block", "box"), ("bracket", "housing")], [0]))
    assert [s.source for s in scans] == ["wrong model"] * 2
    assert all(s.truth is None and s.part_truth is not None for s in scans)
    rows = ev.run_study(scans, ("general",))
    by = {r["scan"].split("/")[0]: r for r in rows}
    # no pose of a wrong model is right, whatever its status
    assert not any(r["right"] for r in rows)
    assert all(r["wrong_ok"] == (r["status"] == "ok") for r in rows)
    # the bracket against the housing model sits nowhere near the bracket and fails
    assert by["bracket"]["status"] == "failed" and not by["bracket"]["at_part_pose"]
    # the plain box fits the notched block's body: where it is accepted, it is at the block's
    # own pose (the notch is all that differs)
    if by["notched_block"]["status"] == "ok":
        assert by["notched_block"]["at_part_pose"]
    summary = {s["source"]: s for s in ev.summarise(rows)}["wrong model"]
    assert summary["n"] == 2 and summary["success"] == 0.0
    assert summary["wrong_ok_at_part_pose"] <= summary["wrong_ok"] <= 2


def test_summary_counts_match_the_rows():
    rows = [
        {
            "source": "s",
            "method": "m",
            "status": st,
            "right": rt,
            "ok": st == "ok",
            "wrong_ok": st == "ok" and not rt,
            "precise": rt,
            "rotation_deg": 1.0,
            "target_mm": np.nan,
            "seconds": sec,
        }
        for st, rt, sec in [
            ("ok", True, 1.0),
            ("ok", False, 3.0),
            ("failed", True, 2.0),
            ("ambiguous", False, 5.0),
        ]
    ]
    (s,) = ev.summarise(rows)
    assert s["n"] == 4 and s["success"] == 0.5 and s["ok"] == 0.5 and s["ok_and_right"] == 0.25
    assert s["wrong_ok"] == 1 and s["wrong_ok_at_part_pose"] == 0
    assert s["ambiguous"] == 0.25 and s["failed"] == 0.25 and s["seconds_median"] == 2.5


def test_tables_of_the_study():
    from iiir.parts.library import load_part
    from iiir.registration import Model

    header, rows = ev.symmetry_table({"bracket": Model.from_part(load_part("bracket"))})
    assert header[0] == "model" and rows == [["bracket", 0, 0, rows[0][3]]]
    summary = [dict.fromkeys(ev.SUMMARY_COLUMNS, 1) | {"source": "twin", "method": "general"}]
    header, table = ev.summary_table(summary)
    assert header == list(ev.SUMMARY_COLUMNS) and table[0][:3] == ["twin", "general", 1]
    noise = [
        {"noise_scale": s, "right": r}
        for s, r in [(0.1, True), (0.1, True), (0.5, True), (1.0, False), (1.0, True)]
    ]
    assert ev.right_up_to(noise) == 0.5
    assert ev.right_up_to([{"noise_scale": 1.0, "right": False}]) is None
    cell = twin_cell()
    got = cell.registration_inputs()
    np.testing.assert_array_equal(got["belt2scanner"], cell.belt2scanner())
    np.testing.assert_array_equal(got["viewpoint"], cell.viewpoints_in_scanner)
    assert got["noise_mm"] == cell.depth_noise_mm


def test_largest_plane_share_counts_the_points_of_one_face():
    from iiir.parts.library import load_part
    from iiir.registration import Model

    # 700 points on a face (z = 500), 300 on a wall standing 10 mm clear of it, 0.5 mm noise:
    # the face's points lie within 3 noise stds of its plane with probability 0.9973
    rng = np.random.default_rng(3)
    face = np.c_[rng.uniform(0, 80, (700, 2)), np.full(700, 500.0)]
    wall = np.c_[np.full(300, 90.0), rng.uniform(0, 80, 300), rng.uniform(510, 540, 300)]
    pts = np.vstack([face, wall])
    pts[:, 2] += rng.normal(0, 0.5, len(pts))
    share = ev.largest_plane_share(pts, Model.from_part(load_part("box")))
    # binomial std of 700 x 0.9973 points: 1.4 points; the noise estimate is the scan's own
    assert abs(share - 0.7 * 0.9973) < 0.01


def test_the_noise_study_sits_beside_the_twins_row():
    rows = [
        {"method": "reference", "model": m, "noise_scale": s, "right": r, "plane_share": p}
        for m, s, r, p in [
            ("box", 0.1, True, 1.0),
            ("plate", 0.1, False, 0.7),
            ("box", 1.0, False, 0.9),
            ("plate", 1.0, False, 0.6),
        ]
    ]
    header, table = ev.noise_table(rows)
    assert header[:4] == ["method", "noise scale", "n", "right"]
    assert table == [["reference", 0.1, 2, 0.5, 0.85], ["reference", 1.0, 2, 0.0, 0.75]]
    summary = [
        {"source": src, "method": m, "n": 4, "success": 0.5, "ok_and_right": 0.5, "wrong_ok": 0}
        | {"wrong_ok_at_part_pose": 0}
        for src in ("twin", "depth camera", "bunny (real)", "wrong model")
        for m in ("reference", "paper", "general", "prior")
    ]
    study = [
        {"method": m, "model": "plate", "source": "twin", "target_mm": 1.0}
        for m in ("reference", "prior")
    ]
    rec = ev.registration_records(summary, study, rows)
    assert rec[0].quantity.startswith("twin: right pose")
    assert rec[1].quantity == "twin: right pose, the scanner's noise scaled down"
    assert rec[1].kind == "measured" and rec[1].reproduced == 0.5
    assert "x0.1: 0.50, x1: 0.00" in rec[1].note and "at no scale tried" in rec[1].note
    assert "median 0.80" in rec[1].note
    assert len(ev.registration_records(summary, study)) == len(rec) - 1
