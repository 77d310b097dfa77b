"""Real data: the Stanford bunny's range scans registered to its mesh, against the reference."""

import numpy as np
import pytest

from iiir.datasets import load_bunny
from iiir.registration import Model, pose_errors, register


@pytest.mark.parametrize("scan", ["bun000", "bun045"])
def test_bunny_scan_registers_to_the_reference_alignment(scan):
    b = load_bunny(scan)
    model = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
    res = register(model, b.points_in_scanner, "fast", viewpoint=b.viewpoint_in_scanner)
    assert res.status == "ok", res.reason
    e = pose_errors(res.model2scanner, b.model2scanner, model)
    # the reference is itself an ICP alignment with ~0.1 mm median residual (see the notebook)
    assert e["rotation_deg"] < 0.2 and e["translation_mm"] < 0.3
    # the real scanner's noise is an order of magnitude below the twin's
    assert 0.05 < res.noise_mm < 0.5


def test_bunny_reference_convention():
    b = load_bunny("bun045")
    model = Model.from_mesh("bunny", b.mesh_vertices, b.mesh_triangles)
    p = (b.points_in_scanner - b.model2scanner[:3, 3]) @ b.model2scanner[:3, :3]
    assert np.median(model.distance(p)) < 0.3
    with pytest.raises(ValueError, match="unknown bunny scan"):
        load_bunny("bun999")
