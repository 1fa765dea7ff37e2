"""The recording's command line: ``record``, ``serve --record``, and the ``.mcap`` side of
``replay``, ``inspect`` and ``evaluate --recording``."""

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path

import zenoh

from aepm.left_knee_bias import bias_from_record
from aepm.weights import default_weights, load_model, sha256
from fusion.thigh_training import load_thigh
from fusion.weights import calibrations_for, default_thigh_weights
from service.recording.reader import Recording
from service.recording.recorder import Destination, Recorder
from service.recording.rerun import against_live, read_session, rerun, score
from service.recording.schemas import IMU, TRUTH
from service.recording.session_file import Rotation
from service.recording.summary import as_text, summarise
from service.replay import ReplayMessage
from service.settings import DEFAULT_LISTEN
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

RECORDING_SUFFIX = ".mcap"


def is_recording(path: Path) -> bool:
    return path.suffix == RECORDING_SUFFIX


def add_rotation_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--record-max-mb", type=float, default=512.0, help="a new file past this size (MB)")
    parser.add_argument("--record-max-minutes", type=float, default=60.0, help="a new file past this age")


def _rotation(args: argparse.Namespace) -> Rotation:
    if args.record_max_mb <= 0 or args.record_max_minutes <= 0:
        raise ValueError("--record-max-mb and --record-max-minutes must be positive")
    return Rotation(max_bytes=round(args.record_max_mb * 2**20), max_duration_s=args.record_max_minutes * 60.0)


def add_record_command(commands: argparse._SubParsersAction) -> None:
    record = commands.add_parser("record", help="record a device's keys into MCAP (IMU, estimates, truth, status)")
    record.add_argument("--device", default="demo")
    record.add_argument("--out", type=Path, required=True, help="session.mcap (rotated: session-0001.mcap, ...)")
    record.add_argument("--duration", type=float, help="stop after this many seconds")
    record.add_argument("--connect", action="append")
    record.add_argument("--mode", choices=("peer", "client"), default="peer")
    add_rotation_flags(record)
    record.set_defaults(run=run_record)


def run_record(args: argparse.Namespace) -> int:
    rotation = _rotation(args)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if args.out.suffix != RECORDING_SUFFIX:
        raise ValueError(f"{args.out}: a recording's name ends in {RECORDING_SUFFIX}")
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    listen = [EPHEMERAL_LOOPBACK] if args.mode == "peer" else []
    session = open_session(args.mode, listen, args.connect or [DEFAULT_LISTEN])
    recorder = Recorder(session, [args.device], Destination(out=args.out), rotation)
    try:
        waited_s = 0.0
        while not stop.is_set() and not recorder.failed and (args.duration is None or waited_s < args.duration):
            stop.wait(0.1)
            waited_s += 0.1
    finally:
        recorder.close()
        session.close()
    if recorder.failed:
        raise ValueError(f"recording {args.out}: {next(iter(recorder.failed.values()))}")
    print(f"{args.out}: {recorder.counters['recorded']} messages", file=sys.stderr)
    return 0


def start_recording(args: argparse.Namespace, session: zenoh.Session, devices: list[str]) -> Recorder | None:
    """``serve --record DIR``: the daemon's devices recorded from its own session, or nothing."""
    if args.record is None:
        return None
    return Recorder(session, devices, Destination(folder=args.record), _rotation(args))


def recorded_imu(path: Path, device: str) -> list[ReplayMessage]:
    """A recording's IMU batches (and truth) as they arrived, for ``device``: times from the first."""
    messages = [m for m in Recording(path).messages() if m.schema_name in (IMU.schema_name, TRUTH.schema_name)]
    if not messages:
        raise ValueError(f"{path}: no IMU batches recorded")
    first_ns = messages[0].log_time_ns
    return [ReplayMessage((m.log_time_ns - first_ns) / 1e9, _renamed(m.key, device), m.payload) for m in messages]


def _renamed(key: str, device: str) -> str:
    """``kneestream/<recorded device>/rest`` for ``device``."""
    return "/".join(["kneestream", device, *key.split("/")[2:]])


def inspect_recording(args: argparse.Namespace) -> int:
    summary = summarise(args.file)
    print(json.dumps(summary, indent=2) if args.json else as_text(summary))
    return 0


def add_evaluate_flags(evaluate: argparse.ArgumentParser) -> None:
    evaluate.add_argument("--recording", type=Path, help="a session.mcap: its recorded input through the pipeline")
    evaluate.add_argument("--imu-rate", type=float, default=100.0, help="the recorded suit's rate (--recording)")


def evaluate_recording(args: argparse.Namespace) -> int:
    """The recording's input through the pipeline with ``--weights`` (default: the preset's), as
    the recorded daemon ran it (its preset, protocol, magnetometer use, thigh estimator, variances
    and left-knee bias, from its status)."""
    session = read_session(args.recording)
    status = session.status or {}
    sensors = status.get("sensors", args.sensors if args.sensors != "paper" else "full")
    weights = args.weights or default_weights(sensors)
    thigh_path = args.thigh_weights or default_thigh_weights()
    thigh = load_thigh(thigh_path) if status.get("thigh", True) else None
    calibrations = None
    if status.get("variance_calibrated", True) and args.variance == "calibrated":
        _, calibrations = calibrations_for(weights, thigh_path, args.calibration)
    estimates = rerun(session, sensors, load_model(weights), thigh, calibrations, args.imu_rate,
                      status.get("calibration_protocol", "tpose-moves"),
                      bias_from_record(status.get("left_knee_bias")),
                      status.get("use_mag", True))  # fmt: skip
    report = {
        "recording": str(args.recording), "sensors": sensors, "estimates": len(estimates),
        "weights": {"path": str(weights), "sha256": sha256(weights)},
        "thigh": thigh is not None, "variance_calibrated": calibrations is not None,
        "truth": score(estimates, session.truth_deg), "against_live": against_live(estimates, session.live),
    }  # fmt: skip
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=2))
    print(json.dumps({k: report[k] for k in ("estimates", "truth", "against_live")}))
    return 0
