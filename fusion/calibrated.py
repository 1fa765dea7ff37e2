"""The fusion as the system runs it: recalibrated source variances in, recalibrated variance out.

Per model frame, AEPM's and the thigh estimator's raw estimates (either may be missing) have their
variances recalibrated, update the Kalman filter, and the filter's estimate at the frame has its
variance recalibrated in turn (see ``fusion.variance`` for why each step needs it). Every model
reads the sources' disagreement over the last second too. The thigh estimate updates the filter
while the thigh moves as in gait, or when AEPM has no estimate; otherwise it is held back
(``fusion.gait`` says why), counted as fresh but not fused. The live
pipeline and offline evaluation both call :meth:`CalibratedFusion.step`, frame by frame, so they
publish the same numbers.
"""

from collections import deque
from dataclasses import dataclass

from fusion.kalman import FusedEstimate, FusionSettings, KneeFusion
from fusion.left_stride import LeftStride
from fusion.variance import SourceCalibrations


@dataclass(frozen=True)
class SourceEstimate:
    mean_deg: float
    var_deg2: float


@dataclass(frozen=True)
class FusionStep:
    """One frame's result: the calibrated source estimates that went in and the fused one."""

    aepm: SourceEstimate | None
    thigh: SourceEstimate | None
    fused: FusedEstimate
    disagreement_deg2: float  # mean squared AEPM - thigh over the last second; NaN without both
    left: SourceEstimate | None = None  # the left knee half a stride earlier, calibrated, where used


DISAGREEMENT_S = 1.0  # how far back the sources' disagreement is averaged
TIME_TOLERANCE_S = 1e-6  # far under a frame (20 ms), far over a time stamp's rounding


class CalibratedFusion:
    def __init__(self, settings: FusionSettings, calibrations: SourceCalibrations | None = None) -> None:
        self.filter = KneeFusion(settings)
        self.calibrations = calibrations or SourceCalibrations()
        self._disagreements: deque[tuple[float, float]] = deque()  # (t_s, (aepm - thigh)²)
        # The left knee half a stride earlier: a source only where the calibration has its model.
        self.left_stride = LeftStride() if self.calibrations.left is not None else None

    def _disagreement_deg2(self, t_s: float, aepm: SourceEstimate | None, thigh: SourceEstimate | None) -> float:
        if aepm is not None and thigh is not None:
            self._disagreements.append((t_s, (aepm.mean_deg - thigh.mean_deg) ** 2))
        # A frame exactly a second back is out, however its time stamp rounds: the stream's times
        # (protocol start + k / rate) and the offline ones (k / rate) must drop the same frames.
        while self._disagreements and self._disagreements[0][0] <= t_s - DISAGREEMENT_S + TIME_TOLERANCE_S:
            self._disagreements.popleft()
        if not self._disagreements:
            return float("nan")
        return sum(d for _, d in self._disagreements) / len(self._disagreements)

    def _calibrated(
        self, source: str, raw: SourceEstimate | None, disagreement_deg2: float, out_of_gait: bool
    ) -> SourceEstimate | None:
        if raw is None:
            return None
        model = self.calibrations.of(source)
        var_deg2 = float(model.apply(raw.var_deg2, disagreement_deg2, raw.mean_deg, out_of_gait))
        return SourceEstimate(raw.mean_deg, var_deg2)

    def step(
        self,
        t_s: float,
        aepm: SourceEstimate | None,
        thigh: SourceEstimate | None,
        thigh_in_gait: bool = True,
        left_knee_deg: float | None = None,
    ) -> FusionStep:
        """Raw estimates for the frame at ``t_s`` (None where a source has none) -> the fused estimate.
        ``thigh_in_gait``: whether the thigh moves as in gait (``fusion.gait.ThighGaitDetector``).
        ``left_knee_deg``: the measured left knee (None: its sensors silent), read where the
        calibration uses the left-stride source, which then updates the filter in gait."""
        left = None
        if self.left_stride is not None:
            raw = self.left_stride.update(left_knee_deg, None if aepm is None else aepm.mean_deg)
            left = None if raw is None else SourceEstimate(*raw)
        disagreement = self._disagreement_deg2(t_s, aepm, thigh)
        out_of_gait = not thigh_in_gait
        aepm = self._calibrated("aepm", aepm, disagreement, out_of_gait)
        thigh = self._calibrated("thigh", thigh, disagreement, out_of_gait)
        left = self._calibrated("left", left, disagreement, out_of_gait)
        if aepm is not None:
            self.filter.update("aepm", t_s, aepm.mean_deg, aepm.var_deg2)
        if left is not None and thigh_in_gait:
            self.filter.update("left", t_s, left.mean_deg, left.var_deg2)
        if thigh is not None and (thigh_in_gait or aepm is None):
            self.filter.update("thigh", t_s, thigh.mean_deg, thigh.var_deg2)
        elif thigh is not None:
            self.filter.hold_back("thigh", t_s, thigh.mean_deg, thigh.var_deg2)
        fused = self.filter.estimate(t_s)
        model = self.calibrations.fused
        var = min(float(model.apply(fused.var_deg2, disagreement, fused.angle_deg, out_of_gait)),
                  self.filter.settings.max_var_deg2)  # fmt: skip
        published = FusedEstimate(fused.t_s, fused.angle_deg, var, fused.status, fused.fresh_sources)
        return FusionStep(aepm, thigh, published, disagreement, left)
