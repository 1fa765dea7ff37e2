"""The service's commands: ``serve`` (the daemon), ``replay`` (a synthetic suit) and ``listen``."""

import argparse
import gc
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.calibration_protocol import PROTOCOLS
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.rig import BUILTIN_RIGS
from imu_pose.synthetic import synthesize
from service.cockpit import add_serve_flags, start_beside_daemon
from service.daemon import Daemon
from service.listen import Listener
from service.recording.commands import is_recording, recorded_imu
from service.replay import ReplayMessage, publish, replay_messages
from service.settings import DEFAULT_LISTEN, load_settings
from service.suit_commands import add_suit_flags, suit_replay_messages
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


def _wait(stop: threading.Event, seconds: float | None = None) -> None:
    waited = 0.0
    while not stop.is_set() and (seconds is None or waited < seconds):
        stop.wait(0.1)  # short waits: signals are handled between them
        waited += 0.1


def _client_session(args: argparse.Namespace) -> zenoh.Session:
    """A replay's or listener's session: a peer on an ephemeral loopback port, or a router's client."""
    listen = [EPHEMERAL_LOOPBACK] if args.mode == "peer" else []
    return open_session(args.mode, listen, args.connect or [DEFAULT_LISTEN])


def run_serve(args: argparse.Namespace) -> int:
    settings = load_settings(
        args.config, device=args.device, devices=args.devices, sensors=args.sensors, weights=args.weights,
        mode=args.mode, listen=args.listen, connect=args.connect, state_dir=args.state_dir,
        output_rate=args.output_rate, calibration_protocol=args.calibration,
    )  # fmt: skip
    weights = settings.weights or default_weights(settings.sensors)
    thigh_weights = settings.thigh_weights or default_thigh_weights()
    model = load_model(weights)
    thigh = load_thigh(thigh_weights) if settings.thigh else None
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    _, calibrations = calibrations_for(weights, thigh_weights, settings.variance_calibration)
    if calibrations is None:
        logging.getLogger("kneestream.serve").warning(json.dumps(
            {"event": "no_variance_calibration", "weights": Path(weights).name, "variances": "each source's own"}
        ))  # fmt: skip
    stop = _stop_on_signals()
    daemon = Daemon(settings, model, thigh, calibrations)
    beside = start_beside_daemon(args, daemon.session, settings.served)  # recording, live view
    # What exists now (the models, the libraries, Zenoh's session) lives as long as the process:
    # out of the collector's sight, no full collection of it (0.1 s of some 240,000 objects) can
    # stall the worker in mid-frame.
    gc.freeze()
    try:
        _wait(stop)
    finally:
        for close in beside:
            close()
        daemon.close()
    return 0


def run_replay(args: argparse.Namespace) -> int:
    if args.speed < 0:
        raise ValueError(f"--speed must be 0 (as fast as possible) or positive, not {args.speed}")
    # Every input is read and checked before a daemon is waited for: a bad file fails at once.
    passes = [(args.suit, suit_replay_messages(args))] if args.suit else [_replay_pass(args, p) for p in args.mocap]
    if not passes:
        raise ValueError("replay needs mocap files, session.mcap recordings or --suit")
    stop = _stop_on_signals()
    session = _client_session(args)
    try:
        if not args.no_wait and not _daemon_alive(session, args.device, stop):
            raise ValueError(
                f"no kneestream serve for device {args.device!r} answered within 20 s (--no-wait to send anyway)"
            )
        for path, messages in passes:
            sent = publish(session, messages, args.speed, stop, loop=args.loop)
            print(f"{path}: {sent} messages, {messages[-1].t_s:.1f} s of sensor time", file=sys.stderr)
    finally:
        session.close()
    return 0


def _replay_pass(args: argparse.Namespace, path: Path) -> tuple[Path, list[ReplayMessage]]:
    """One file's messages: a session.mcap's recorded batches, with their recorded timing, or a
    synthetic suit made from a mocap file."""
    if is_recording(path):
        return path, recorded_imu(path, args.device)
    known = describe(path)
    file_format, rig = (known.format, known.rig) if known and args.rig is None else (args.format, args.rig)
    recording = load_recording(path, file_format, rig, rate_hz=known.rate_hz if known else None)
    suit = synthesize(recording, PRESETS["full"].segments, imu_rate_hz=args.imu_rate,
                      noise=NOISE_PROFILES[args.noise], seed=args.seed)  # fmt: skip
    return path, replay_messages(args.device, suit, recording, args.samples_per_message)


def _daemon_alive(session: zenoh.Session, device: str, stop: threading.Event, timeout_s: float = 20.0) -> bool:
    """Wait for the daemon's liveliness token: messages sent before it subscribes are lost."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not stop.is_set():
        if any(reply.ok is not None for reply in session.liveliness().get(f"kneestream/{device}/alive")):
            return True
        stop.wait(0.2)
    return False


def run_listen(args: argparse.Namespace) -> int:
    stop = _stop_on_signals()
    session = _client_session(args)
    listener = Listener(session, args.device, args.truth, lambda line: print(line, flush=True))
    try:
        _wait(stop, args.duration)
    finally:
        listener.close()
        session.close()
    if args.truth:
        print(f"RMSE against the truth: {listener.rmse_deg:.2f} deg over {listener.scored} estimates", file=sys.stderr)
    return 0


def add_commands(commands: argparse._SubParsersAction, formats: tuple[str, ...]) -> None:
    serve = commands.add_parser("serve", help="the daemon: IMU streams in, knee estimates out (Zenoh)")
    serve.add_argument("--config", type=Path, help="a TOML file of settings (service/settings.py)")
    serve.add_argument("--device")
    serve.add_argument("--devices", type=lambda text: text.split(","), help='several devices, "a,b,c", or "*" (any)')
    serve.add_argument("--sensors", choices=("full", "sparse8", "legs4"))
    serve.add_argument("--weights", type=Path)
    serve.add_argument("--mode", choices=("peer", "client"))
    serve.add_argument("--listen", action="append", help="Zenoh endpoint to listen on (repeatable)")
    serve.add_argument("--connect", action="append", help="Zenoh endpoint to connect to (repeatable)")
    serve.add_argument("--state-dir", type=Path, help="keep calibrations here: a restart resumes on them")
    serve.add_argument("--output-rate", choices=("model", "imu"), help="estimates at 50 Hz, or at the IMU rate")
    add_serve_flags(serve)
    serve.add_argument(
        "--calibration",
        choices=PROTOCOLS,
        help="the calibration protocol (default tpose-moves; per device: calibration_protocols)",
    )
    serve.set_defaults(run=run_serve)

    replay = commands.add_parser(
        "replay", help="publish a synthetic IMU suit made from mocap, a session.mcap recording, or a recorded suit"
    )
    replay.add_argument("mocap", nargs="*", type=Path, help="mocap files, or session.mcap recordings")
    add_suit_flags(replay, truth=True)
    replay.add_argument("--format", choices=formats, default="bvh")
    replay.add_argument("--rig", help=f"BVH or AMC rig: a built-in name ({', '.join(BUILTIN_RIGS)}) or a mapping file")
    replay.add_argument("--device", default="demo")
    replay.add_argument("--imu-rate", type=float, default=100.0)
    replay.add_argument("--noise", choices=tuple(NOISE_PROFILES), default="mems")
    replay.add_argument("--seed", type=int, default=0)
    replay.add_argument("--speed", type=float, default=1.0, help="1: real time; 0: as fast as possible")
    replay.add_argument("--samples-per-message", type=int, default=1)
    replay.add_argument("--loop", action="store_true")
    replay.add_argument("--connect", action="append")
    replay.add_argument("--mode", choices=("peer", "client"), default="peer")
    replay.add_argument("--no-wait", action="store_true", help="send without waiting for the daemon")
    replay.set_defaults(run=run_replay)

    listen = commands.add_parser("listen", help="print a device's estimates as JSON lines")
    listen.add_argument("--device", default="demo")
    listen.add_argument("--connect", action="append")
    listen.add_argument("--mode", choices=("peer", "client"), default="peer")
    listen.add_argument("--truth", action="store_true", help="also the running RMSE against the truth key")
    listen.add_argument("--duration", type=float, help="stop after this many seconds")
    listen.set_defaults(run=run_listen)
