"""Commissioning Kwon et al.'s pick cell against its twin's truth: the arm's move model, the
belt's height, the camera's clock; the improved pipeline told the measured cell."""

import json

import numpy as np
import pytest

from iiir.pick import commission as pc
from iiir.pick.messages import PickCell
from iiir.twin import pickcell as tp


@pytest.fixture(scope="module")
def data():
    return tp.pick_commissioning_data(4)


def test_each_joints_limits_are_measured_from_timed_moves(data):
    sf, af, prov = pc.fit_move_factors(data.moves, "yamaha_yk250x")
    std = np.asarray(prov.std)
    err = np.abs(np.r_[sf, af] - np.r_[tp.TRUE_SPEED_FACTORS, tp.TRUE_ACCELERATION_FACTORS])
    assert np.all(err < 4 * std) and np.all(std < 0.05), (err, std)


def test_the_belts_height_and_the_cameras_clock_are_measured(data):
    z, pz = pc.belt_height(data.belt_touches_z_mm)
    assert abs(z - tp.BELT_Z) < 4 * pz.std and abs(z - tp.DESIGN_BELT_Z) > 0.3
    off, po = pc.clock_offset(data.strobe_pc_s, data.strobe_stamps_s)
    assert abs(off - tp.CAMERA_CLOCK_OFFSET_S) < 4 * po.std


def test_too_few_timed_moves_are_refused(data):
    with pytest.raises(ValueError, match="at least 8"):
        pc.fit_move_factors(data.moves[:5], "yamaha_yk250x")


def test_the_improved_pick_told_the_measured_cell_lands_where_told_the_truth():
    """The arm's quill really is slower than its catalogue: told the drawing's values, the
    improved pipeline arrives late and the cup lands behind the part by the belt's travel
    meanwhile (x, along the belt); told the measured cell, where it lands told the truth."""

    def x_mean(cell):
        rows, s = tp.run_pick(30.0, 8, "improved", seed=3, cell=cell)
        assert s["picked"] == 8 and s["xy_error_mm"]["mean"] < 0.5
        return np.mean([r["x_error_mm"] for r in rows])

    measured, truth = x_mean(None), x_mean(tp.truth_pick_cell())
    drawing = x_mean(tp.PickTwin(30.0, 0).cell())
    assert abs(measured - truth) < 0.05
    assert drawing < truth - 0.15  # about 30 mm/s times the quill's ~10 ms of lateness


def test_the_bundled_pick_cell_regenerates_and_round_trips(tmp_path):
    fresh = tp.commission_pick_twin(0)
    bundled = json.loads(tp.COMMISSIONED_PICK_CELL.read_text())
    for k in ("speed_factors", "acceleration_factors"):
        np.testing.assert_allclose(fresh.to_dict()[k], bundled[k], rtol=1e-6)
    assert fresh.belt_z_mm == pytest.approx(bundled["belt_z_mm"], abs=1e-9)
    back = PickCell.load(fresh.save(tmp_path / "pick.json"))
    assert back.to_dict() == fresh.to_dict()
    assert fresh.provenance["belt_z_mm"].kind == "measured"


def test_the_pick_cell_is_commissioned_and_used_from_the_command_line(tmp_path, capsys):
    from iiir.cli import main

    cell = tmp_path / "pick.json"
    assert main(["commission", "--twin", "pick", "--seed", "1", "--out", str(cell)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["provenance"]["camera_clock_offset_s"]["kind"] == "measured"
    argv = ["pick", "--trials", "2", "--method", "improved", "--cell", str(cell)]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["picked"] == 2
    (tmp_path / "bad.json").write_text('{"robot": "yamaha_yk250x"}')
    assert main(["pick", "--trials", "1", "--cell", str(tmp_path / "bad.json")]) == 2
    assert "missing field" in capsys.readouterr().err
