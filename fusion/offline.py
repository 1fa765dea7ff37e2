"""Offline estimates per recording for ``kneestream evaluate --estimator {aepm,thigh,fused}``.

Each source gives a series over the last-frame protocol's frames (the W-th frame of the track on);
the fused series runs :class:`CalibratedFusion` over them frame by frame, as the live pipeline does.
Shapes: F' scored frames.
"""

from dataclasses import dataclass

import numpy as np
import torch

from aepm.evaluate import TrackEstimate
from aepm.windows import MODEL_RATE_HZ, TokenTrack
from fusion.calibrated import CalibratedFusion, SourceEstimate
from fusion.gait import GaitSettings, ThighGaitDetector
from fusion.kalman import FusionCounters, FusionSettings
from fusion.thigh import ThighRegressor, feature_windows, thigh_features
from fusion.variance import SourceCalibrations


@dataclass(frozen=True)
class KneeSeries:
    mean_deg: np.ndarray  # (F',)
    var_deg2: np.ndarray  # (F',)
    in_gait: np.ndarray | None = None  # (F',) bool, the thigh estimator's: whether the thigh moves as in gait


@dataclass(frozen=True)
class FusedSeries:
    aepm: KneeSeries  # calibrated, as fed to the filter
    thigh: KneeSeries
    fused: KneeSeries
    status: np.ndarray  # (F',) str
    counters: FusionCounters
    disagreement_deg2: np.ndarray | None = None  # (F',) as the variance models read it
    left: KneeSeries | None = None  # calibrated, NaN where it had none; None: the source is not used


def aepm_series(estimate: TrackEstimate) -> KneeSeries:
    """AEPM's raw series: the samples' mean and spread."""
    return KneeSeries(estimate.mean_deg, estimate.std_deg**2)


@torch.no_grad()
def thigh_series(model: ThighRegressor, track: TokenTrack, n_frames: int) -> KneeSeries:
    """The thigh estimator's raw series on the frames an ``n_frames`` AEPM window scores."""
    if track.thigh_quats is None:
        raise ValueError("the thigh-only estimator needs segment orientations (not the paper preset)")
    features = thigh_features(track.thigh_quats, MODEL_RATE_HZ)[1:]  # (F, 3)
    windows = feature_windows(features, model.config.n_frames)[n_frames - model.config.n_frames :]
    mean, logvar = model(torch.from_numpy(windows.copy()))  # a read-only view: torch wants its own memory
    detector = ThighGaitDetector(GaitSettings(), MODEL_RATE_HZ)
    in_gait = np.array([detector.update(a) for a in np.degrees(features[:, 0].astype(float))])[n_frames - 1 :]
    return KneeSeries(mean.numpy().astype(float), np.exp(logvar.numpy().astype(float)), in_gait)


def thigh_in_gait_flags(thigh: KneeSeries | None, thigh_present: np.ndarray) -> np.ndarray:
    """(F',) bool: whether the thigh moves as in gait at each frame, as the service's pipeline has
    it (False where there is no thigh estimate; True throughout for a series without gait flags)."""
    if thigh is None:
        return np.zeros(len(thigh_present), bool)
    flags = np.ones(len(thigh.mean_deg), bool) if thigh.in_gait is None else np.asarray(thigh.in_gait, bool)
    return flags & thigh_present


def fuse_series(
    aepm: KneeSeries | None,
    thigh: KneeSeries | None,
    settings: FusionSettings,
    calibrations: SourceCalibrations,
    present: np.ndarray | None = None,
    left_knee_deg: np.ndarray | None = None,
) -> FusedSeries:
    """Both raw series through the calibrated filter at the model rate. ``present``: (F', 2) bool,
    whether AEPM and the thigh estimator have an estimate at each frame (default: always).
    ``left_knee_deg``: (F',) the measured left knee, for a calibration that uses the left-stride
    source (fusion/left_stride.py); its calibrated series is then the result's ``left``."""
    n = len((aepm or thigh).mean_deg)
    present = np.ones((n, 2), bool) if present is None else present
    fusion = CalibratedFusion(settings, calibrations)
    if fusion.left_stride is not None and left_knee_deg is None:
        raise ValueError("this calibration uses the left-stride source: give the measured left knee")
    out = np.zeros((4, 2, n))
    status, disagreement = [], np.zeros(n)
    in_gait = thigh_in_gait_flags(thigh, present[:, 1])
    for k in range(n):
        t_s = k / MODEL_RATE_HZ
        a = SourceEstimate(aepm.mean_deg[k], aepm.var_deg2[k]) if aepm is not None and present[k, 0] else None
        h = SourceEstimate(thigh.mean_deg[k], thigh.var_deg2[k]) if thigh is not None and present[k, 1] else None
        left = None if left_knee_deg is None or np.isnan(left_knee_deg[k]) else float(left_knee_deg[k])
        step = fusion.step(t_s, a, h, bool(in_gait[k]), left)
        for row, estimate in enumerate((step.aepm, step.thigh, step.left)):
            out[row, :, k] = (estimate.mean_deg, estimate.var_deg2) if estimate else (np.nan, np.nan)
        out[3, :, k] = step.fused.angle_deg, step.fused.var_deg2
        status.append(step.fused.status)
        disagreement[k] = step.disagreement_deg2
    aepm_out, thigh_out, left_out, fused_out = (KneeSeries(m, v) for m, v in out)
    return FusedSeries(aepm_out, thigh_out, fused_out, np.array(status), fusion.filter.counters, disagreement,
                       left_out if fusion.left_stride is not None else None)  # fmt: skip


def _as_estimate(base: TrackEstimate, series: KneeSeries) -> TrackEstimate:
    """A single-estimate source scored as AEPM is: its mean is its only sample."""
    return TrackEstimate(
        truth_deg=base.truth_deg, samples_deg=series.mean_deg[None], mean_deg=series.mean_deg,
        std_deg=np.sqrt(series.var_deg2), truth_euler_deg=base.truth_euler_deg, mean_euler_deg=None,
    )  # fmt: skip


def estimator_track(
    estimator: str,
    aepm: TrackEstimate,
    thigh: KneeSeries | None,
    settings: FusionSettings,
    calibrations: SourceCalibrations,
    left_knee_deg: np.ndarray | None = None,
) -> tuple[TrackEstimate, FusedSeries | None]:
    """What ``estimator`` (aepm, thigh or fused) publishes for a recording, with calibrated variances
    (which read the thigh estimator's series too: without it, AEPM keeps its own spread).
    ``left_knee_deg``: (F',) the measured left knee, for a calibration with the left-stride source."""
    if thigh is None:
        if estimator != "aepm":
            raise ValueError(f"the {estimator} estimator needs the thigh-only estimator's series")
        return aepm, None
    fused = fuse_series(aepm_series(aepm), thigh, settings, calibrations, left_knee_deg=left_knee_deg)
    if estimator == "aepm":
        std = np.sqrt(fused.aepm.var_deg2)
        return TrackEstimate(aepm.truth_deg, aepm.samples_deg, aepm.mean_deg, std, aepm.truth_euler_deg,
                             aepm.mean_euler_deg), None  # fmt: skip
    if estimator == "thigh":
        return _as_estimate(aepm, fused.thigh), None
    return _as_estimate(aepm, fused.fused), fused
