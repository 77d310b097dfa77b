"""Executed motion: how the robot's real joints depart from the planned ones, and what that
does to the camera.

The planned joint trajectory is what IK returns for the planned camera poses;
the executed one passes through the robot's error sources: a servo that lags
its command (a first-order response with time constant ``tau_s``), joint
encoders that quantise angles to ``counts_per_rev``, and kinematic errors
(joint zero offsets and link-length errors) by which the real arm differs
from its model. The camera's actual pose is the forward kinematics of the
executed joints on the real arm.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import lfilter


def servo_response(q_cmd: np.ndarray, dt: float, tau_s: float) -> np.ndarray:
    """Joints that follow their command through a first-order lag (time constant tau_s).

    Discretised exactly for a command held over each step:
    q[k] = a q[k-1] + (1 - a) q_cmd[k-1], a = exp(-dt / tau), starting at rest
    on the first command.
    """
    q_cmd = np.asarray(q_cmd, dtype=float)
    if tau_s <= 0:
        return q_cmd.copy()
    a = np.exp(-dt / tau_s)
    # y[k] - a y[k-1] = (1 - a) x[k-1], with y[0] = x[0]
    y = lfilter([0.0, 1.0 - a], [1.0, -a], q_cmd - q_cmd[0], axis=0)
    return y + q_cmd[0]


def quantise(q: np.ndarray, counts_per_rev: float | None) -> np.ndarray:
    """Joint angles as encoders with ``counts_per_rev`` counts per joint revolution read them."""
    if not counts_per_rev:
        return np.asarray(q, dtype=float).copy()
    step = 2 * np.pi / counts_per_rev
    return np.round(np.asarray(q, dtype=float) / step) * step


# --------------------------------------------------------------------------- error sources


@dataclass(frozen=True)
class ErrorModel:
    """The error sources of one simulated inspection, each named and switchable.

    Attributes (the defaults are the twin's, chosen as ``ERROR_SOURCES`` documents)
    -----------------------------------------------------------------------
    calibration : plan with scanner2robot fitted to a simulated Table-1
        calibration experiment (N = 100) instead of the true one
    registration : plan with the registered pose and the normal found in the
        scan instead of the true pose and normal
    belt_speed_bias : relative error of the belt's mean speed against the plan's V
    belt_speed_fluctuation : relative std of the belt's speed fluctuation (an
        Ornstein-Uhlenbeck process with correlation time ``belt_correlation_s``)
    belt_direction_deg : the belt's true direction turned from the plan's about Z
    latency_s : the controller's command delay
    servo_tau_s : the joints' first-order response time constant
    encoder_counts : encoder counts per joint revolution (None: exact)
    timing_jitter_s : std of the image time stamps' error
    joint_offset_deg : std of the real arm's joint zero offsets (fixed per run)

    Where the magnitudes come from. Derived: the calibration (a simulated
    N = 100 experiment with Table 1's scanner noise) and the registration
    (the twin scan with the same noise). Physical reasoning: belt tracking
    within 0.2 deg; a 0.2 % mean speed error of the drive; a 17.3 ms command
    latency and an 8 ms servo time constant (a position-controlled industrial
    arm); 20-bit encoders per joint revolution; 1 ms image time stamps; 0.01
    deg joint zero offsets (an uncalibrated arm's). Fitted: the belt's speed
    fluctuation, 1.75 % with a 0.5 s correlation time, chosen so that the
    paper's method on the twin reproduces Table 2's mean relative speed of
    0.3358 mm/s (notebook 05); nothing else is fitted.
    """

    calibration: bool = True
    registration: bool = True
    belt_speed_bias: float = 0.002
    belt_speed_fluctuation: float = 0.0175
    belt_correlation_s: float = 0.5
    belt_direction_deg: float = 0.2
    latency_s: float = 0.0173
    servo_tau_s: float = 0.008
    encoder_counts: float | None = 2**20
    timing_jitter_s: float = 0.001
    joint_offset_deg: float = 0.01

    @classmethod
    def none(cls) -> ErrorModel:
        """Every error source off: the camera follows the part exactly."""
        return cls(False, False, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, None, 0.0, 0.0)

    def only(self, name: str) -> ErrorModel:
        """This model's value of one source, every other source off."""
        if name not in ERROR_SOURCES:
            raise ValueError(
                f"unknown error source {name!r}; choose one of {', '.join(ERROR_SOURCES)}"
            )
        keep = ERROR_SOURCES[name]
        off = ErrorModel.none()
        return replace(off, **{k: getattr(self, k) for k in keep})


#: The error sources and the fields that make each, with where its magnitude comes from.
ERROR_SOURCES: dict[str, tuple[str, ...]] = {
    "calibration": ("calibration",),  # derived: a simulated Table-1 calibration
    "registration": ("registration",),  # derived: the twin scan and the registration
    "belt_speed": ("belt_speed_bias", "belt_speed_fluctuation", "belt_correlation_s"),  # fitted
    "belt_direction": ("belt_direction_deg",),  # physical: a belt tracking to 0.2 deg
    "latency_and_servo": ("latency_s", "servo_tau_s"),  # physical: 17.3 ms, 8 ms
    "encoders": ("encoder_counts",),  # physical: 20-bit per joint revolution
    "timing_jitter": ("timing_jitter_s",),  # physical: 1 ms time stamps
    "joint_offsets": ("joint_offset_deg",),  # physical: 0.01 deg zero offsets
}


def belt_displacement(
    times_s: np.ndarray, speed_mm_s: float, errors: ErrorModel, rng: np.random.Generator
) -> np.ndarray:
    """Distance (mm) the belt has carried the part at each time (increasing times from 0).

    The speed is V (1 + bias + f(t)), f an Ornstein-Uhlenbeck process of std
    ``belt_speed_fluctuation`` and correlation time ``belt_correlation_s``,
    integrated on a 5 ms grid.
    """
    t = np.asarray(times_s, dtype=float)
    grid = np.arange(0.0, max(float(t.max()), 0.0) + 0.01, 0.005)
    f = np.zeros(len(grid))
    sigma, tau = errors.belt_speed_fluctuation, errors.belt_correlation_s
    if sigma > 0:
        a = np.exp(-0.005 / tau)  # the exact AR(1) form of the process on the grid
        kick = rng.normal(0.0, sigma * np.sqrt(1 - a**2), len(grid))
        kick[0] = rng.normal(0.0, sigma)  # start in the stationary state
        f = lfilter([1.0], [1.0, -a], kick)
    v = speed_mm_s * (1.0 + errors.belt_speed_bias + f)
    s = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * 0.005)])
    return np.interp(t, grid, s)
