"""Commands of the fusion stage: ``train-thigh`` (the thigh-only estimator) and ``fit-variance``
(each source's variance recalibration on held-out recordings: the validation split, or the
calibration split with the fold split through fold models)."""

import argparse
import json
from dataclasses import asdict, replace
from pathlib import Path

from aepm.train import DEFAULT_DATASETS, parse_datasets
from aepm.weights import default_weights, load_model, sha256
from fusion.fit_variance import collect_held_out, fit_from_series, with_fitted_range
from fusion.thigh_training import ThighTrainSettings, load_thigh, train_thigh
from fusion.variance import save_calibrations
from fusion.weights import default_calibrations, default_thigh_weights
from imu_pose.datasets import require_data_root
from imu_pose.noise import NOISE_PROFILES
from service.model_commands import add_left_knee_bias_flags, left_knee_bias_of

_THIGH_DEFAULTS = ThighTrainSettings()


def _data_root(args: argparse.Namespace) -> Path:
    return require_data_root(args.data)


def _train_thigh(args: argparse.Namespace) -> int:
    datasets = parse_datasets(args.datasets) if args.datasets else DEFAULT_DATASETS
    settings = ThighTrainSettings(data_root=str(_data_root(args)), run_dir=str(args.run_dir), seed=args.seed,
                                  steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                                  hold_out_calibration=args.hold_out_calibration,
                                  hold_out_fold=args.hold_out_fold, leave_out_fold=args.leave_out_fold,
                                  datasets=datasets)  # fmt: skip
    print(json.dumps(train_thigh(settings), indent=2))
    return 0


def _fit_variance(args: argparse.Namespace) -> int:
    aepm_path = args.weights or default_weights(args.sensors)
    thigh_path = args.thigh_weights or default_thigh_weights()
    if args.fold_weights and args.split != "calibration":
        raise ValueError("--fold-weights add the fold split to the calibration split: use --split calibration")
    if args.fold_people is not None and not args.fold_weights:
        raise ValueError("--fold-people K reads person fold K through fold models: give --fold-weights too")
    data_root, noise = _data_root(args), NOISE_PROFILES[args.noise]
    # every model loads before the minutes of collecting: a bad path fails at once
    models = {args.split: (load_model(aepm_path), load_thigh(thigh_path))}
    if args.fold_weights:
        models["fold"] = (load_model(args.fold_weights[0]), load_thigh(args.fold_weights[1]))
    bias = left_knee_bias_of(args)
    if args.fit_range and bias is None:
        raise ValueError("--fit-range maps the left-knee corrected estimate: give --left-knee-bias symmetry too")
    held_out = []
    for split, (model, thigh) in models.items():
        people = args.fold_people if split == "fold" else None
        held_out += collect_held_out(model, thigh, args.sensors, data_root, noise, args.seed, split, bias, people)
    if args.fit_range:
        held_out, bias = with_fitted_range(held_out, bias, args.split)
    calibrations, figures = fit_from_series(held_out, posture=args.posture, left_stride=args.left_stride,
                                            weigh_people=args.weigh_people)  # fmt: skip
    calibrations = replace(calibrations, left_knee_bias=bias)  # the correction the fit saw, on the file
    out = args.out or default_calibrations(args.sensors)
    record = {
        "command": f"kneestream fit-variance --sensors {args.sensors} --split {args.split} --noise {args.noise} "
                   f"--seed {args.seed}" + (f" --weights {args.weights}" if args.weights else "")
                   + (f" --fold-weights {' '.join(map(str, args.fold_weights))}" if args.fold_weights else "")
                   + (f" --fold-people {args.fold_people}" if args.fold_people is not None else "")
                   + (f" --left-knee-bias {bias.mode} --bias-tau-s {bias.tau_s:g}" if bias else "")
                   + (" --median" if bias and bias.centre == "median" else "")
                   + (" --fit-range" if args.fit_range else "")
                   + (" --posture" if args.posture else "")
                   + (" --left-stride" if args.left_stride else "")
                   + (" --weigh-people" if args.weigh_people else "")
                   + (f" --out {out}" if args.out else ""),
        "split": args.split, "inputs": ["angles", "imu"],
        "aepm_weights": {"path": Path(aepm_path).name, "sha256": sha256(aepm_path)},
        "thigh_weights": {"path": Path(thigh_path).name, "sha256": sha256(thigh_path)},
        "fold_weights": {
            source: {"path": Path(path).name, "sha256": sha256(path)}
            for source, path in zip(("aepm", "thigh"), args.fold_weights, strict=True)
        } if args.fold_weights else None,
        "held_out": figures,
    }  # fmt: skip
    save_calibrations(calibrations, record, out)
    print(json.dumps({"calibrations": {s: asdict(calibrations.of(s)) for s in ("aepm", "thigh", "fused")},
                      "held_out": figures}, indent=2))  # fmt: skip
    print(f"written: {out.name}")
    return 0


def add_hold_out_flag(parser: argparse.ArgumentParser) -> None:
    """``--hold-out-calibration`` and ``--hold-out-fold``, for every command that trains a model."""
    parser.add_argument(
        "--hold-out-calibration",
        action="store_true",
        help="leave the calibration split's subjects (Human3.6M S11, CMU 16) out of training",
    )
    parser.add_argument(
        "--hold-out-fold",
        action="store_true",
        help="train a fold model: the calibration and the fold split's subjects (Human3.6M S11, S1, CMU 16) out",
    )


def add_datasets_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--datasets",
        help="shared-data folders to read through aepm/splits.toml (default: all but hdm05, whose knees are "
        "in doubt; the paper preset reads h36m): all, shipped (the shipped models' h36m,cmu_expmap,cmu_bvh,"
        "bandai1) or names, comma-separated",
    )


def add_fusion_commands(commands: argparse._SubParsersAction) -> None:
    thigh = commands.add_parser("train-thigh", help="train the thigh-only knee estimator")
    thigh.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    thigh.add_argument("--run-dir", type=Path, default=Path(_THIGH_DEFAULTS.run_dir))
    thigh.add_argument("--seed", type=int, default=_THIGH_DEFAULTS.seed)
    thigh.add_argument("--steps", type=int, default=_THIGH_DEFAULTS.steps)
    thigh.add_argument("--batch-size", type=int, default=_THIGH_DEFAULTS.batch_size)
    thigh.add_argument("--lr", type=float, default=_THIGH_DEFAULTS.lr)
    add_hold_out_flag(thigh)
    thigh.add_argument("--leave-out-fold", type=int, metavar="K", choices=(0, 1, 2),
                       help="leave person fold K's people out too (aepm/splits.toml person_folds)")  # fmt: skip
    add_datasets_flag(thigh)
    thigh.set_defaults(run=_train_thigh)

    fit = commands.add_parser("fit-variance", help="recalibrate each source's variance on held-out recordings")
    fit.add_argument("--sensors", default="full", choices=("full", "sparse8", "legs4"))
    fit.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    fit.add_argument("--weights", type=Path, help="AEPM weights (default: the shipped model of the preset)")
    fit.add_argument("--thigh-weights", type=Path, help="default: the shipped thigh estimator")
    fit.add_argument("--noise", default="mems", choices=tuple(NOISE_PROFILES), help="IMU noise of the imu input")
    fit.add_argument("--seed", type=int, default=0, help="sensor mounting and noise seed of the imu input")
    fit.add_argument(
        "--split", default="validation", choices=("validation", "calibration"),
        help="held-out recordings to fit on: calibration only for a model trained with --hold-out-calibration",
    )  # fmt: skip
    fit.add_argument(
        "--fold-weights", type=Path, nargs=2, metavar=("AEPM", "THIGH"),
        help="fold models (trained with --hold-out-fold): their errors on the fold split join the fit",
    )  # fmt: skip
    fit.add_argument(
        "--fold-people", type=int, metavar="K", choices=(0, 1, 2),
        help="the fold models' series are person fold K's recordings (models trained with --leave-out-fold K) "
        "instead of the fold split's",
    )  # fmt: skip
    add_left_knee_bias_flags(fit, modes=("symmetry",))
    fit.add_argument("--fit-range", action="store_true", help="fit the corrected estimate's range map there too")
    fit.add_argument(
        "--posture", action="store_true",
        help="each variance reads its source's own estimate and whether the thigh moves as in gait too",
    )  # fmt: skip
    fit.add_argument(
        "--left-stride", action="store_true",
        help="fit the left knee half a stride earlier as a third source (fusion/left_stride.py) too",
    )  # fmt: skip
    fit.add_argument(
        "--weigh-people", action="store_true",
        help="the fit weighs every person alike (every recording alike within a person), not every recording",
    )  # fmt: skip
    fit.add_argument("--out", type=Path, help="default: fusion/weights/variance-<sensors>.json")
    fit.set_defaults(run=_fit_variance)
