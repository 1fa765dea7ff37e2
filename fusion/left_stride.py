"""The wearer's left knee half a stride earlier: a source of the right knee's angle in gait.

In a walk or a run the two legs do the same thing half a stride apart, so the right knee now moves
as the left knee did half a stride ago. The left knee is measured (the ``full`` and ``sparse8``
presets have both its segments), so this source costs no model pass: each frame it takes the
measured left knee at the lag that lines it up best with AEPM's right-knee estimate over the last
``window_frames`` (the Pearson correlation, so AEPM's offset and range errors do not choose the
lag), and claims as its variance that of the two's difference there: how well their shapes line
up, not AEPM's offset, which is AEPM's error and not the left knee's. Out of gait the
knees of one person need not agree (a seated person crosses or stretches a leg), so the filter
takes it in gait only (``fusion.calibrated``); its history is kept throughout so that it is ready
when a walk starts. Causal: the estimate at a frame reads that frame and earlier ones only.
"""

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


@dataclass(frozen=True)
class LeftStrideSettings:
    # Half a stride at 50 Hz: 0.2 s (a sprint's) to 0.8 s (a slow walk's); the window holds about
    # two strides of a walk, enough for the correlation to see the shape rather than one swing.
    min_lag_frames: int = 10
    max_lag_frames: int = 40
    window_frames: int = 100
    min_var_deg2: float = 1.0  # a perfect line-up still claims some error


class LeftStride:
    """``update`` once per model frame with the measured left knee and AEPM's estimate (None where
    AEPM has none): (mean_deg, var_deg2) of the right knee, or None until a full window of both."""

    def __init__(self, settings: LeftStrideSettings | None = None) -> None:
        self.settings = settings or LeftStrideSettings()
        s = self.settings
        if not 0 < s.min_lag_frames <= s.max_lag_frames or s.window_frames < 3:
            raise ValueError(f"left-stride lags {s.min_lag_frames}-{s.max_lag_frames}, window {s.window_frames}")
        self._left: deque[float] = deque(maxlen=s.window_frames + s.max_lag_frames)
        self._reference: deque[float] = deque(maxlen=s.window_frames)

    def reset(self) -> None:
        self._left.clear()
        self._reference.clear()

    def update(self, left_knee_deg: float | None, reference_deg: float | None) -> tuple[float, float] | None:
        """None for ``left_knee_deg``: the left leg's sensors are silent this frame."""
        s = self.settings
        self._left.append(np.nan if left_knee_deg is None else float(left_knee_deg))
        self._reference.append(np.nan if reference_deg is None else float(reference_deg))
        if len(self._left) < self._left.maxlen or len(self._reference) < s.window_frames:
            return None
        reference = np.asarray(self._reference)  # (W,)
        left = np.asarray(self._left)  # (W + max_lag,): left[-1] is now
        if not (np.all(np.isfinite(reference)) and np.all(np.isfinite(left))):
            return None
        # candidates[j] = left delayed by lag max_lag - j, aligned with the reference: (max_lag + 1, W)
        candidates = sliding_window_view(left, s.window_frames)
        lags = np.arange(s.max_lag_frames, -1, -1)
        keep = lags >= s.min_lag_frames
        candidates, lags = candidates[keep], lags[keep]
        centred = candidates - candidates.mean(axis=1, keepdims=True)
        ref_centred = reference - reference.mean()
        norms = np.linalg.norm(centred, axis=1) * np.linalg.norm(ref_centred)
        if not np.all(norms > 0):
            return None  # a still knee: nothing to line up
        best = int(np.argmax(centred @ ref_centred / norms))
        var_deg2 = max(float(np.var(candidates[best] - reference)), s.min_var_deg2)
        return float(left[-1 - lags[best]]), var_deg2


def left_stride_series(left_knee_deg: np.ndarray, reference_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F',) the source's mean and variance over a recording (NaN where it has none), frame by
    frame through :class:`LeftStride` as the service runs it; NaN in ``reference_deg``: no AEPM."""
    source = LeftStride()
    out = np.full((2, len(left_knee_deg)), np.nan)
    for k, (left, reference) in enumerate(zip(left_knee_deg, reference_deg, strict=True)):
        estimate = source.update(left, None if np.isnan(reference) else reference)
        if estimate is not None:
            out[:, k] = estimate
    return out[0], out[1]
