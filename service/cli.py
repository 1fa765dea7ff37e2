"""The ``kneestream`` command line.

Every command fails with one line on standard error (``kneestream: error: ...``) and exit code 2
on a bad file or flag, never with a traceback.
"""

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from aepm.attention import knee_attention, write_attention
from aepm.evaluate import estimate_track, from_frame, score
from aepm.left_knee_bias import left_knee_flexion_deg, with_left_knee_bias
from aepm.report import build_report, figure_name, markdown_table, plot_track, write_report
from aepm.train import DEFAULT_DATASETS, TrainSettings, parse_datasets, train
from aepm.weights import default_weights, load_model, sha256
from aepm.windows import MODEL_RATE_HZ, TokenTrack, track_from_file, track_from_imu
from fusion.figure import plot_fusion
from fusion.kalman import FusionSettings
from fusion.offline import estimator_track, thigh_series
from fusion.thigh_training import load_thigh
from fusion.variance import SourceCalibrations
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.broad import benchmark
from imu_pose.broad import table as orientation_table
from imu_pose.datasets import describe, require_data_root
from imu_pose.errors import MotionFileError
from imu_pose.inspection import summarise
from imu_pose.noise import NOISE_PROFILES
from imu_pose.orientation import OrientationSettings
from imu_pose.recording import FORMATS, load_recording
from imu_pose.rig import BUILTIN_RIGS
from service.cockpit import add_cockpit_commands
from service.commands import add_commands
from service.demo import run_demo
from service.fusion_commands import add_datasets_flag, add_fusion_commands, add_hold_out_flag
from service.model_commands import add_model_commands, add_served_bias_flags, served_bias_of
from service.recording.commands import add_evaluate_flags, evaluate_recording, inspect_recording, is_recording
from service.rig_command import add_rig_commands
from service.suit_commands import add_suit_flags, evaluate_suit, inspect_suit

_TRAIN_DEFAULTS = TrainSettings()
_RIG_HELP = f"BVH or AMC rig: a built-in name ({', '.join(BUILTIN_RIGS)}) or a mapping file"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, as every other failure
        self.exit(2, f"kneestream: error: {message} (see kneestream {self.prog.split()[-1]} --help)\n")


def _inspect(args: argparse.Namespace) -> int:
    if args.suit:
        return inspect_suit(args)
    if args.file is not None and is_recording(args.file):
        return inspect_recording(args)
    _need_format(args, [args.file] if args.file else [])
    known = describe(args.file)
    rate_hz = known.rate_hz if known else None
    recording = load_recording(args.file, args.format, args.rig, rate_hz=rate_hz, asf=args.asf)
    summary = summarise(recording)
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2))
    else:
        print(summary.as_text())
    return 1 if summary.warnings else 0  # read, but its posture is no body's: the mapping looks wrong


def _train(args: argparse.Namespace) -> int:
    data_root = require_data_root(args.data)
    if not 0.0 <= args.ema < 1.0:
        raise ValueError(f"--ema is a decay per step, at least 0 and below 1, not {args.ema}")
    if not 0.0 <= args.mirror <= 1.0:
        raise ValueError(f"--mirror is a share of windows, between 0 and 1, not {args.mirror}")
    if not 0.0 <= args.drop_path < 1.0:
        raise ValueError(f"--drop-path is a probability, at least 0 and below 1, not {args.drop_path}")
    if not 0 <= args.flexion_balance <= 1:
        raise ValueError(f"--flexion-balance is a power between 0 and 1, not {args.flexion_balance}")
    if not 0 <= args.person_balance <= 1:
        raise ValueError(f"--person-balance is a power between 0 and 1, not {args.person_balance}")
    if args.embed_dim <= 0 or args.embed_dim % _TRAIN_DEFAULTS.n_heads:
        raise ValueError(
            f"--embed-dim is a width divisible by the {_TRAIN_DEFAULTS.n_heads} heads, not {args.embed_dim}"
        )
    if args.budget_minutes < 0:
        raise ValueError(f"--budget-minutes is a training time, at least 0, not {args.budget_minutes}")
    if not args.perturb_scale > 0:
        raise ValueError(f"--perturb-scale is a positive factor of the IMU-like errors, not {args.perturb_scale}")
    run_dir = args.run_dir or Path("runs") / args.sensors
    if args.fresh:
        for name in ("checkpoint.pt", "best.pt", "metrics.jsonl", "summary.json"):
            (run_dir / name).unlink(missing_ok=True)
    settings = TrainSettings(
        preset=args.sensors, data_root=str(data_root), run_dir=str(run_dir), seed=args.seed,
        batch_size=args.batch_size, lr=args.lr, max_epochs=args.epochs, windows_per_epoch=args.windows_per_epoch,
        stage_two_epoch=args.stage_two_epoch, patience=args.patience, threads=args.threads,
        max_minutes=args.max_minutes, perturb_inputs=args.sensors != "paper" if args.perturb is None else args.perturb,
        budget_minutes=args.budget_minutes,
        mirror_probability=args.mirror, hold_out_calibration=args.hold_out_calibration,
        hold_out_fold=args.hold_out_fold, ema_decay=args.ema, drop_path=args.drop_path,
        temporal_span=args.temporal_span, sequence_frames=args.sequence_frames,
        early_frame_weight=args.early_frame_weight, datasets=_datasets(args),
        leave_out_fold=args.leave_out_fold, window_frames=args.window_frames, point_estimate=args.point_estimate,
        flexion_balance=args.flexion_balance, embed_dim=args.embed_dim, perturb_scale=args.perturb_scale,
        person_balance=args.person_balance,
    )  # fmt: skip
    summary = train(settings)
    print(json.dumps(summary, indent=2))
    return 0


def _datasets(args: argparse.Namespace) -> tuple[str, ...]:
    """``--datasets``, else DEFAULT_DATASETS for the sensor presets (the paper preset: Human3.6M)."""
    if args.datasets is None:
        return () if args.sensors == "paper" else DEFAULT_DATASETS
    return parse_datasets(args.datasets)


def _expand(data: list[Path], format: str) -> list[Path]:
    marker = {"h36m": ".txt", "cmu-expmap": ".txt", "bvh": ".bvh", "amc": ".amc"}[format]
    files: list[Path] = []
    for item in data:
        if item.is_dir():
            found = sorted(p for p in item.rglob("*") if p.is_file() and marker in p.name)
            if not found:
                raise ValueError(f"{item}: no {format} files in this folder")
            files += found
        else:
            files.append(item)
    return files


def _track(path: Path, args: argparse.Namespace) -> TokenTrack:
    """A recording's tokens for ``args.sensors``: shared-data files bring their own rig and rate."""
    known = describe(path)
    file = known if known and known.format == args.format and args.rig is None else None
    fmt = None if file else args.format
    if getattr(args, "input", "angles") == "imu":
        return track_from_imu(file or path, args.sensors, NOISE_PROFILES[args.noise], args.seed, fmt, args.rig)
    return track_from_file(file or path, args.sensors, fmt, rig=args.rig)


def _need_format(args: argparse.Namespace, files: list[Path]) -> None:
    """Mocap commands take files and ``--format``; ``--suit`` (a recorded suit) or a session.mcap
    (``--recording`` for evaluate) replaces both."""
    if not files or args.format is None:
        what = "--format" if files else "a recording and --format"
        raise ValueError(f"the following arguments are required: {what} (or --suit, or a session.mcap)")


def _evaluate(args: argparse.Namespace) -> int:
    if args.recording:
        return evaluate_recording(args)
    if args.suit:
        return evaluate_suit(args)
    _need_format(args, args.data)
    if args.estimator != "aepm" and args.sensors == "paper":
        raise ValueError(f"--estimator {args.estimator} needs a sensor preset (full, sparse8 or legs4), not paper")
    weights = args.weights or default_weights(args.sensors)
    model = load_model(weights)
    thigh_path = args.thigh_weights or default_thigh_weights()
    found_path, found = (None, None) if args.sensors == "paper" else calibrations_for(weights, thigh_path,
                                                                                        args.calibration)  # fmt: skip
    # the correction the service publishes with these weights (their calibration's), or the one asked for
    if (bias := served_bias_of(args, found)) is not None and args.sensors == "paper":
        raise ValueError("--left-knee-bias needs a sensor preset (full, sparse8 or legs4), not paper")
    calibration_path, calibrations = (found_path, found) if args.variance == "calibrated" else (None, None)
    if args.variance == "calibrated" and args.sensors != "paper" and calibrations is None:
        print(f"kneestream: no variance calibration fitted for {Path(weights).name}: the sources' own variances",
              file=sys.stderr)  # fmt: skip
    calibrations = calibrations or SourceCalibrations()
    thigh = load_thigh(thigh_path) if args.estimator != "aepm" or calibration_path else None
    results, figures, nis = {}, args.figures or args.report.with_suffix(""), []
    figures.mkdir(parents=True, exist_ok=True)
    for path in _expand(args.data, args.format):
        track = _track(path, args)
        aepm = estimate_track(model, track, args.sensors)
        if bias is not None:
            aepm = with_left_knee_bias(model, track, args.sensors, aepm, bias)
        thigh_raw = thigh_series(thigh, track, model.config.n_frames) if thigh else None
        left_knee_deg = None
        if calibrations.left is not None:  # the left-stride source reads the measured left knee
            left_knee_deg = left_knee_flexion_deg(track, args.sensors)[model.config.n_frames - 1 :]
        estimate, fused = estimator_track(args.estimator, aepm, thigh_raw, FusionSettings(), calibrations,
                                          left_knee_deg)  # fmt: skip
        scores = score(from_frame(estimate, args.first_frame, model.config.n_frames)).as_dict()
        if fused is not None:
            scores["mean_nis"] = fused.counters.mean_nis
            nis.append(fused.counters.mean_nis)
        results[str(path)] = (track.category, scores)
        title = f"{path.name}: {args.estimator} mean RMSE {scores['mean_rmse_deg']:.2f} deg"
        if fused is None:
            plot_track(estimate, MODEL_RATE_HZ, title, figures / figure_name(str(path)))
        else:
            plot_fusion(estimate.truth_deg, fused, MODEL_RATE_HZ, title, figures / figure_name(str(path)))
        print(
            f"{path}: mean RMSE {scores['mean_rmse_deg']:.2f} deg, best {scores['best_rmse_deg']:.2f}",
            file=sys.stderr,
        )
    report = build_report(
        results, estimator=args.estimator, sensors=args.sensors, input=args.input,
        weights={"path": str(weights), "sha256": sha256(weights)},
    )  # fmt: skip
    report["first_frame"] = max(args.first_frame, model.config.n_frames - 1)
    if thigh:
        report["thigh_weights"] = {"path": str(thigh_path), "sha256": sha256(thigh_path)}
    report["variance"] = {"calibration": None if calibration_path is None else str(calibration_path)}
    report["left_knee_bias"] = None if bias is None else asdict(bias)
    if nis:
        report["mean_nis"] = float(np.mean(nis))
    write_report(report, args.report)
    print(markdown_table(report))
    return 0


def _attention(args: argparse.Namespace) -> int:
    model = load_model(args.weights or default_weights(args.sensors))
    for path in args.files:
        track = _track(path, args)
        json_path, png_path = write_attention(knee_attention(model, track), args.sensors, str(path), args.out)
        print(f"{path}: {json_path}, {png_path}")
    return 0


def _orientation(args: argparse.Namespace) -> int:
    report = benchmark(args.files, OrientationSettings())
    if args.report:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(json.dumps(report, indent=2))
    print("9-axis orientation RMSE (deg) over the motion phases")
    print(orientation_table(report))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kneestream", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    inspect = commands.add_parser("inspect", help="what a recording holds: rate, frames, segments, knee range")
    inspect.add_argument("file", type=Path, nargs="?", help="a mocap file, or a session.mcap")
    inspect.add_argument("--format", choices=FORMATS, help="the mocap file's format")
    add_suit_flags(inspect, truth=False)
    inspect.add_argument("--rig", help=_RIG_HELP)
    inspect.add_argument("--asf", type=Path, help="an AMC's skeleton file (default: the ASF beside it)")
    inspect.add_argument("--json", action="store_true", help="print the summary as JSON")
    inspect.set_defaults(run=_inspect)

    fit = commands.add_parser("train", help="train AEPM for a sensor preset (resumes a run it finds)")
    fit.add_argument("--sensors", default="paper", choices=("paper", "full", "sparse8", "legs4"))
    fit.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    fit.add_argument("--run-dir", type=Path, help="checkpoints and metrics (default: runs/<sensors>)")
    fit.add_argument("--seed", type=int, default=_TRAIN_DEFAULTS.seed)
    fit.add_argument("--batch-size", type=int, default=_TRAIN_DEFAULTS.batch_size)
    fit.add_argument("--lr", type=float, default=_TRAIN_DEFAULTS.lr)
    fit.add_argument("--epochs", type=int, default=_TRAIN_DEFAULTS.max_epochs, help="at most this many")
    fit.add_argument("--windows-per-epoch", type=int, default=_TRAIN_DEFAULTS.windows_per_epoch)
    fit.add_argument("--stage-two-epoch", type=int, default=_TRAIN_DEFAULTS.stage_two_epoch)
    fit.add_argument("--patience", type=int, default=_TRAIN_DEFAULTS.patience)
    fit.add_argument("--threads", type=int, default=_TRAIN_DEFAULTS.threads)
    fit.add_argument("--max-minutes", type=float, default=0.0, help="stop (resumably) after this long")
    fit.add_argument(
        "--budget-minutes", type=float, default=0.0,
        help="stop for good at the end of the epoch after which the next (as long as the last) would pass "
        "this much training wall time, summed over sessions (0: none)",
    )  # fmt: skip
    fit.add_argument("--fresh", action="store_true", help="start over instead of resuming")
    fit.add_argument("--mirror", type=float, default=0.0, help="share of windows mirrored left for right (0-1)")
    fit.add_argument(
        "--ema",
        type=float,
        default=_TRAIN_DEFAULTS.ema_decay,
        help="decay per step of the weights' moving average that is validated and kept (0: none)",
    )
    fit.add_argument(
        "--drop-path", type=float, default=_TRAIN_DEFAULTS.drop_path,
        help="stochastic depth at the last layer, linear from 0 (the paper's 0.2; default 0)",
    )  # fmt: skip
    fit.add_argument(
        "--temporal-span", type=int, default=_TRAIN_DEFAULTS.temporal_span,
        help="frames each temporal layer attends to, with relative positions (0: the paper's whole window)",
    )  # fmt: skip
    fit.add_argument(
        "--sequence-frames", type=int, default=_TRAIN_DEFAULTS.sequence_frames,
        help="train a span model on sequences this long, every frame past the first window a window's "
        "last (--batch-size then counts sequences); 0: on windows",
    )  # fmt: skip
    fit.add_argument(
        "--early-frame-weight", type=float, default=_TRAIN_DEFAULTS.early_frame_weight,
        help="loss weight of a sequence's first frames, which see less than a window behind them",
    )  # fmt: skip
    fit.add_argument(
        "--perturb", action=argparse.BooleanOptionalAction, default=None,
        help="IMU-like input errors (default: on for the sensor presets, off for paper)",
    )  # fmt: skip
    fit.add_argument(
        "--perturb-scale", type=float, default=_TRAIN_DEFAULTS.perturb_scale,
        help="each window's input errors are the mems profile's times a factor drawn from [0, this]",
    )  # fmt: skip
    fit.add_argument(
        "--window-frames", type=int, default=_TRAIN_DEFAULTS.window_frames,
        help="frames of context per estimate (25: the paper's 0.5 s; a span model's depth·(span-1)+1)",
    )  # fmt: skip
    fit.add_argument(
        "--point-estimate", action="store_true",
        help="publish the mean decoder's output, trained for accuracy, with the variance trained by likelihood",
    )  # fmt: skip
    fit.add_argument(
        "--flexion-balance", type=float, default=_TRAIN_DEFAULTS.flexion_balance,
        help="weigh each frame's error by the rarity of its true knee flexion in the training frames: "
        "(smoothed density) ** -P (0: none; aepm/flexion_balance.py)",
    )  # fmt: skip
    fit.add_argument(
        "--person-balance", type=float, default=_TRAIN_DEFAULTS.person_balance,
        help="draw each training window with probability ∝ (its person's windows) ** -P, so that no one "
        "person fills the epochs (0: every window alike; aepm/person_balance.py)",
    )  # fmt: skip
    fit.add_argument(
        "--embed-dim", type=int, default=_TRAIN_DEFAULTS.embed_dim,
        help="width of each token's features (the paper's 32); wider trains slower and weighs more",
    )  # fmt: skip
    fit.add_argument(
        "--leave-out-fold", type=int, default=-1, choices=(-1, 0, 1, 2),
        help="a person fold (aepm/splits.toml person_folds) whose people never train; -1: none",
    )  # fmt: skip
    add_hold_out_flag(fit)
    add_datasets_flag(fit)
    fit.set_defaults(run=_train)

    evaluate = commands.add_parser("evaluate", help="score a model on recordings (last-frame protocol)")
    evaluate.add_argument("data", nargs="*", type=Path, help="files or folders")
    evaluate.add_argument("--format", choices=FORMATS)
    add_suit_flags(evaluate, truth=True)
    evaluate.add_argument("--rig", help=_RIG_HELP)
    evaluate.add_argument(
        "--input", default="angles", choices=("angles", "imu"), help="mocap joint angles, or synthetic IMUs"
    )
    evaluate.add_argument("--noise", default="mems", choices=tuple(NOISE_PROFILES), help="IMU noise (--input imu)")
    evaluate.add_argument("--seed", type=int, default=0, help="sensor mounting and noise seed (--input imu)")
    evaluate.add_argument("--estimator", default="aepm", choices=("aepm", "thigh", "fused"))
    evaluate.add_argument("--thigh-weights", type=Path, help="default: the shipped thigh-only estimator")
    evaluate.add_argument(
        "--variance", default="calibrated", choices=("calibrated", "raw"),
        help="the published, recalibrated variances, or each source's own",
    )  # fmt: skip
    evaluate.add_argument("--calibration", type=Path, help="default: fusion/weights/variance-<sensors>.json")
    evaluate.add_argument("--sensors", default="paper", choices=("paper", "full", "sparse8", "legs4"))
    evaluate.add_argument("--weights", type=Path, help="default: the shipped model of the preset")
    evaluate.add_argument("--report", type=Path, required=True, help="OUT.json (a .md table goes beside it)")
    evaluate.add_argument("--figures", type=Path, help="folder for the per-file PNGs (default: beside the report)")
    evaluate.add_argument(
        "--first-frame", type=int, default=0,
        help="score from this frame on (0-based; 56: the frames a 57-frame model scores), to compare windows",
    )  # fmt: skip
    add_evaluate_flags(evaluate)
    add_served_bias_flags(evaluate)
    evaluate.set_defaults(run=_evaluate)

    attention = commands.add_parser("attention", help="where the masked knee looks: spatial attention per layer")
    attention.add_argument("files", nargs="+", type=Path)
    attention.add_argument("--format", required=True, choices=FORMATS)
    attention.add_argument("--rig", help=_RIG_HELP)
    attention.add_argument("--sensors", default="paper", choices=("paper", "full", "sparse8", "legs4"))
    attention.add_argument("--weights", type=Path, help="default: the shipped model of the preset")
    attention.add_argument("--out", type=Path, default=Path("attention"), help="folder for JSON and PNG")
    attention.set_defaults(run=_attention)

    orientation = commands.add_parser("orientation", help="front-end accuracy on BROAD trials (.mat)")
    orientation.add_argument("files", nargs="+", type=Path)
    orientation.add_argument("--report", type=Path, help="OUT.json")
    orientation.set_defaults(run=_orientation)

    demo = commands.add_parser("demo", help="the live service on this machine: serve, replay a walk, listen")
    demo.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    demo.add_argument("--recording", type=Path, help="a walk of your own (BVH or Human3.6M exp-map)")
    demo.add_argument("--speed", type=float, default=2.0, help="replay speed (1: real time)")
    demo.add_argument("--out", type=Path, default=Path("demo-output"), help="where the figure and log go")
    demo.set_defaults(run=lambda a: run_demo(a.data, a.out, a.recording, a.speed))
    add_commands(commands, FORMATS)
    add_fusion_commands(commands)
    add_rig_commands(commands)
    add_model_commands(commands)
    add_cockpit_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (MotionFileError, ValueError, KeyError, OSError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"kneestream: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
