"""End-to-end tests of ``iiir calibrate`` and ``iiir simulate-calibration``."""

import json
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import run

from iiir.cli import main
from iiir.inspect import calibration as cal
from iiir.twin import calibration as calib_twin

HEADER = ",".join(cal.PAIR_COLUMNS)


@pytest.fixture(scope="module")
def pairs_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "pairs.csv"
    assert main(["simulate-calibration", "--n", "60", "--seed", "4", "--out", str(path)]) == 0
    return path


@pytest.mark.parametrize("method", cal.METHODS)
def test_calibrate_writes_the_documented_json(pairs_csv, tmp_path, capsys, method):
    capsys.readouterr()
    out = tmp_path / "cal.json"
    code = main(
        ["calibrate", str(pairs_csv), "--method", method, "--bootstrap", "10", "--out", str(out)]
    )
    assert code == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert printed == written
    assert written["method"] == method and written["n"] == 60
    T = np.array(written["scanner2robot"])
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T, calib_twin.CalibrationTwin().scanner2robot, atol=5.0)
    for axis in ("x", "y", "z", "euclidean"):
        assert set(written["residuals_mm"][axis]) == {"mean", "std"}
    assert np.array(written["uncertainty"]["covariance"]).shape == (6, 6)
    assert written["cross_validation"]["folds"] == 10


def test_weighted_with_given_noise(pairs_csv, capsys):
    capsys.readouterr()
    assert (
        main(
            [
                "calibrate",
                str(pairs_csv),
                "--method",
                "weighted",
                "--noise",
                "1,0.85,1.96",
                "--bootstrap",
                "0",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert result["noise_mm"] == {"sx_sy_sz": [1.0, 0.85, 1.96], "estimated": False}
    assert result["uncertainty"]["source"] == "analytic"


def _write(tmp_path, text):
    path = tmp_path / "pairs.csv"
    path.write_text(text)
    return path


def _rows(n=10, seed=0):
    q = np.random.default_rng(seed).uniform(-100, 100, (n, 3))
    return "\n".join(",".join(f"{v:.4f}" for v in np.r_[row + 1.0, row]) for row in q)


@pytest.mark.parametrize(
    "content, args, message",
    [
        (None, [], "not found"),
        ("robot_x,robot_y,robot_zz,scanner_x,scanner_y,scanner_z\n" + _rows(), [], "robot_z"),
        (HEADER + "\n1,2,3,4,5,abc\n" + _rows(), [], "not a number"),
        (HEADER + "\n1,2,3,4,5,nan\n" + _rows(), [], "nan"),
        (HEADER + "\n1,2,3,4,5,inf\n" + _rows(), [], "inf"),
        (HEADER + "\n" + _rows(3), [], "at least 4"),
        (
            HEADER
            + "\n"
            + "\n".join(f"{i},{2 * i},7,{i},{2 * i},7" for i in range(3))
            + "\n0,1,7,0,1,7\n5,1,7,5,1,7",
            [],
            "coplanar",
        ),
        (
            HEADER + "\n" + "\n".join(f"{i},{i},{i},{i},{i},{i}" for i in range(6)),
            ["--method", "rigid"],
            "collinear",
        ),
        (HEADER + "\n" + _rows(), ["--method", "weighted", "--noise", "1,2"], "noise"),
        (HEADER + "\n" + _rows(), ["--noise", "1,2,3"], "weighted only"),
        (HEADER + "\n" + _rows(), ["--method", "best"], "invalid choice"),
        ("", [], "empty"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_file(tmp_path, capsys, content, args, message):
    path = tmp_path / "missing.csv" if content is None else _write(tmp_path, content)
    out = tmp_path / "out.json"
    assert run(["calibrate", str(path), "--out", str(out), "--bootstrap", "0", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert "Traceback" not in err
    assert not out.exists()
    assert not list(tmp_path.glob(".out*")), "a temporary file was left behind"


def test_console_script_runs_without_traceback(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(HEADER + "\n1,2,3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "iiir.cli", "calibrate", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("iiir calibrate: error:") and "Traceback" not in proc.stderr
    help_text = subprocess.run(
        [sys.executable, "-m", "iiir.cli", "calibrate", "--help"], capture_output=True, text=True
    )
    assert help_text.returncode == 0 and "--method" in help_text.stdout
