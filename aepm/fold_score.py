"""Scores of a model on the people of one leave-people-out fold: the figures recipes are chosen by.

A fold model (``kneestream train --leave-out-fold K``) never trained on fold K's people; this
scores its mean estimate of the right-knee flexion on them with the last-frame protocol, from the
recordings' joint angles (the IMU front end adds about 0.1 deg on Human3.6M, docs/results). Every
recording weighs alike within its category, every category alike within its dataset, as the S5
tables do: a dataset's figure is the mean over its categories of the mean RMSE of their files.
"""

import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from aepm.evaluate import estimate_track
from aepm.left_knee_bias import LeftKneeBias, corrected_right_deg, fit_range
from aepm.model import AEPM
from aepm.splits import DatasetFile, person_fold_files, split_files
from aepm.windows import TokenTrack, track_from_file


def range_fitted(model: AEPM, preset: str, data_root: str | Path, datasets: tuple[str, ...],
                 bias: LeftKneeBias) -> LeftKneeBias:  # fmt: skip
    """``bias`` with the range map fitted on the calibration split's recordings (people a fold
    model never trained on, as a shipped model never does), from their joint angles."""
    corrected, truth = [], []
    for file in split_files(data_root, "calibration", datasets):
        track = track_from_file(file, preset)
        if len(track.tokens) >= model.config.n_frames:
            with torch.no_grad():
                estimate = estimate_track(model, track, preset)
            corrected.append(corrected_right_deg(model, track, preset, bias.centre_deg(estimate), bias))
            truth.append(estimate.truth_deg)
    slope, offset = fit_range(corrected, truth)
    return replace(bias, range_slope=slope, range_offset_deg=offset)


def fold_errors_deg(
    models: list[AEPM],
    preset: str,
    data_root: str | Path,
    fold: int,
    datasets: tuple[str, ...],
    left_knee_bias: LeftKneeBias | None = None,
    first_frame: int = 0,
    fit_range_on_calibration: bool = False,
) -> dict[str, dict[str, list[float]]]:
    """Per dataset and category, the flexion RMSE (deg) of each of fold ``fold``'s recordings; with
    several models (an ensemble) their mean estimates are averaged; with ``left_knee_bias`` each
    model's estimate is corrected by the wearer's left knee (aepm/left_knee_bias.py), and with
    ``fit_range_on_calibration`` mapped by each model's range fitted on the calibration people.
    Frames before ``first_frame`` (and before the longest context's first) are not scored: models
    of different context compare on the same frames (a short CMU walk loses a third of its frames
    to 57)."""
    if fit_range_on_calibration and left_knee_bias is None:
        raise ValueError("the range map (--fit-range) maps the left-knee corrected estimate: give --left-knee-bias")
    biases = [
        range_fitted(m, preset, data_root, datasets, left_knee_bias) if fit_range_on_calibration else left_knee_bias
        for m in models
    ]
    errors: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for file, _, error in fold_frame_errors_deg(models, preset, data_root, fold, datasets, biases, first_frame):
        errors[file.dataset][file.category].append(float(np.sqrt(np.mean(error**2))))
    return errors


def fold_frame_errors_deg(
    models: list[AEPM],
    preset: str,
    data_root: str | Path,
    fold: int,
    datasets: tuple[str, ...],
    biases: list[LeftKneeBias | None],
    first_frame: int = 0,
) -> Iterator[tuple[DatasetFile, TokenTrack, np.ndarray]]:
    """Each of fold ``fold``'s recordings, its track and the (F',) error of the models' averaged
    mean estimates (each corrected by its ``biases`` entry where one is given), from frame
    ``max(first_frame, longest context - 1)`` of the track on; recordings shorter are skipped."""
    for file in person_fold_files(data_root, fold, datasets):
        track = track_from_file(file, preset)
        if any(len(track.tokens) < max(m.config.n_frames, first_frame + 1) for m in models):
            continue
        # Models of different context score different first frames: all from the longest's first.
        first = max(first_frame + 1, *(m.config.n_frames for m in models))
        with torch.no_grad():
            estimates = [(m, estimate_track(m, track, preset), first - m.config.n_frames) for m in models]
        truth = estimates[0][1].truth_deg[estimates[0][2] :]
        means = [
            e.mean_deg if bias is None else corrected_right_deg(m, track, preset, bias.centre_deg(e), bias)
            for (m, e, _), bias in zip(estimates, biases, strict=True)
        ]
        error = np.mean([mean[skip:] for mean, (_, _, skip) in zip(means, estimates, strict=True)], axis=0) - truth
        yield file, track, error


def summarise(errors: dict[str, dict[str, list[float]]]) -> dict:
    """Per dataset: the mean over categories, the walking and running categories where present,
    and the per-category means."""
    summary: dict[str, dict] = {}
    for dataset, by_category in sorted(errors.items()):
        categories = {c: float(np.mean(v)) for c, v in sorted(by_category.items())}
        entry: dict = {"mean_over_categories_deg": float(np.mean(list(categories.values())))}
        for name in ("walking", "running"):
            matching = [v for c, v in categories.items() if name in c and "together" not in c and "dog" not in c]
            if matching:
                entry[f"{name}_deg"] = float(np.mean(matching))
        entry["files"] = sum(len(v) for v in by_category.values())
        entry["categories"] = categories
        summary[dataset] = entry
    return summary


def write_report(summary: dict, out: Path, **context: object) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({**context, "datasets": summary}, indent=2) + "\n")
