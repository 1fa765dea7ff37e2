"""Whether the right thigh moves as in level gait: when the thigh-only estimate may join AEPM's.

The thigh estimator reads a gait cycle's phase from the thigh (Quintero et al.'s phase portrait,
learned): in level gait the thigh swings forward and back through some 20-40 deg about the
vertical (on the training subjects' walks from -35 to +43 deg at the extremes, so the band below
is wide). Outside gait (sitting, kneeling, crouching to
take a photo) the thigh says little about the knee, and what the thigh estimator gets wrong there
AEPM gets wrong too, in the same direction and for seconds on end: fused as an independent
measurement it pulls the estimate further off (on the calibration recordings: sitting 12.5 deg
alone, 15.3 fused). So the fusion takes the thigh estimate while the thigh has swung like this
for a whole second, or when AEPM has none (``fusion.calibrated``).

    detector = ThighGaitDetector(GaitSettings(), rate_hz=50.0)
    in_gait = [detector.update(sagittal_deg) for sagittal_deg in thigh_sagittal_deg]
"""

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class GaitSettings:
    window_s: float = 1.0  # about one stride: the span the thigh's swing is measured over
    min_swing_deg: float = 15.0  # range of the thigh's sagittal angle over the window
    sagittal_band_deg: tuple[float, float] = (-40.0, 45.0)  # every angle of the window within
    sustain_s: float = 1.0  # how long the swing must have lasted before it counts as gait


class ThighGaitDetector:
    """Per model frame, the thigh's sagittal angle (deg, flexion positive) -> whether the last
    ``sustain_s`` were all gait-like windows. ``reset`` when the thigh's samples stop."""

    def __init__(self, settings: GaitSettings, rate_hz: float) -> None:
        self.settings = settings
        self._angles_deg: deque[float] = deque(maxlen=max(1, round(settings.window_s * rate_hz)))
        self._sustain_frames = max(1, round(settings.sustain_s * rate_hz))
        self._gait_like_frames = 0

    def reset(self) -> None:
        self._angles_deg.clear()
        self._gait_like_frames = 0

    def update(self, sagittal_deg: float) -> bool:
        if not math.isfinite(sagittal_deg):
            self.reset()
            return False
        self._angles_deg.append(sagittal_deg)
        low, high = min(self._angles_deg), max(self._angles_deg)
        band_low, band_high = self.settings.sagittal_band_deg
        gait_like = (
            len(self._angles_deg) == self._angles_deg.maxlen
            and high - low >= self.settings.min_swing_deg
            and band_low < low
            and high < band_high
        )
        self._gait_like_frames = self._gait_like_frames + 1 if gait_like else 0
        return self._gait_like_frames >= self._sustain_frames
