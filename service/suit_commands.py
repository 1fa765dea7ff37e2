"""``replay --suit``, ``evaluate --suit`` and ``inspect --suit``: a recorded suit (``docs/recordings.md``)
replayed as a live suit, scored through the daemon's pipeline against a truth, or summarised."""

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path

from aepm.report import build_report, write_report
from aepm.weights import default_weights, load_model, sha256
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.presets import PRESETS
from imu_pose.readers.suit_recording import read_suit
from imu_pose.readers.truth_csv import read_truth_csv
from imu_pose.suit_inspection import summarise_suit
from service.model_commands import served_bias_of
from service.suit_evaluation import run_suit, scored
from service.suit_replay import suit_messages


def add_suit_flags(parser: argparse.ArgumentParser, truth: bool) -> None:
    """``--suit`` (and ``--truth``) on a command that otherwise reads mocap files."""
    parser.add_argument("--suit", type=Path, help="a recorded suit: its suit file (docs/recordings.md)")
    if truth:
        parser.add_argument("--truth", type=Path, help="with --suit: a CSV of t_s and right_knee_flexion_deg")


def suit_replay_messages(args: argparse.Namespace) -> list:
    """The messages of ``replay --suit``, read and checked before any daemon is waited for."""
    if args.mocap:
        raise ValueError("replay takes mocap files or --suit, not both")
    recording = read_suit(args.suit)
    truth = read_truth_csv(args.truth) if args.truth else None
    return suit_messages(args.device, recording, args.samples_per_message, truth)


def evaluate_suit(args: argparse.Namespace) -> int:
    if args.data:
        raise ValueError("evaluate takes mocap files or --suit, not both")
    if args.truth is None:
        raise ValueError("evaluate --suit needs --truth (a CSV of t_s and right_knee_flexion_deg)")
    if args.sensors == "paper":
        raise ValueError("evaluate --suit needs a sensor preset (full, sparse8 or legs4), not paper")
    recording, truth = read_suit(args.suit), read_truth_csv(args.truth)
    missing = [s for s in PRESETS[args.sensors].segments if s not in recording.streams]
    if missing:
        raise ValueError(f"{args.suit}: the {args.sensors} preset needs a sensor on {', '.join(missing)}")
    weights = args.weights or default_weights(args.sensors)
    thigh_path = args.thigh_weights or default_thigh_weights()
    calibration_path, calibrations = calibrations_for(weights, thigh_path, args.calibration)
    bias = served_bias_of(args, calibrations)
    run = run_suit(recording, args.sensors, load_model(weights), ThighEstimator(load_thigh(thigh_path)),
                   calibrations if args.variance == "calibrated" else None, left_knee_bias=bias)  # fmt: skip
    scores, frames = scored(run, args.estimator, truth)
    report = build_report({str(args.suit): ("suit", scores)}, estimator=args.estimator, sensors=args.sensors,
                          input="suit", weights={"path": str(weights), "sha256": sha256(weights)})  # fmt: skip
    front = run.pipeline.front if run.pipeline else None
    report["thigh_weights"] = {"path": str(thigh_path), "sha256": sha256(thigh_path)}
    report["variance"] = {"calibration": None if calibration_path is None else str(calibration_path)}
    report["frames"] = frames
    report["left_knee_bias"] = None if bias is None else asdict(bias)
    report["calibration"] = {
        "protocol": recording.suit.calibration, "refused": run.refusals,
        "facing_deg": None if front is None or front.calibration is None else
        math.degrees(front.calibration.facing_rad),
        "stand_walk": None if front is None or front.spans is None else
        {"still_s": list(front.spans.still_s), "walk_s": list(front.spans.walk_s), "turn_deg": front.spans.turn_deg},
    }  # fmt: skip
    args.report.parent.mkdir(parents=True, exist_ok=True)
    write_report(report, args.report)
    overall = report["overall"]
    print(f"{args.suit}: {args.estimator} flexion RMSE {overall['mean_rmse_deg']:.2f} deg over {frames['scored']} "
          f"frames, ±2σ coverage {overall['coverage_2sigma']:.2f}, ok {frames['status_share']['ok']:.0%}, "
          f"{frames['before_first_estimate']} frames before the first estimate")  # fmt: skip
    return 0


def inspect_suit(args: argparse.Namespace) -> int:
    summary = summarise_suit(read_suit(args.suit))
    print(json.dumps(summary.as_dict(), indent=2) if args.json else summary.as_text())
    return 0
