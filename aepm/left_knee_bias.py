"""The wearer's own left knee as a reference for the bias of the right-knee estimate.

On people the model never saw, its error is mostly slow: a per-person posture (a standing knee
of 5 deg in one, 20 deg in another, the left knee alike) and a compressed range (never quite
straight). The left knee is measured in the `full` and `sparse8` presets, so the error of an
estimate of it can be seen while the wearer moves, and the right knee's estimate corrected by it:

- ``mirror``: the same model estimates the left knee from the mirrored window (aepm/mirror.py:
  the left leg becomes the masked right one), and the slow part of its error against the measured
  left knee is taken off the right estimate. It assumes the model errs alike on either knee of one
  person; it costs a second model pass per frame.
- ``symmetry``: the slow part of (right estimate - measured left knee) is taken off: it assumes
  the two knees flex alike on average over ``tau_s``, which walking, sitting and standing do, and
  a one-sided task (a kneel, a step up on one leg) does not.

"Slow" is a causal exponential mean with time constant ``tau_s`` that starts from no bias: the
correction grows as the evidence does (1 - e^(-t/tau_s) of the mean error after t s). Normalised
to its start instead, the first seconds' correction was the knees' instantaneous difference, half
a gait cycle apart in a walk: on the short CMU walks of fold 0 that made the point model's error
10.7 deg into 17.6, where starting from zero takes it to 10.3 (docs/results/levers.md). No
estimate uses a future frame.

The correction starts from a centre of the model's samples: their ``mean`` (the flexion of the
mean knee token, what the model is trained to be near), or their ``median`` (of the samples'
flexions). Near a straight or a deeply bent knee the samples spread one way only, and their mean
is pulled toward mid-range where their median is not (fold 0: docs/results/levers.md).

Past the bias, the estimate's range: on people it never saw, the model's corrected estimate is
related to the truth by a slope under one (it overshoots the large angles of the people it trained
on and never quite straightens). ``range_slope`` and ``range_offset_deg`` map the corrected mean
linearly, fitted by least squares on held-out people (:func:`fit_range`: the calibration split,
as the variance is), the same map for every wearer; identity unless fitted.
"""

from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import lfilter

from aepm.ensemble import AEPMEnsemble
from aepm.evaluate import TrackEstimate, estimate_track
from aepm.mirror import mirror_permutation, mirror_windows
from aepm.model import AEPM
from aepm.windows import MODEL_RATE_HZ, TokenTrack, flexion_from_knee_token, knee_index

MODES = ("symmetry", "mirror")
CENTRES = ("mean", "median")


@dataclass(frozen=True)
class LeftKneeBias:
    mode: str  # one of MODES
    tau_s: float
    range_slope: float = 1.0  # corrected mean -> range_slope · mean + range_offset_deg
    range_offset_deg: float = 0.0
    centre: str = "mean"  # one of CENTRES: the samples' centre the correction starts from

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"left-knee bias mode {self.mode!r}: choose {', '.join(MODES)}")
        if self.centre not in CENTRES:
            raise ValueError(f"left-knee bias centre {self.centre!r}: choose {', '.join(CENTRES)}")
        if not self.tau_s > 0:
            raise ValueError(f"left-knee bias tau {self.tau_s} s: must be > 0")
        if not 0.5 <= self.range_slope <= 2.0 or not abs(self.range_offset_deg) <= 30.0:
            raise ValueError(f"left-knee range map {self.range_slope} · mean + {self.range_offset_deg} deg: "
                             "implausible (slope 0.5-2, offset within 30 deg)")  # fmt: skip

    def mapped_deg(self, corrected_deg: np.ndarray | float) -> np.ndarray | float:
        """The corrected mean through the range map."""
        return self.range_slope * corrected_deg + self.range_offset_deg

    def centre_deg(self, estimate: TrackEstimate) -> np.ndarray:
        """(F',) the centre of ``estimate``'s samples the correction starts from."""
        return np.median(estimate.samples_deg, axis=0) if self.centre == "median" else estimate.mean_deg


def bias_from_record(record: dict | None) -> LeftKneeBias | None:
    """The correction a status or report recorded (``asdict`` of one; a record from before the
    centre and the range map has neither: the mean, identity)."""
    return None if record is None else LeftKneeBias(**record)


def fit_range(corrected_deg: list[np.ndarray], truth_deg: list[np.ndarray]) -> tuple[float, float]:
    """(slope, offset_deg) of truth ≈ slope · corrected + offset by least squares over held-out
    recordings (each a (F',) pair), every recording weighing alike, as the variance fit weighs them."""
    x, y = np.concatenate(corrected_deg), np.concatenate(truth_deg)
    w = np.concatenate([np.full(len(c), 1.0 / len(c)) for c in corrected_deg])
    slope, offset = np.polyfit(x, y, 1, w=np.sqrt(w))  # polyfit weighs the residuals, not their squares
    return float(slope), float(offset)


def causal_mean(x: np.ndarray, tau_s: float, rate_hz: float = MODEL_RATE_HZ) -> np.ndarray:
    """(F,) -> (F,) exponential mean of x up to and including each frame, from 0 before the first."""
    alpha = 1.0 - np.exp(-1.0 / (tau_s * rate_hz))
    return lfilter([alpha], [1.0, alpha - 1.0], x)  # y[i] = (1 - alpha) y[i-1] + alpha x[i], y[-1] = 0


def left_knee_token_index(preset: str) -> int:
    return int(mirror_permutation(preset)[knee_index(preset)])


def left_knee_flexion_deg(track: TokenTrack, preset: str) -> np.ndarray:
    """(F,) the measured left knee's flexion, from its token."""
    return flexion_from_knee_token(track.tokens[:, left_knee_token_index(preset)], preset)


def mirrored(track: TokenTrack, preset: str) -> TokenTrack:
    """The track reflected left for right: its masked knee, and its truth, the left knee."""
    left_deg = left_knee_flexion_deg(track, preset)
    return replace(track, tokens=mirror_windows(track.tokens, preset), knee_flexion_deg=left_deg, thigh_quats=None)


def corrected_right_deg(
    model: AEPM | AEPMEnsemble, track: TokenTrack, preset: str, right_mean_deg: np.ndarray, bias: LeftKneeBias
) -> np.ndarray:
    """(F',) the right knee's estimate (frames ``n_frames - 1`` on, as estimate_track; the
    centre ``bias`` starts from) less the slow part of the left knee's error, through the range map."""
    first = model.config.n_frames - 1
    left_measured = left_knee_flexion_deg(track, preset)[first:]
    if bias.mode == "mirror":
        reference_error = bias.centre_deg(estimate_track(model, mirrored(track, preset), preset)) - left_measured
    else:
        reference_error = right_mean_deg - left_measured
    return bias.mapped_deg(right_mean_deg - causal_mean(reference_error, bias.tau_s))


def with_left_knee_bias(
    model: AEPM | AEPMEnsemble, track: TokenTrack, preset: str, estimate: TrackEstimate, bias: LeftKneeBias
) -> TrackEstimate:
    """``estimate`` (of ``track`` by ``model``) with its mean the corrected centre and every
    sample moved with it: the spread, and so the variance, is the model's own."""
    shift = corrected_right_deg(model, track, preset, bias.centre_deg(estimate), bias) - estimate.mean_deg
    return replace(estimate, mean_deg=estimate.mean_deg + shift, samples_deg=estimate.samples_deg + shift)


class StreamingSymmetry:
    """The ``symmetry`` correction frame by frame, as the service applies it: over an unbroken run
    of frames it equals :func:`corrected_right_deg`. The slow mean advances with AEPM's frames:
    where the model gives no estimate (a silent sensor), it waits rather than decays, since the
    bias it holds is the wearer's, not the moment's."""

    def __init__(self, preset: str, bias: LeftKneeBias, rate_hz: float = MODEL_RATE_HZ) -> None:
        if bias.mode != "symmetry":
            raise ValueError(f"the left-knee bias {bias.mode!r} is scored offline only: the service streams symmetry")
        self.preset = preset
        self.bias = bias
        self.left = left_knee_token_index(preset)
        self.alpha = 1.0 - np.exp(-1.0 / (bias.tau_s * rate_hz))
        self.bias_deg = 0.0  # the slow mean of (right estimate - measured left knee), from none

    def update(self, right_mean_deg: float, frame_tokens: np.ndarray) -> float:
        """The corrected right-knee estimate for one frame from its centre (``bias.centre``) and its
        (T, C) tokens (the window's last)."""
        left_deg = float(flexion_from_knee_token(frame_tokens[self.left][None], self.preset)[0])
        self.bias_deg += self.alpha * (right_mean_deg - left_deg - self.bias_deg)
        return float(self.bias.mapped_deg(right_mean_deg - self.bias_deg))
