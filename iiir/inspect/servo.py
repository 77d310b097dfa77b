"""The improved method's visual servo: it holds the mark still from the camera's own frames.

Every 60 Hz feedback frame (a region of interest around the mark) is measured
with the inspection's image analysis (the coverage-weighted centre); its
offset from where the mark was when the loop closed, in millimetres at the
plan's stand-off (the calibrated focal length gives the scale), moves the
camera's commanded position through the arm's Jacobian.

The loop's delay is not known to the method: it is identified at the start
of every inspection from the run's own data. A known excitation (a doublet of
the commanded camera position along the image's X, before the first
inspection image, across the belt so that the part's drift along the belt
stays off it) is followed in the frames; the response is fitted by a
first-order lag with dead time, ``x(t) = drift(t) - g * sum_k du_k s(t - t_k - L)``
with ``s`` the lag's response to a setpoint change that the controller runs to
linearly over one tick (:func:`step_response`), over a grid of (L, T), the drift a
quadratic in time (the belt moves the part meanwhile). With the loop known,
the servo separates the part's own motion from its corrections' effect (a
disturbance observer, the Smith predictor's idea) and sends the camera where
the part will be when the command takes effect.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from iiir.inspect.measure import measure_centre
from iiir.inspect.messages import Frame, Intrinsics

#: The share of the predicted offset each frame corrects, and the frames that give the
#: disturbance's velocity.
FEEDBACK_GAIN, VELOCITY_FRAMES = 0.8, 8
#: The identification's excitation: a doublet of this amplitude (mm), each half this long (s).
EXCITATION_MM, EXCITATION_HALF_S = 0.4, 0.15
#: The time the identification takes, from the excitation's start to the loop's closing (s).
IDENTIFICATION_S = 0.6
#: The region of interest of the feedback frames (px, square).
ROI_PX = 176


@dataclass(frozen=True)
class LoopDelay:
    """The identified loop: dead time L and lag T (s), the gain, and the fit's residual."""

    dead_time_s: float
    lag_s: float
    gain: float
    rms_mm: float
    frames: int

    @property
    def total_s(self) -> float:
        return self.dead_time_s + self.lag_s

    def to_dict(self) -> dict[str, float]:
        """The form of a run's ``summary.json`` (``loop_delay_identified_s``)."""
        return {
            "dead_time": self.dead_time_s,
            "lag": self.lag_s,
            "total": self.total_s,
            "fit_rms_mm": self.rms_mm,
            "gain": self.gain,
            "frames": self.frames,
        }

    @classmethod
    def from_dict(cls, d: dict) -> LoopDelay:
        return cls(d["dead_time"], d["lag"], d["gain"], d["fit_rms_mm"], int(d["frames"]))


def _primitive(tau: np.ndarray, lag_s: float, order: int) -> np.ndarray:
    """The first-order lag's unit step response (``order`` 0) and its first and second
    integrals over tau (1, 2); all zero before tau = 0."""
    tau = np.maximum(np.asarray(tau, dtype=float), 0.0)
    T = float(lag_s)
    if T <= 0:
        return (tau > 0).astype(float) if order == 0 else tau**order / (1 if order == 1 else 2)
    rise = -np.expm1(-tau / T)  # 1 - exp(-tau / T), exact near 0
    if order == 0:
        return np.where(tau > 0, rise, 0.0)
    if order == 1:
        return tau - T * rise
    return tau**2 / 2 - T * tau + T**2 * rise


def step_response(
    tau: np.ndarray, lag_s: float, interval_s: float = 0.0, exposure_s: float = 0.0
) -> np.ndarray:
    """s(tau): the first-order lag's response to a unit change of the setpoint, tau after
    the setpoint's time plus the dead time.

    With ``interval_s`` the controller runs its reference linearly between setpoints that
    far apart (it reaches the new setpoint at tau = 0, having left the old one at
    tau = -interval_s), and with ``exposure_s`` the response is averaged over an exposure
    centred on tau, as a camera frame sees it. Both are exact: finite differences of the
    step response's integrals.
    """
    # (shift, weight) of each primitive term: a divided difference per window, its lead
    # edge the later one (the interpolation ends at tau = 0; the exposure is centred)
    terms = [(0.0, 1.0)]
    for width, lead in ((interval_s, interval_s), (exposure_s, exposure_s / 2)):
        if width > 0:
            terms = [
                (s + d, w * sign / width)
                for s, w in terms
                for d, sign in ((lead, 1.0), (lead - width, -1.0))
            ]
    order = int(interval_s > 0) + int(exposure_s > 0)
    tau = np.asarray(tau, dtype=float)
    return sum(w * _primitive(tau + s, lag_s, order) for s, w in terms)


def identify_delay(
    command_times: np.ndarray,
    command_mm: np.ndarray,
    frame_times: np.ndarray,
    frame_mm: np.ndarray,
    dead_times: np.ndarray | None = None,
    lags: np.ndarray | None = None,
    interval_s: float = 0.0,
    exposure_s: float = 0.0,
) -> LoopDelay:
    """Fit a first-order lag with dead time to an excitation and its observed response.

    ``command_mm`` is the commanded camera displacement (along one image axis)
    at ``command_times``; ``frame_mm`` the mark's position along that axis in
    the frames taken at ``frame_times``. For every (L, T) of the grid the
    response's gain and a quadratic drift are fitted by linear least squares;
    the (L, T) with the least residual wins. The grid: L from 0 to 100 ms and T
    from 0 to 50 ms, in 1 ms steps, unless given. ``interval_s`` and ``exposure_s``
    as in :func:`step_response` (the controller's interpolation, the frames' exposure).
    """
    dead_times = np.arange(0.0, 0.1001, 0.001) if dead_times is None else dead_times
    lags = np.arange(0.0, 0.0501, 0.001) if lags is None else lags
    tc, u = np.asarray(command_times, float), np.asarray(command_mm, float)
    tf, y = np.asarray(frame_times, float), np.asarray(frame_mm, float)
    if len(tf) < 8:
        raise ValueError("the identification needs at least 8 frames of the excitation")
    du = np.diff(np.r_[0.0, u])
    steps = np.flatnonzero(du)
    t0 = tf.mean()
    drift = np.column_stack([np.ones_like(tf), tf - t0, (tf - t0) ** 2])
    best = None
    for L in dead_times:
        tau = tf[:, None] - tc[steps][None, :] - L
        for T in lags:
            resp = step_response(tau, T, interval_s, exposure_s) @ du[steps]
            A = np.column_stack([drift, -resp])
            coef, *_ = np.linalg.lstsq(A, y, rcond=None)
            rss = float(np.sum((A @ coef - y) ** 2))
            if best is None or rss < best[0]:
                best = (rss, L, T, coef[-1])
    rss, L, T, gain = best
    return LoopDelay(float(L), float(T), float(gain), float(np.sqrt(rss / len(tf))), len(tf))


@dataclass
class VisualServo:
    """The feedback loop over one inspection (see the module docstring).

    ``q_plan`` are the planned joints on the control grid ``times``;
    ``jacobian_inv`` their Jacobians' inverses at the camera; ``camera_axes``
    the camera's axes in R along the plan (constant while it follows the
    belt); ``standoff_mm`` the plan's distance from the camera to the target.

    The mark's image position is y = d - c: the part's motion relative to the
    planned camera (d, the disturbance) less the camera's executed correction
    (c). With the identified loop, c is known from the commands the servo sent,
    so every frame gives d = y + c, free of the servo's own actions; its
    velocity (a straight line through the last ``VELOCITY_FRAMES`` values)
    predicts d where a new command takes effect, and the command is set so
    that the mark stays where it was when the loop closed.
    """

    times: np.ndarray
    q_plan: np.ndarray
    jacobian_inv: np.ndarray
    camera_axes: np.ndarray
    intrinsics: Intrinsics
    standoff_mm: float
    excite_from: int  # the tick the excitation starts
    belt_direction: np.ndarray | None = None  # excite across it: the belt's drift is along it
    offset_mm: np.ndarray = field(init=False)  # the commanded camera correction per tick (R)
    delay: LoopDelay | None = None
    reference: np.ndarray | None = None
    _samples: list = field(default_factory=list)
    _d: list = field(default_factory=list)
    _steps: list = field(default_factory=list)  # (time, change of the commanded offset, 2D)
    _u: np.ndarray = field(default_factory=lambda: np.zeros(2))
    _done: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self):
        self.offset_mm = np.zeros((len(self.times), 3))
        # the controller runs linearly between its setpoints, one tick apart
        self._interval = float(self.times[1] - self.times[0])
        rate = 1.0 / self._interval
        n_half = int(round(EXCITATION_HALF_S * rate))
        k0 = self.excite_from
        self._excitation = np.zeros(len(self.times))
        self._excitation[k0 : k0 + n_half] = EXCITATION_MM
        self._excitation[k0 + n_half : k0 + 2 * n_half] = -EXCITATION_MM
        self._close_at = k0 + int(round(IDENTIFICATION_S * rate))
        # the image axis that runs across the belt: the part's drift along the belt stays off it
        self._axis = 0
        if self.belt_direction is not None:
            along = np.abs(self.camera_axes[:, :2].T @ np.asarray(self.belt_direction, float))
            self._axis = int(np.argmin(along))
        self.offset_mm += np.outer(self._excitation, self.camera_axes[:, self._axis])
        du = np.diff(np.r_[0.0, self._excitation])
        for k in np.flatnonzero(du):
            step = np.zeros(2)
            step[self._axis] = du[k]
            self._steps.append((self.times[k], step))

    @property
    def scale_mm_per_px(self) -> float:
        return self.intrinsics.scale_mm_per_px(self.standoff_mm)

    def roi(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """The feedback frames' region of interest: around where the plan puts the target."""
        half = ROI_PX // 2
        c = (int(round(self.intrinsics.cx)) - half, int(round(self.intrinsics.cy)) - half)
        return c, (ROI_PX, ROI_PX)

    def joints(self, start: int) -> np.ndarray:
        """The commanded joints from tick ``start`` on."""
        twist = np.zeros((len(self.times) - start, 6))
        twist[:, :3] = self.offset_mm[start:]
        return self.q_plan[start:] + np.einsum("kij,kj->ki", self.jacobian_inv[start:], twist)

    def executed(self, t: float) -> np.ndarray:
        """The camera's executed correction at time t (image-plane mm), by the identified loop:
        the steps long past count whole (kept as one sum), the recent ones by the lag."""
        L, T = self.delay.dead_time_s, self.delay.lag_s
        settled = t - L - 10.0 * T - self._interval - 1e-3
        while self._steps and self._steps[0][0] < settled:
            self._done = self._done + self._steps.pop(0)[1]
        if not self._steps:
            return self._done.copy()
        ts = np.array([x for x, _ in self._steps])
        du = np.array([y for _, y in self._steps])
        return self._done + step_response(t - ts - L, T, self._interval) @ du

    def on_frame(self, frame: Frame, tick: int) -> int | None:
        """Take one feedback frame (received at ``tick``); returns the first tick whose command
        changed, or None."""
        m = measure_centre(frame.image)
        if m is None:
            return None
        centre_px = self.intrinsics.undistort_points(m + np.asarray(frame.origin_px, float))[0]
        principal = np.array([self.intrinsics.cx, self.intrinsics.cy])
        seen = (centre_px - principal) * self.scale_mm_per_px  # the mark in the image plane (mm)
        if tick < self._close_at:
            self._samples.append((frame.t, seen))
            return None
        if self.delay is None:
            self._identify()
        d = seen + self.executed(frame.t)  # the disturbance: what the part did
        self._d.append((frame.t, d))
        self._d = self._d[-VELOCITY_FRAMES:]
        if self.reference is None:
            self.reference = d - self._u  # hold the mark where it is now
            return None
        start = tick + 1
        if start >= len(self.times):
            return None
        velocity = np.zeros(2)
        if len(self._d) >= 3:
            t = np.array([x for x, _ in self._d])
            D = np.array([y for _, y in self._d])
            velocity = np.polyfit(t - t[-1], D, 1)[0]
        ahead = self.times[start] + self.delay.total_s - frame.t
        target = d + velocity * ahead - self.reference  # the offset that holds the mark then
        change = FEEDBACK_GAIN * (target - self._u)
        self._u = self._u + change
        self._steps.append((self.times[start], change))
        # the camera follows the mark: its image X, Y are the camera's x, y axes in R
        self.offset_mm[start:] += self.camera_axes[:, :2] @ change
        return start

    def _identify(self) -> None:
        times = np.array([t for t, _ in self._samples])
        x = np.array([s[self._axis] for _, s in self._samples])
        self.delay = identify_delay(
            self.times, self._excitation, times, x, interval_s=self._interval
        )
