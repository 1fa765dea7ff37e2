"""Kalman fusion of knee-angle estimates from several sources (AEPM, thigh-only).

State: knee flexion (deg) and its rate (deg/s), a constant-velocity model driven by white
acceleration. Each source's estimate is a measurement of the angle with its own variance, at its
own time stamp; the filter predicts to that time and updates. An update whose normalised
innovation squared (NIS) exceeds the gate is rejected as an outlier and counted. A source that has
not been accepted for ``source_timeout_s`` counts as missing: the status is ``degraded`` with one
of two sources, ``no_input`` with none, and the variance keeps growing with the prediction. No
non-finite value is accepted, and none can leave the filter (the state is reset if one appears).

The filter's arithmetic is :class:`AngleRateFilter`, two states and a scalar measurement written
out: filterpy's ``KalmanFilter`` (the reference it is tested against, ``tests/test_fusion.py``)
spent 14 % of the daemon's worker on its general matrices. The same class serves batch evaluation
(feed the sources' time series) and the live service.
"""

import math
from dataclasses import dataclass, field

import numpy as np


class AngleRateFilter:
    """Angle and rate, predicted by constant velocity under white acceleration of spectral density
    ``q`` (filterpy's ``Q_continuous_white_noise``), updated by a measurement of the angle (``H =
    [1, 0]``) in Joseph form, as filterpy's ``KalmanFilter.update``. Plain floats: P = [[p00, p01],
    [p01, p11]]."""

    def __init__(self, angle_deg: float, angle_var_deg2: float, rate_var_deg2_s2: float) -> None:
        self.reset(angle_deg, angle_var_deg2, rate_var_deg2_s2)

    def reset(self, angle_deg: float, angle_var_deg2: float, rate_var_deg2_s2: float) -> None:
        self.angle_deg, self.rate_deg_s = angle_deg, 0.0
        self.p00, self.p01, self.p11 = angle_var_deg2, 0.0, rate_var_deg2_s2

    def predict(self, dt_s: float, q: float) -> None:
        """x = F x, P = F P F' + Q, with F = [[1, dt], [0, 1]]."""
        p00, p01, p11 = self.p00, self.p01, self.p11
        self.angle_deg += dt_s * self.rate_deg_s
        self.p00 = p00 + 2.0 * dt_s * p01 + dt_s * dt_s * p11 + q * dt_s**3 / 3.0
        self.p01 = p01 + dt_s * p11 + q * dt_s**2 / 2.0
        self.p11 = p11 + q * dt_s

    def update(self, z_deg: float, r_deg2: float) -> None:
        """K = P H' / (H P H' + R); x += K (z - H x); P = (I - K H) P (I - K H)' + K R K'."""
        p00, p01, p11 = self.p00, self.p01, self.p11
        s = p00 + r_deg2
        k0, k1 = p00 / s, p01 / s
        innovation = z_deg - self.angle_deg
        self.angle_deg += k0 * innovation
        self.rate_deg_s += k1 * innovation
        self.p00 = (1.0 - k0) ** 2 * p00 + k0 * k0 * r_deg2
        self.p01 = (1.0 - k0) * (p01 - k1 * p00) + k0 * k1 * r_deg2
        self.p11 = k1 * k1 * p00 - 2.0 * k1 * p01 + p11 + k1 * k1 * r_deg2

    @property
    def finite(self) -> bool:
        return all(map(math.isfinite, (self.angle_deg, self.rate_deg_s, self.p00, self.p01, self.p11)))


@dataclass(frozen=True)
class FusionSettings:
    # How fast the prediction's variance grows without measurements. The sources' errors last many
    # frames (a misjudged posture stays misjudged), so smoothing them buys little and lags behind
    # the knee: AEPM alone through the filter on the calibration recordings gives 9.64 deg against
    # its own 9.61 here, 9.80 at 4e5 (gait's few thousand deg/s²; walking 8.88 against 7.93). Much
    # looser, the rate follows each estimate's jitter and predictions between frames jump.
    acceleration_psd_deg2_s3: float = 1.0e7
    nis_gate: float = 11.0  # chi-square, 1 dof: p = 0.001
    # A source whose latest accepted estimate is older than this is missing. Both sources estimate
    # every model frame (50 Hz), so one and a half frames: a frame without a source's estimate (its
    # sensors silent, or its update gated out) is not "ok".
    source_timeout_s: float = 0.03
    initial_var_deg2: float = 2500.0
    max_var_deg2: float = 1.0e4  # a prediction left alone this long is no estimate at all
    plausible_deg: tuple[float, float] = (-45.0, 200.0)  # a measured knee angle outside is invalid
    sources: tuple[str, ...] = ("aepm", "thigh")


RATE_VAR_DEG2_S2 = 1.0e4  # the rate's variance at a (re)start: (100 deg/s)², nothing known of it


@dataclass(frozen=True)
class FusedEstimate:
    t_s: float
    angle_deg: float
    var_deg2: float
    status: str  # "ok" | "degraded" | "no_input"
    fresh_sources: tuple[str, ...]


@dataclass
class FusionCounters:
    accepted: dict[str, int] = field(default_factory=dict)
    gated: dict[str, int] = field(default_factory=dict)
    invalid: dict[str, int] = field(default_factory=dict)
    held_back: dict[str, int] = field(default_factory=dict)
    nis_sum: float = 0.0
    nis_count: int = 0

    @property
    def mean_nis(self) -> float:
        return self.nis_sum / self.nis_count if self.nis_count else float("nan")


class KneeFusion:
    def __init__(self, settings: FusionSettings | None = None) -> None:
        self.settings = settings or FusionSettings()
        self.counters = FusionCounters()
        self._kf = AngleRateFilter(0.0, self.settings.initial_var_deg2, RATE_VAR_DEG2_S2)
        self._t_s: float | None = None
        self._last_accepted: dict[str, float] = {}
        self._last_held_back: dict[str, float] = {}

    def _reset(self, angle_deg: float) -> None:
        self._kf.reset(angle_deg, self.settings.initial_var_deg2, RATE_VAR_DEG2_S2)

    def _predict_to(self, t_s: float) -> None:
        if self._t_s is None:
            self._t_s = t_s
            return
        dt = t_s - self._t_s
        if dt <= 0.0:
            return  # a measurement at or before the filter's time updates the current state
        if self._last_accepted and self._no_source_fresh(t_s):
            # Nothing measures the knee: hold the angle rather than run off along the last rate
            # (over 5 s that reached 60 deg away); the variance grows all the same.
            self._kf.rate_deg_s = 0.0
        self._kf.predict(dt, self.settings.acceleration_psd_deg2_s3)
        self._t_s = t_s

    def _valid(self, source: str, t_s: float, mean_deg: float, var_deg2: float) -> bool:
        low, high = self.settings.plausible_deg
        valid = np.isfinite(t_s) and low <= mean_deg <= high and 0.0 < var_deg2 <= self.settings.max_var_deg2
        if not valid:
            self.counters.invalid[source] = self.counters.invalid.get(source, 0) + 1
        return bool(valid)

    def update(self, source: str, t_s: float, mean_deg: float, var_deg2: float) -> bool:
        """One source's estimate; False (and counted) when invalid or gated out."""
        if not self._valid(source, t_s, mean_deg, var_deg2):
            return False
        first = self._t_s is None
        self._predict_to(t_s)
        if first or self._no_source_fresh(t_s):
            self._reset(mean_deg)  # nothing recent to gate against: start from this measurement
        innovation = mean_deg - self._kf.angle_deg
        nis = innovation**2 / (self._kf.p00 + var_deg2)
        if nis > self.settings.nis_gate:
            self.counters.gated[source] = self.counters.gated.get(source, 0) + 1
            return False
        self._kf.update(mean_deg, var_deg2)
        if not self._kf.finite:
            self._reset(mean_deg)
        self.counters.nis_sum += nis
        self.counters.nis_count += 1
        self.counters.accepted[source] = self.counters.accepted.get(source, 0) + 1
        self._last_accepted[source] = t_s
        return True

    def hold_back(self, source: str, t_s: float, mean_deg: float, var_deg2: float) -> bool:
        """A valid estimate the filter does not take (``fusion.calibrated`` says when): the source
        counts as fresh for the status, the state is left alone. False (and counted) when invalid."""
        if not self._valid(source, t_s, mean_deg, var_deg2):
            return False
        self.counters.held_back[source] = self.counters.held_back.get(source, 0) + 1
        self._last_held_back[source] = t_s
        return True

    def _no_source_fresh(self, t_s: float) -> bool:
        return not any(t_s - t <= self.settings.source_timeout_s for t in self._last_accepted.values())

    def estimate(self, t_s: float) -> FusedEstimate:
        """The state predicted to ``t_s`` (at or after the last update), with its status."""
        self._predict_to(t_s)
        timeout = self.settings.source_timeout_s

        def last_s(source: str) -> float:
            return max(self._last_accepted.get(source, -np.inf), self._last_held_back.get(source, -np.inf))

        fresh = tuple(s for s in self.settings.sources if t_s - last_s(s) <= timeout)
        status = "ok" if len(fresh) == len(self.settings.sources) else ("degraded" if fresh else "no_input")
        var = min(self._kf.p00, self.settings.max_var_deg2)
        return FusedEstimate(t_s, self._kf.angle_deg, var, status, fresh)
