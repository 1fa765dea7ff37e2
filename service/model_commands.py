"""Commands about choosing and assembling models: ``kneestream fold-score`` (models scored on the
people of a leave-people-out fold they never trained on, the figure recipes are chosen by:
aepm/fold_score.py) and ``kneestream ensemble`` (one weights file of several seeds' models)."""

import argparse
from dataclasses import asdict
from pathlib import Path

from aepm.ensemble import save_ensemble
from aepm.fold_score import fold_errors_deg, summarise, write_report
from aepm.left_knee_bias import MODES, LeftKneeBias
from aepm.splits import N_PERSON_FOLDS
from aepm.train import DEFAULT_DATASETS, parse_datasets
from aepm.weights import load_model, sha256
from fusion.variance import BIAS_CHOICES, DEFAULT_BIAS_TAU_S, SourceCalibrations, served_left_knee_bias
from imu_pose.datasets import require_data_root


def add_left_knee_bias_flags(parser: argparse.ArgumentParser, modes: tuple[str, ...] = MODES) -> None:
    parser.add_argument("--left-knee-bias", choices=modes, help="correct the estimate by the left knee (a lever)")
    parser.add_argument("--bias-tau-s", type=float, default=DEFAULT_BIAS_TAU_S, help="its time constant (s)")
    parser.add_argument("--median", action="store_true", help="correct the samples' median, not their mean")


def left_knee_bias_of(args: argparse.Namespace) -> LeftKneeBias | None:
    if args.median and not args.left_knee_bias:
        raise ValueError("--median is the centre the left-knee correction starts from: give --left-knee-bias too")
    centre = "median" if args.median else "mean"
    return LeftKneeBias(args.left_knee_bias, args.bias_tau_s, centre=centre) if args.left_knee_bias else None


def add_served_bias_flags(parser: argparse.ArgumentParser) -> None:
    """The flags of a command that scores what the service publishes (``evaluate``)."""
    parser.add_argument(
        "--left-knee-bias", choices=(*BIAS_CHOICES, "mirror"), default="as-calibrated",
        help="correct the estimate by the left knee: as the variance calibration was fitted (the default, "
        "as the service does), none, symmetry, or mirror (offline only)",
    )  # fmt: skip
    parser.add_argument("--bias-tau-s", type=float, help="its time constant (s; default: the calibration's, else 10)")


def served_bias_of(args: argparse.Namespace, calibrations: SourceCalibrations | None) -> LeftKneeBias | None:
    if args.left_knee_bias == "mirror":
        return LeftKneeBias("mirror", DEFAULT_BIAS_TAU_S if args.bias_tau_s is None else args.bias_tau_s)
    return served_left_knee_bias(args.left_knee_bias, args.bias_tau_s, calibrations)


def _fold_score(args: argparse.Namespace) -> int:
    datasets = parse_datasets(args.datasets) if args.datasets else DEFAULT_DATASETS
    models = [load_model(path) for path in args.weights]
    bias = left_knee_bias_of(args)
    root = require_data_root(args.data)
    errors = fold_errors_deg(models, args.sensors, root, args.fold, datasets, bias, args.first_frame, args.fit_range)
    summary = summarise(errors)
    write_report(summary, args.report, fold=args.fold, sensors=args.sensors,
                 left_knee_bias=None if bias is None else asdict(bias),
                 range_fitted_on_calibration=args.fit_range, first_frame=args.first_frame,
                 weights=[{"file": p.name, "sha256": sha256(p)} for p in args.weights])  # fmt: skip
    for dataset, entry in summary.items():
        extra = "".join(f", {k[:-4]} {v:.2f}" for k, v in entry.items() if k in ("walking_deg", "running_deg"))
        print(f"{dataset}: {entry['mean_over_categories_deg']:.2f} deg over categories{extra} ({entry['files']} files)")
    return 0


def _ensemble(args: argparse.Namespace) -> int:
    save_ensemble(args.members, args.out)
    print(f"written: {args.out} ({len(args.members)} members)")
    return 0


def add_model_commands(commands: argparse._SubParsersAction) -> None:
    score = commands.add_parser("fold-score", help="score models on a leave-people-out fold they never trained on")
    score.add_argument("--weights", type=Path, nargs="+", required=True, help="one model, or an ensemble's")
    score.add_argument("--fold", type=int, required=True, choices=range(N_PERSON_FOLDS))
    score.add_argument("--sensors", default="full", choices=("full", "sparse8", "legs4"))
    score.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    score.add_argument("--datasets", help="as for train (default: all but hdm05)")
    score.add_argument("--report", type=Path, required=True, help="OUT.json")
    add_left_knee_bias_flags(score)
    score.add_argument(
        "--fit-range",
        action="store_true",
        help="map the corrected estimate by each model's range fitted on the calibration people",
    )
    score.add_argument("--first-frame", type=int, default=0,
                       help="score from this frame on (0-based; 56: as a 57-frame context model)")  # fmt: skip
    score.set_defaults(run=_fold_score)
    ensemble = commands.add_parser("ensemble", help="one weights file of models of one shape, their samples pooled")
    ensemble.add_argument("members", type=Path, nargs="+", help="best.pt files of one recipe's seeds")
    ensemble.add_argument("--out", type=Path, required=True)
    ensemble.set_defaults(run=_ensemble)
