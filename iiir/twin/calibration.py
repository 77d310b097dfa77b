"""The calibration experiment of Section 2 on the twin, and its Monte Carlo studies.

The robot moves its end effector to N positions over the scanner's inspection
range; the twin knows the true mounting and draws the scanner's and the robot's
noise. The fits themselves are :mod:`iiir.inspect.calibration`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from iiir.frames import (
    apply_transform,
    check_points,
    nearest_rotation,
    rotation_angle,
)
from iiir.inspect.calibration import (
    METHODS,
    cramer_rao_covariance,
    error_summary,
    get_fit,
    inspection_grid,
    point_error_from_covariance,
    residual_statistics,
    residuals,
    transformation_error,
)
from iiir.twin import scene
from iiir.twin.scene import TABLE1_NOISE_MM

#: End-effector positioning noise of the robot (mm per axis): the IRB 2400's
#: ISO 9283 pose repeatability is 0.06 mm, taken as two standard deviations.
ROBOT_NOISE_MM = 0.03


#: The paper's layout of N = 100 points: a 5 x 5 x 4 grid over the inspection range.
PAPER_GRID = (5, 5, 4)


@dataclass(frozen=True)
class CalibrationTwin:
    """The simulated calibration experiment of Section 2.

    The robot moves its end effector to N positions spread over the scanner's
    inspection range; the true positions (commanded plus the robot's
    repeatability noise) are measured by the scanner with independent
    Gaussian noise per scanner axis. ``scanner2robot`` is the truth to recover.
    """

    scanner2robot: np.ndarray = field(default_factory=lambda: scene.TRUE_SCANNER2ROBOT.copy())
    noise_mm: np.ndarray = field(default_factory=lambda: TABLE1_NOISE_MM.copy())
    robot_noise_mm: float = ROBOT_NOISE_MM
    range_lo_in_scanner: np.ndarray = field(
        default_factory=lambda: scene.INSPECTION_RANGE_LO_IN_SCANNER.copy()
    )
    range_hi_in_scanner: np.ndarray = field(
        default_factory=lambda: scene.INSPECTION_RANGE_HI_IN_SCANNER.copy()
    )

    def positions_in_scanner(self, n: int, seed: int = 0, layout: str = "auto") -> np.ndarray:
        """N nominal calibration positions in S spread uniformly over the inspection range.

        ``layout`` is ``grid`` (the paper's 5 x 5 x 4 for N = 100), ``random``
        (a Latin hypercube, any N), or ``auto`` (grid for N = 100, else random).
        """
        from scipy.stats import qmc

        lo, hi = self.range_lo_in_scanner, self.range_hi_in_scanner
        if layout == "auto":
            layout = "grid" if n == int(np.prod(PAPER_GRID)) else "random"
        if layout == "grid":
            if n != int(np.prod(PAPER_GRID)):
                raise ValueError(f"the grid layout has {int(np.prod(PAPER_GRID))} points, not {n}")
            axes = [np.linspace(lo[i], hi[i], PAPER_GRID[i]) for i in range(3)]
            return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        if layout == "random":
            unit = qmc.LatinHypercube(d=3, rng=np.random.default_rng(seed)).random(n)
            return qmc.scale(unit, lo, hi)
        raise ValueError(f"unknown layout {layout!r}; choose grid, random or auto")

    def measure(
        self, q_true_in_scanner: np.ndarray, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Simulate one experiment: (p_in_robot, q_in_scanner) for true positions in S."""
        rng = np.random.default_rng(seed)
        q_nominal = check_points(q_true_in_scanner, "positions")
        # The robot reports the commanded position; its repeatability error
        # moves the real end effector, which is what the scanner sees.
        commanded = apply_transform(self.scanner2robot, q_nominal)
        repeatability = rng.normal(0.0, self.robot_noise_mm, commanded.shape)
        scanner_noise = rng.normal(0.0, 1.0, q_nominal.shape) * self.noise_mm
        q_in_scanner = q_nominal + repeatability @ self.scanner2robot[:3, :3] + scanner_noise
        return commanded, q_in_scanner

    def simulate(
        self, n: int = 100, seed: int = 0, layout: str = "auto"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_in_robot, q_in_scanner, q_true_in_scanner) for N positions."""
        q_true = self.positions_in_scanner(n, seed, layout)
        p, q = self.measure(q_true, seed + 1)
        return p, q, q_true

    def noise_covariance_in_scanner(self) -> np.ndarray:
        """Total per-axis noise std (mm, in S) that the measured pairs carry."""
        return np.sqrt(self.noise_mm**2 + self.robot_noise_mm**2)

    def grid(self, n_per_axis: int = 9) -> np.ndarray:
        """Dense grid over the inspection range (S), for transformation errors."""
        return inspection_grid(self.range_lo_in_scanner, self.range_hi_in_scanner, n_per_axis)

    def error_of(self, scanner2robot: np.ndarray, n_per_axis: int = 9) -> dict[str, float]:
        """Transformation error of an estimate against the truth over the grid (mm)."""
        e = transformation_error(scanner2robot, self.scanner2robot, self.grid(n_per_axis))
        return error_summary(e)

    def rotation_error_deg(self, scanner2robot: np.ndarray) -> float:
        """Angle between the fitted (nearest) rotation and the true one (deg)."""
        R = nearest_rotation(scanner2robot[:3, :3])[0]
        return float(np.degrees(rotation_angle(R, self.scanner2robot[:3, :3])))


def error_study(
    twin: CalibrationTwin,
    n: int,
    trials: int,
    methods: Sequence[str] = METHODS,
    seed: int = 0,
    layout: str = "random",
) -> dict[str, np.ndarray]:
    """Monte Carlo: RMS transformation error over the inspection grid, per method and trial.

    Every trial draws fresh positions and noise; every method fits the same
    draw. Also returns ``"crb"``, the Cramer-Rao RMS error of each draw's
    geometry (what no unbiased method can beat on average).
    """
    from iiir.parallel import map_tasks

    methods = tuple(methods)
    tasks = [(twin, n, seed + 2 * k, methods, layout) for k in range(trials)]
    per_trial = map_tasks(_error_trial, tasks, desc="calibration trials")  # one task a trial
    keys = (*methods, "crb")
    return {key: np.array([t[i] for t in per_trial]) for i, key in enumerate(keys)}


def _error_trial(twin: CalibrationTwin, n: int, seed: int, methods, layout: str) -> list[float]:
    """One trial of :func:`error_study`: each method's RMS error, then the Cramer-Rao one."""
    grid = twin.grid(7)
    p, q, q_true = twin.simulate(n, seed=seed, layout=layout)
    out = []
    for m in methods:
        e = transformation_error(get_fit(m)(p, q), twin.scanner2robot, grid)
        out.append(float(np.sqrt(np.mean(e**2))))
    crb = cramer_rao_covariance(q_true, twin.scanner2robot, twin.noise_covariance_in_scanner())
    e = point_error_from_covariance(crb, twin.scanner2robot, grid)
    out.append(float(np.sqrt(np.mean(e**2))))
    return out


def residual_statistics_spread(
    twin: CalibrationTwin, n: int = 100, trials: int = 500, method: str = "lsa", seed: int = 0
) -> dict[str, dict[str, np.ndarray]]:
    """Table 1's statistics over many simulated experiments: how much they vary by chance."""
    from iiir.parallel import map_tasks

    tasks = [(twin, n, seed + 2 * k, method) for k in range(trials)]
    draws = map_tasks(_residual_trial, tasks, desc="Table 1 draws")  # one task a trial
    keys = ("x", "y", "z", "euclidean")
    return {key: {s: np.array([d[key][s] for d in draws]) for s in ("mean", "std")} for key in keys}


def _residual_trial(twin: CalibrationTwin, n: int, seed: int, method: str) -> dict:
    """One simulated experiment of :func:`residual_statistics_spread`."""
    p, q, _ = twin.simulate(n, seed=seed)
    return residual_statistics(residuals(p, q, get_fit(method)(p, q)))
