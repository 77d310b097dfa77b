"""The inspection method knows only what a real cell knows, and holds no part of the twin.

The method (:class:`iiir.inspect.run.Inspector`) is handed frozen messages (the knowledge,
then one tick at a time) and answers with commands; after a whole run it must reach no
object of ``iiir.twin`` through its attributes. ``lint-imports`` (tests/test_architecture.py)
keeps the method packages from importing the twin at all.
"""

import dataclasses

import numpy as np
import pytest
from twin_refs import twin_references

from iiir.inspect.messages import JointCommand, SetRoi, Start
from iiir.inspect.run import Inspector, drive, inspect_part
from iiir.parts.library import load_part
from iiir.twin.inspection import InspectionTwin


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_an_inspector_holds_messages_only(method):
    twin = InspectionTwin(load_part("plate"), seed=5)
    inspector = Inspector(twin.knowledge(), method, max_images=3)
    run = drive(inspector, twin.link())
    assert run.ok and len(run.areas_mm2) == 3
    assert twin_references(inspector) == []
    assert twin_references(twin.knowledge()) == []


def test_the_inspector_starts_the_cell_with_commands():
    twin = InspectionTwin(load_part("plate"), seed=5)
    commands = Inspector(twin.knowledge(), "improved", max_images=2).begin()
    assert [type(c) for c in commands] == [Start, JointCommand, SetRoi]
    start = commands[0]
    assert start.joints.shape == (len(start.times_s), 6) and len(start.inspection_times_s) == 2
    assert np.all(np.diff(start.times_s) > 0)


def test_the_knowledge_holds_no_truth():
    twin = InspectionTwin(load_part("plate"), seed=1)
    k = twin.knowledge()
    assert not k.oracle
    names = {f.name for f in dataclasses.fields(k)}
    assert names.isdisjoint({"errors", "model2scanner", "truth", "camera", "scanner"})


def test_a_cell_that_names_no_robot_is_refused_not_given_the_twins():
    twin = InspectionTwin(load_part("plate"), seed=1)
    k = twin.knowledge()
    k = dataclasses.replace(k, cell=dataclasses.replace(k.cell, robot=None))
    with pytest.raises(ValueError, match="no robot"):
        inspect_part(k, twin.link(), "improved", max_images=2)
