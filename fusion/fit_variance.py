"""Fitting the variance recalibrations of ``fusion.variance`` on held-out recordings.

Held out: the validation split, or the calibration split (subjects a model trained with
``--hold-out-calibration`` never saw, so that the fit sees the errors a new wearer would get).
One unseen subject shows what one new wearer gets, not how far the next may differ from him: with
fold models (trained with ``--hold-out-fold``, the calibration and the fold subjects both out),
the fold split's recordings through them join the fit, so that it sees two new people per dataset
(cross-fitting, as in cross-conformal prediction: models of the same recipe, each scored only on
people it never saw, stand in for the shipped one).
Every recording goes through AEPM and the thigh estimator twice, from mocap joint angles and
through the IMU front end, so that one calibration holds for both inputs. The sources are fitted
first; the fused output is fitted on the filter run with the calibrated sources. Every recording
weighs alike, as in the evaluation's averages; or, with ``weigh_people``, every person alike (and
every recording alike within a person), so that one person of many recordings does not make the
fit theirs.
"""

from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from aepm.evaluate import estimate_track
from aepm.left_knee_bias import LeftKneeBias, fit_range, left_knee_flexion_deg, with_left_knee_bias
from aepm.model import AEPM
from aepm.splits import person_fold_files, person_of, split_files
from aepm.train import ALL_DATASETS, DEFAULT_DATASETS
from aepm.windows import TokenTrack, track_from_file, track_from_imu
from fusion.kalman import FusionSettings
from fusion.left_stride import left_stride_series
from fusion.offline import KneeSeries, aepm_series, fuse_series, thigh_in_gait_flags, thigh_series
from fusion.thigh import ThighRegressor
from fusion.variance import Posture, SourceCalibrations, VarianceModel, calibration_figures, fit_variance
from imu_pose.datasets import DatasetFile, describe
from imu_pose.noise import NoiseProfile


@dataclass(frozen=True)
class HeldOutSeries:
    """One held-out recording through one input: truth and both sources' raw series."""

    source: str
    input: str
    split: str  # which held-out split the recording is of (calibration, fold, validation)
    truth_deg: np.ndarray  # (F',)
    aepm: KneeSeries
    thigh: KneeSeries
    left_knee_deg: np.ndarray | None = None  # (F',) the measured left knee, for the left-stride source


def collect_held_out(
    model: AEPM,
    thigh: ThighRegressor,
    preset: str,
    data_root: str | Path,
    noise: NoiseProfile,
    seed: int,
    split: str = "validation",
    left_knee_bias: LeftKneeBias | None = None,
    person_fold: int | None = None,
) -> list[HeldOutSeries]:
    """Both sources' raw series on every recording of ``split`` (validation, or calibration for a
    model trained with the calibration subjects held out), through both inputs. With
    ``left_knee_bias`` AEPM's series is the corrected one the service publishes with it, so that the
    variance is fitted to the errors it will have. ``person_fold`` (with ``split`` "fold", for models
    trained with ``--leave-out-fold K``): that person fold's recordings instead of the fold split's."""
    if split == "test":
        raise ValueError("variances are never fitted on test data")
    if person_fold is not None and split != "fold":
        raise ValueError("a person fold stands in for the fold split only")
    if person_fold is None:
        files = split_files(data_root, split, ALL_DATASETS)
    else:
        files = person_fold_captures(data_root, person_fold)
    collected = []
    for file in files:
        for input in ("angles", "imu"):
            track = track_from_imu(file, preset, noise, seed) if input == "imu" else track_from_file(file, preset)
            if len(track.tokens) >= model.config.n_frames:
                collected.append(held_out_series(model, thigh, track, preset, str(file.path), input, split,
                                                 left_knee_bias))  # fmt: skip
    return collected


def person_fold_captures(data_root: str | Path, fold: int) -> list[DatasetFile]:
    """Person fold ``fold``'s recordings in the trained folders, each capture once: a CMU take read
    both as BVH and as AMC is the same motion, and would count twice in a fit where every
    recording weighs alike (the BVH, read first, stays)."""
    seen, captures = set(), []
    for file in person_fold_files(data_root, fold, DEFAULT_DATASETS):
        capture = (person_of(file), file.path.name.split(".")[0])
        if capture not in seen:
            seen.add(capture)
            captures.append(file)
    return captures


def held_out_series(
    model: AEPM,
    thigh: ThighRegressor,
    track: TokenTrack,
    preset: str,
    source: str,
    input: str,
    split: str,
    left_knee_bias: LeftKneeBias | None = None,
) -> HeldOutSeries:
    """One recording's two sources, AEPM's corrected by ``left_knee_bias`` where it is given, and
    the measured left knee on the same frames."""
    estimate = estimate_track(model, track, preset)
    if left_knee_bias is not None:
        estimate = with_left_knee_bias(model, track, preset, estimate, left_knee_bias)
    left_knee_deg = left_knee_flexion_deg(track, preset)[model.config.n_frames - 1 :]
    return HeldOutSeries(source, input, split, estimate.truth_deg, aepm_series(estimate),
                         thigh_series(thigh, track, model.config.n_frames), left_knee_deg)  # fmt: skip


def with_fitted_range(
    series: list[HeldOutSeries], bias: LeftKneeBias, split: str = "calibration"
) -> tuple[list[HeldOutSeries], LeftKneeBias]:
    """The range map of AEPM's corrected mean fitted on ``split``'s series (the shipped model's
    own held-out people, both inputs), ``bias`` with it, and every series' AEPM mean through it:
    the variances are then fitted to the errors of the estimate the service will publish."""
    fitted = [s for s in series if s.split == split]
    slope, offset = fit_range([s.aepm.mean_deg for s in fitted], [s.truth_deg for s in fitted])
    ranged = replace(bias, range_slope=slope, range_offset_deg=offset)
    mapped = [replace(s, aepm=replace(s.aepm, mean_deg=ranged.mapped_deg(s.aepm.mean_deg))) for s in series]
    return mapped, ranged


def _pooled(series: list[HeldOutSeries], source: str) -> tuple[np.ndarray, np.ndarray]:
    errors = np.concatenate([getattr(s, source).mean_deg - s.truth_deg for s in series])
    return errors, np.concatenate([getattr(s, source).var_deg2 for s in series])


def recording_weights(series: list[HeldOutSeries]) -> np.ndarray:
    """Per frame, one over its recording's length: every recording counts alike."""
    return np.concatenate([np.full(len(s.truth_deg), 1.0 / len(s.truth_deg)) for s in series])


def person_weights(series: list[HeldOutSeries]) -> np.ndarray:
    """Per frame, one over its recording's length and over its person's number of series: every
    person counts alike, and within a person every recording (``aepm.splits.person_of``)."""
    people = [person_of_series(s) for s in series]
    n_series = Counter(people)
    return np.concatenate([np.full(len(s.truth_deg), 1.0 / (len(s.truth_deg) * n_series[who]))
                           for s, who in zip(series, people, strict=True)])  # fmt: skip


def person_of_series(series: HeldOutSeries) -> str:
    """Who is recorded in a held-out series: a person where the data name one, else its file."""
    file = describe(series.source)
    return (person_of(file) if file else None) or series.source


def _left_stride(series: HeldOutSeries) -> KneeSeries:
    """The left-stride source's raw series on a recording, as the filter computes it frame by frame."""
    if series.left_knee_deg is None:
        raise ValueError(f"{series.source}: no measured left knee collected (collect the series again)")
    return KneeSeries(*left_stride_series(series.left_knee_deg, series.aepm.mean_deg))


def fit_from_series(
    series: list[HeldOutSeries],
    settings: FusionSettings | None = None,
    posture: bool = False,
    left_stride: bool = False,
    weigh_people: bool = False,
) -> tuple[SourceCalibrations, dict]:
    """Calibrations and, per source, the held-out figures before and after (every recording alike).
    ``posture``: the models read each source's own estimate and the gait flag too
    (``fusion.variance.VarianceModel``). ``left_stride``: the left knee half a stride earlier is a
    third source, its variance fitted on the frames the filter takes it (in gait, with an
    estimate). ``weigh_people``: the fit weighs every person alike, not every recording."""
    settings = settings or FusionSettings()
    weights = recording_weights(series)
    fit_weights = person_weights(series) if weigh_people else weights
    # The raw sources through the filter: the disagreement each frame's calibration reads.
    raw = [fuse_series(s.aepm, s.thigh, settings, SourceCalibrations()) for s in series]
    disagreement = np.concatenate([f.disagreement_deg2 for f in raw])
    out_of_gait = ~np.concatenate([thigh_in_gait_flags(s.thigh, np.ones(len(s.truth_deg), bool)) for s in series])
    figures: dict[str, dict] = {}
    fitted: dict[str, VarianceModel] = {}
    for source in ("aepm", "thigh"):
        errors, var = _pooled(series, source)
        flexion = np.concatenate([getattr(s, source).mean_deg for s in series])
        seen = Posture(flexion, out_of_gait) if posture else None
        fitted[source] = fit_variance(errors, var, disagreement, fit_weights, seen)
        calibrated = fitted[source].apply(var, disagreement, flexion, out_of_gait)
        figures[source] = _figures(errors, var, calibrated, weights)
    if left_stride:
        left = [_left_stride(s) for s in series]
        mean, var = np.concatenate([x.mean_deg for x in left]), np.concatenate([x.var_deg2 for x in left])
        errors = mean - np.concatenate([s.truth_deg for s in series])
        taken = np.isfinite(mean) & ~out_of_gait
        seen = Posture(mean[taken], out_of_gait[taken]) if posture else None
        fitted["left"] = fit_variance(errors[taken], var[taken], disagreement[taken], fit_weights[taken], seen)
        calibrated = fitted["left"].apply(var[taken], disagreement[taken], mean[taken], out_of_gait[taken])
        figures["left"] = _figures(errors[taken], var[taken], calibrated, weights[taken])
    sources_only = SourceCalibrations(aepm=fitted["aepm"], thigh=fitted["thigh"], left=fitted.get("left"))
    lefts = [s.left_knee_deg if left_stride else None for s in series]
    fused = [fuse_series(s.aepm, s.thigh, settings, sources_only, left_knee_deg=k)
             for s, k in zip(series, lefts, strict=True)]  # fmt: skip
    errors = np.concatenate([f.fused.mean_deg - s.truth_deg for f, s in zip(fused, series, strict=True)])
    var = np.concatenate([f.fused.var_deg2 for f in fused])  # the filter's own: no output model yet
    flexion = np.concatenate([f.fused.mean_deg for f in fused])
    seen = Posture(flexion, out_of_gait) if posture else None
    fitted["fused"] = fit_variance(errors, var, disagreement, fit_weights, seen)
    figures["fused"] = _figures(errors, var, fitted["fused"].apply(var, disagreement, flexion, out_of_gait), weights)
    figures["mean_nis"] = float(np.mean([f.counters.mean_nis for f in fused]))
    figures["n_recordings"] = len({s.source for s in series})
    figures["by_split"] = _figures_by_split(series, SourceCalibrations(**fitted), settings)
    return SourceCalibrations(**fitted), figures


def _figures_by_split(series: list[HeldOutSeries], calibrations: SourceCalibrations, settings: FusionSettings) -> dict:
    """Per held-out split, each calibrated source's RMSE and figures: how alike the new people are."""
    by_split: dict[str, dict] = {}
    for split in sorted({s.split for s in series}):
        chosen = [s for s in series if s.split == split]
        weights = recording_weights(chosen)
        truth = np.concatenate([s.truth_deg for s in chosen])
        lefts = [s.left_knee_deg if calibrations.left is not None else None for s in chosen]
        output = [fuse_series(s.aepm, s.thigh, settings, calibrations, left_knee_deg=k)
                  for s, k in zip(chosen, lefts, strict=True)]  # fmt: skip
        row: dict = {"n_recordings": len({s.source for s in chosen})}
        for source in ("aepm", "thigh", "fused"):
            errors = np.concatenate([getattr(o, source).mean_deg for o in output]) - truth
            var = np.concatenate([getattr(o, source).var_deg2 for o in output])
            rmse = float(np.sqrt(np.sum(weights * errors**2) / np.sum(weights)))
            row[source] = {"rmse_deg": rmse, **calibration_figures(errors, var, weights)}
        by_split[split] = row
    return by_split


def _figures(errors: np.ndarray, raw_var: np.ndarray, calibrated_var: np.ndarray, weights: np.ndarray) -> dict:
    """Held-out figures, every recording weighted alike: RMSE, and the calibration before and after."""
    return {
        "rmse_deg": float(np.sqrt(np.sum(weights * errors**2) / np.sum(weights))),
        "raw": calibration_figures(errors, raw_var, weights),
        "calibrated": calibration_figures(errors, calibrated_var, weights),
    }
