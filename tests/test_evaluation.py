"""The labelled registration study: its rows and summary say what they claim."""

import numpy as np

from iiir import evaluation as ev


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
    from iiir.cell import Cell
    from iiir.parts import load_part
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
    cell = Cell.twin()
    got = cell.registration_inputs()
    np.testing.assert_array_equal(got["belt2scanner"], cell.belt2scanner())
    np.testing.assert_array_equal(got["viewpoint"], cell.viewpoints_in_scanner)
    assert got["noise_mm"] == cell.depth_noise_mm
