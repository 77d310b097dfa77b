"""TODO."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from iiir.registration.model import Model
from iiir.registration.scanstats import (
    ScanStats,
)
from iiir.registration.verify import (
    Scorer,
)


@dataclass(frozen=True)
class Problem:
    """What every method receives: the same cleaned scan, viewpoint, voxel and statistics."""

    model: Model
    scan: np.ndarray  # cleaned, in the scan frame
    viewpoint: np.ndarray  # (K, 3) the scanner's camera centre(s) in the scan frame
    voxel: float
    seed: int
    stats: ScanStats
    belt2scanner: np.ndarray | None = None
    noise_mm: float | None = None
    view_known: bool = True  # given, or the scan frame's origin: not estimated from surfaces
    tree: cKDTree | None = None  # over the scan, when built already (a scorer checks it is)

    def scorer(self, max_points: int = 3000) -> Scorer:
        return Scorer(
            self.model,
            self.scan,
            self.viewpoint,
            self.stats,
            self.noise_mm,
            max_points=max_points,
            voxel=self.voxel,
            view_known=self.view_known,
            tree=self.tree,
        )


@dataclass(frozen=True)
class Proposal:
    """A method's hypotheses to be settled and graded, and its own answer if it has one."""

    hypotheses: list[np.ndarray]
    own: np.ndarray | None = None
    contenders: int = 3  # hypotheses refined finely however the screen ranks them
    extra: tuple[np.ndarray, ...] = ()  # the method's own poses: refined beside the contenders
    turns: bool = False  # also refine the answer's turned twin (a near-symmetric part's)
    viewpoint: np.ndarray | None = None  # the viewpoint the method settled on, if it chose one
    # with the viewpoint estimated: the other side's viewpoint and hypotheses, settled too when
    # they come close on the screen (see _solve)
    other_side: tuple[np.ndarray, list[np.ndarray]] | None = None
