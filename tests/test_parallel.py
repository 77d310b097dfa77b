"""Studies on Dask give the serial run's numbers, in the same order."""

import json
import math

import numpy as np
import pytest
from dask.distributed import LocalCluster

from iiir import parallel
from iiir.parts.library import load_part
from iiir.studies import inspection as inspection_study
from iiir.studies import normal as normal_study
from iiir.studies import registration as evaluation


def _same(a, b):
    """Equal rows, timings aside (they are measurements of the machine, not results)."""
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            if k == "seconds":
                continue
            x, y = ra[k], rb[k]
            if isinstance(x, float) and math.isnan(x):
                assert isinstance(y, float) and math.isnan(y), k
            elif isinstance(x, np.ndarray):
                np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, err_msg=k)
            elif isinstance(x, float):
                assert x == pytest.approx(y, rel=1e-9, abs=1e-9), k
            else:
                assert x == y, k


@pytest.fixture(scope="module")
def cluster():
    """A two-worker cluster on 127.0.0.1, reached by address as a remote one would be."""
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        host="127.0.0.1",
        dashboard_address=None,
        processes=True,
    ) as c:
        yield c
    parallel.close()


def test_the_scheduler_is_named_clearly(monkeypatch):
    monkeypatch.setenv("IIIR_SCHEDULER", "somewhere")
    with pytest.raises(ValueError, match="IIIR_SCHEDULER must be"):
        parallel.scheduler()
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    assert parallel.map_tasks(divmod, [(7, 2), (9, 4)]) == [(3, 1), (2, 1)]


def test_registration_study_on_a_cluster_equals_the_serial_run(cluster, monkeypatch):
    scans = [
        *evaluation.twin_scans(["plate"], [0]),
        *evaluation.depth_scans(["bracket"], [1]),
        *evaluation.wrong_model_scans([("bracket", "housing")], [0]),
    ]
    methods = ("reference", "general", "prior")
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    serial = evaluation.run_study(scans, methods)
    monkeypatch.setenv("IIIR_SCHEDULER", cluster.scheduler_address)
    parallel.close()
    from distributed import get_task_stream

    with get_task_stream(client=parallel.client()) as stream:
        spread = evaluation.run_study(scans, methods)
    assert [r["scan"] for r in spread] == [r["scan"] for r in serial]
    _same(serial, spread)
    # both workers ran some of the scans' tasks
    workers = {t["worker"] for t in stream.data if "_study_task" in str(t.get("key"))}
    assert len(workers) == 2, workers


def test_inspection_runs_on_a_cluster_equal_the_serial_runs(cluster, monkeypatch):
    plate = load_part("plate")
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    serial = inspection_study.inspection_runs(plate, [0, 1], ("paper", "improved"), max_images=4)
    monkeypatch.setenv("IIIR_SCHEDULER", cluster.scheduler_address)
    parallel.close()
    spread = inspection_study.inspection_runs(plate, [0, 1], ("paper", "improved"), max_images=4)
    for m in ("paper", "improved"):
        for a, b in zip(serial[m], spread[m], strict=True):
            assert a.status == b.status == "ok"
            assert json.dumps(a.summary, sort_keys=True, default=str) == json.dumps(
                b.summary, sort_keys=True, default=str
            )
            np.testing.assert_array_equal(a.centers_mm, b.centers_mm)
            np.testing.assert_array_equal(a.areas_mm2, b.areas_mm2)


def test_calibration_and_normal_trials_on_a_cluster_equal_the_serial_ones(cluster, monkeypatch):
    from iiir.twin import calibration as calib_twin

    twin = calib_twin.CalibrationTwin()
    plate = load_part("plate")
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    serial = calib_twin.error_study(twin, 30, 6, seed=5)
    normals = normal_study.normal_trials(plate, [20.0], [0, 1])
    monkeypatch.setenv("IIIR_SCHEDULER", cluster.scheduler_address)
    parallel.close()
    spread = calib_twin.error_study(twin, 30, 6, seed=5)
    assert serial.keys() == spread.keys() and len(serial["lsa"]) == 6
    for k in serial:
        np.testing.assert_array_equal(serial[k], spread[k])
    _same(normals, normal_study.normal_trials(plate, [20.0], [0, 1]))


def test_signature_studies_on_a_cluster_equal_the_serial_ones(cluster, monkeypatch):
    from iiir.signatures import blobs as sig_blobs
    from iiir.studies import signatures as st

    images = st.load_mpeg7(classes=st.FAST_CLASSES[:6])
    blobs = {c: [sig_blobs.blob_from_image(img) for _, img in v] for c, v in images.items()}
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    serial = st.held_out_splits(images, splits=2, unknown=2), st.paper_roc(blobs, (75.0, 95.0))
    monkeypatch.setenv("IIIR_SCHEDULER", cluster.scheduler_address)
    parallel.close()
    spread = st.held_out_splits(images, splits=2, unknown=2), st.paper_roc(blobs, (75.0, 95.0))
    assert spread == serial and len(serial[0]) == 2
    assert set(serial[0][0]) == {"paper", "improved", "matchShapes"}
    assert list(serial[1]) == [75.0, 95.0] and "tolerance" in serial[1][95.0]


def test_the_main_job_shares_one_cluster_through_the_environment(monkeypatch):
    import os

    monkeypatch.delenv("IIIR_SCHEDULER", raising=False)
    with parallel.shared_cluster() as address:
        assert address.startswith("tcp://127.0.0.1:")
        assert os.environ["IIIR_SCHEDULER"] == address  # what the kernels inherit
        parallel.close()
        assert parallel.map_tasks(divmod, [(7, 2), (9, 4)], progress=False) == [(3, 1), (2, 1)]
        assert parallel.client().scheduler.address == address
        parallel.close()
    assert "IIIR_SCHEDULER" not in os.environ
    monkeypatch.setenv("IIIR_SCHEDULER", "serial")
    with parallel.shared_cluster() as where:
        assert where == "serial" and os.environ["IIIR_SCHEDULER"] == "serial"
