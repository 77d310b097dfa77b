"""The twin's cell as a method is told it, and a scanner twin laid out as a cell says."""

from __future__ import annotations

from iiir.inspect.cell import Cell, rigid_near
from iiir.twin.scanner import ScannerModel


def twin_cell() -> Cell:
    """The twin's cell as commissioning measured it (the bundled
    :data:`iiir.twin.commission.COMMISSIONED_CELL`): scanner2robot from the probe touches,
    the belt from its marker, the scanner's noise from a flat plate, the camera's lens and
    its place on the flange from a target, the delays from a commanded motion; each value
    with its provenance. Never the twin's truth (:func:`iiir.twin.commission.truth_cell`)."""
    from iiir.twin.commission import commissioned_cell

    return commissioned_cell()


def scanner_for(cell: Cell) -> ScannerModel:
    """The stereo scanner twin mounted as this cell says (for ``iiir scan --cell``): the
    cell's scanner2robot made rigid, the cell's belt."""
    if cell.belt is None:
        raise ValueError("the cell has no belt: the scanner twin scans parts on a belt")
    b2r = cell.belt.belt2robot(0.0)
    return ScannerModel(scanner2robot=rigid_near(cell.scanner2robot, b2r[:3, 3]), belt2robot=b2r)
