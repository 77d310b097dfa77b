"""The twin's own cell description, and a scanner twin laid out as a cell says."""

from __future__ import annotations

import numpy as np

from iiir.config import DATASETS_DIR
from iiir.inspect.calibration import calibrate, read_pairs
from iiir.inspect.cell import Belt, Cell, rigid_near
from iiir.twin import scene
from iiir.twin.scanner import ScannerModel


def twin_cell() -> Cell:
    """The twin cell as a real one would describe itself: scanner2robot is the result of
    the bundled calibration run (``datasets/calibration``, the noise-weighted fit), not the
    twin's true mounting; the belt is where the twin's belt is built (a cell's belt is laid
    out in robot coordinates); the scanner's noise model and cameras are its data sheet's."""
    p, q = read_pairs(DATASETS_DIR / "calibration" / "pairs_n100_seed0.csv")
    cal = calibrate(p, q, "weighted", n_boot=0, folds=0)
    scanner = ScannerModel()
    # where parts lie: 50 mm above the belt, straight below the scanner
    depth = scene.SCANNER_ORIGIN_IN_ROBOT[2] - scene.BELT_HEIGHT_MM - 50.0
    return Cell(
        scanner2robot=cal.scanner2robot,
        belt=Belt(
            scene.BELT_ORIGIN_IN_ROBOT.copy(),
            np.array([0.0, 0.0, 1.0]),
            scene.BELT_DIRECTION / np.linalg.norm(scene.BELT_DIRECTION),
            scene.BELT_SPEED_MM_S,
        ),
        noise_mm=scanner.noise_at(np.array([depth]))[0],
        viewpoints_in_scanner=scanner.camera_centres(),
        robot="abb_irb2400",
        working_range_x_mm=scene.WORKING_RANGE_X_MM,
        name="iiir twin (scanner2robot: the bundled calibration run, weighted fit)",
    )


def scanner_for(cell: Cell) -> ScannerModel:
    """The stereo scanner twin mounted as this cell says (for ``iiir scan --cell``): the
    cell's scanner2robot made rigid, the cell's belt."""
    if cell.belt is None:
        raise ValueError("the cell has no belt: the scanner twin scans parts on a belt")
    b2r = cell.belt.belt2robot(0.0)
    return ScannerModel(scanner2robot=rigid_near(cell.scanner2robot, b2r[:3, 3]), belt2robot=b2r)
