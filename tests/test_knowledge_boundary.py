"""The knowledge boundary: an inspection method knows only what a real cell knows.

Two checks. Poisoning: after the twin is built, every truth field a method
could reach (the scan's true pose, the error model, the camera's true lens,
the scanner's true mounting, the twin's scene constants) is set to NaN or to
something wrong; the method's outputs must stay byte for byte the same.
Imports: the methods' modules import no part of the twin.
"""

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import iiir
from iiir.inspect.run import inspect_part
from iiir.io import dumps_json
from iiir.parts.library import load_part
from iiir.twin import scene
from iiir.twin.camera import CameraModel
from iiir.twin.inspection import InspectionTwin
from iiir.twin.motion import ErrorModel

PACKAGE = Path(iiir.__file__).parent
#: The twin's own modules: no method may import them.
TWIN = {"scene", "scanner", "camera", "execution", "motion", "depthcam", "evaluation"}
#: The modules a method runs: the knowledge, the servo, the image analysis, the registration,
#: the targeting, the windows, the cell description.
METHOD_MODULES = [
    "knowledge.py",
    "servo.py",
    "inspection.py",
    "targeting.py",
    "timing.py",
    "cell.py",
    *(f"registration/{p.name}" for p in (PACKAGE / "registration").glob("*.py")),
]


def _poison(twin: InspectionTwin, monkeypatch) -> None:
    nan4 = np.full((4, 4), np.nan)
    twin.scan = dataclasses.replace(twin.scan, model2scanner=nan4, model2belt=nan4, placement={})
    fields = {f.name: f for f in dataclasses.fields(ErrorModel)}
    twin.errors = ErrorModel(
        **{
            n: (getattr(twin.errors, n) if isinstance(getattr(twin.errors, n), bool) else np.nan)
            for n in fields
        }
    )
    twin.camera = dataclasses.replace(
        twin.camera, focal_error=np.nan, psf_sigma_px=np.nan, exposure_s=np.nan
    )
    twin.scanner = dataclasses.replace(twin.scanner, scanner2robot=nan4, belt2robot=nan4)
    for name in ("TRUE_SCANNER2ROBOT", "SCANNER_ORIGIN_IN_ROBOT", "BELT_ORIGIN_IN_ROBOT"):
        monkeypatch.setattr(scene, name, np.full_like(getattr(scene, name), np.nan))
    monkeypatch.setattr(scene, "BELT_SPEED_MM_S", 1.0e6)
    monkeypatch.setattr(scene, "WORKING_RANGE_X_MM", (np.nan, np.nan))


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_poisoned_truth_changes_nothing(method, monkeypatch):
    plate = load_part("plate")
    clean = InspectionTwin(plate, seed=5, camera=CameraModel(standoff_mm=250.0, focal_error=2e-3))
    a = inspect_part(clean.knowledge(), clean.link(), method, max_images=4)
    twin = InspectionTwin(plate, seed=5, camera=CameraModel(standoff_mm=250.0, focal_error=2e-3))
    _poison(twin, monkeypatch)
    b = inspect_part(twin.knowledge(), twin.link(), method, max_images=4)
    assert a.ok and b.ok
    assert dumps_json(a.summary) == dumps_json(b.summary)
    np.testing.assert_array_equal(a.areas_mm2, b.areas_mm2)


def test_the_knowledge_holds_no_truth():
    twin = InspectionTwin(load_part("plate"), seed=1)
    k = twin.knowledge()
    assert not k.oracle
    names = {f.name for f in dataclasses.fields(k)}
    assert names.isdisjoint({"errors", "model2scanner", "truth", "camera", "scanner"})
    # the calibrated focal length is not the true one
    assert k.intrinsics.focal_px != twin.camera.focal_px


def test_a_cell_that_names_no_robot_is_refused_not_given_the_twins():
    twin = InspectionTwin(load_part("plate"), seed=1)
    k = twin.knowledge()
    k = dataclasses.replace(k, cell=dataclasses.replace(k.cell, robot=None))
    with pytest.raises(ValueError, match="no robot"):
        inspect_part(k, twin.link(), "improved", max_images=2)


@pytest.mark.parametrize("module", METHOD_MODULES)
def test_method_modules_import_no_twin(module):
    tree = ast.parse((PACKAGE / module).read_text())
    imported = set()
    for node in tree.body:  # module-level imports only (function-level ones are checked above)
        if isinstance(node, ast.ImportFrom) and node.module:
            imported |= {node.module.split(".")[-1]} | {a.name for a in node.names}
        elif isinstance(node, ast.Import):
            imported |= {a.name.split(".")[-1] for a in node.names}
    assert not imported & TWIN, f"{module} imports {sorted(imported & TWIN)}"
