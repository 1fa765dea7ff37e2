"""The daemon end to end over real Zenoh sessions on loopback: a replayed suit in, estimates out,
the same numbers as offline evaluation, and a clean stop."""

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from aepm.evaluate import estimate_track
from aepm.weights import default_weights, load_model
from aepm.windows import MODEL_RATE_HZ, track_from_imu
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize
from service.daemon import Daemon
from service.listen import Listener
from service.messages import KneeEstimate
from service.replay import publish, replay_messages
from service.settings import load_settings
from service.traffic import messages_accounted
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def replayed(data_root):
    """One replay of a CMU walk through a running daemon, as a listener saw it."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    model = load_model(default_weights("full"))
    # A replay as fast as possible in this process may pause (the GIL; a loaded CI machine once
    # paused it for over 1 s): 3 s without a message is a silence; and what waits (it outruns the
    # daemon) is not stale.
    settings = load_settings(device="e2e", sensors="full", listen=[endpoint], input_timeout_s=3.0,
                             max_queue_age_s=60.0)  # fmt: skip
    daemon = Daemon(settings, model)
    listener_session = open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
    lines: list[str] = []
    listener = Listener(listener_session, "e2e", truth=True, on_line=lines.append)
    replay_session = open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["full"].segments, noise=NOISE_PROFILES["mems"], seed=0)
    time.sleep(1.0)  # the peers find each other
    messages = replay_messages("e2e", suit, recording, 5)
    publish(replay_session, messages, speed=0.0, stop=threading.Event())
    n_imu = sum("/imu/" in m.key for m in messages)
    deadline = time.monotonic() + 60

    while time.monotonic() < deadline and messages_accounted(daemon.all_counters()) < n_imu:
        time.sleep(0.2)
    time.sleep(3.5)  # and the daemon tells the silence after it
    status = daemon.status()
    replies = list(replay_session.get("kneestream/e2e/calibrate?request=calibrate"))
    calibrate_reply = replies[0].ok.payload.to_bytes().decode() if replies and replies[0].ok else ""
    time.sleep(0.5)
    status_after = daemon.status()
    listener.close()
    for session in (listener_session, replay_session):
        session.close()
    started = time.monotonic()
    daemon.close()
    assert status["counters"]["accepted"] == n_imu  # none lost, none rejected
    assert "restarting" in calibrate_reply and status_after["state"] == "no_input"
    assert status_after["counters"]["calibrations_requested"] == 1
    yield {"lines": lines, "listener": listener, "status": status, "suit": suit, "file": file, "model": model,
           "close_s": time.monotonic() - started}  # fmt: skip


def test_estimates_follow_the_schema_and_the_model_rate(replayed):
    estimates = [KneeEstimate.model_validate_json(line) for line in replayed["lines"]]
    statuses = [e.status for e in estimates]
    quiet = statuses.index("no_input")  # the replay has ended: the daemon says so, 10 times a second
    assert statuses[0] == "calibrating" and statuses[quiet - 1] == "ok" and set(statuses[quiet:]) == {"no_input"}
    assert all(e.var_deg2 >= 1e4 and e.t == estimates[quiet - 1].t for e in estimates[quiet:])
    ok = [e for e in estimates if e.status == "ok"]
    steps = np.diff([e.t for e in ok])
    np.testing.assert_allclose(steps, 1 / MODEL_RATE_HZ, atol=1e-6)  # every frame, none twice
    stream_end_s = min(s.t_s[-1] for s in replayed["suit"].streams.values())
    assert ok[-1].t > stream_end_s - 2 / MODEL_RATE_HZ
    assert replayed["status"]["counters"]["accepted"] > 0 and replayed["close_s"] < 2.0


def test_live_numbers_equal_offline_and_track_the_truth(replayed):
    offline = estimate_track(
        replayed["model"], track_from_imu(replayed["file"], "full", NOISE_PROFILES["mems"], 0), "full"
    )
    first_s = replayed["suit"].motion_start_s + (replayed["model"].config.n_frames - 1) / MODEL_RATE_HZ
    estimates = [KneeEstimate.model_validate_json(line) for line in replayed["lines"]]
    live = {round(e.t * MODEL_RATE_HZ): e for e in estimates if e.status != "no_input"}
    differences = [
        live[index].aepm.mean_deg - mean
        for k, mean in enumerate(offline.mean_deg)
        if (index := round(first_s * MODEL_RATE_HZ) + k) in live
    ]
    assert len(differences) >= len(offline.mean_deg) - 2
    assert np.abs(differences).max() < 1e-4
    truth_spread = np.std(offline.truth_deg)
    # A broken front end or a wrong calibration gives at least the spread of the truth (a constant).
    assert replayed["listener"].scored > 50 and replayed["listener"].rmse_deg < 0.85 * truth_spread


def test_serve_refuses_bad_configuration_in_one_line(tmp_path):
    config = tmp_path / "serve.toml"
    config.write_text("imu_rate_hz = -1\n")
    result = subprocess.run([sys.executable, "-m", "service.cli", "serve", "--config", str(config)],
                            capture_output=True, text=True, timeout=120)  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "imu_rate_hz" in result.stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_serve_stops_cleanly_on_a_signal(signum):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    serve = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--device", "stop", "--listen", endpoint],
                             stderr=subprocess.PIPE, text=True)  # fmt: skip
    line = serve.stderr.readline()  # the daemon logs "serving" once it is subscribed
    assert '"event": "serving"' in line
    started = time.monotonic()
    serve.send_signal(signum)
    assert serve.wait(timeout=10) == 0
    assert time.monotonic() - started < 2.0
    assert '"event": "stopped"' in serve.stderr.read()


def test_the_worker_runs_at_the_real_time_priority_asked_for_or_says_why_not(caplog):
    """``worker_priority``: the worker thread on SCHED_FIFO where the system allows it (root, or
    CAP_SYS_NICE), else a warning and the normal scheduler; the status says which."""
    model = load_model(default_weights("full"))
    for asked in (0, 5):
        settings = load_settings(device="prio", listen=[f"tcp/127.0.0.1:{_free_port()}"], worker_priority=asked)
        with caplog.at_level("WARNING"):
            daemon = Daemon(settings, model)
            time.sleep(0.2)  # the worker has started
            scheduler = os.sched_getscheduler(daemon._worker.native_id)
            status = daemon.status()
            daemon.close()
        refused = any("no_worker_priority" in record.getMessage() for record in caplog.records)
        if asked and not refused:
            assert status["worker_priority"] == asked and scheduler == os.SCHED_FIFO
        else:
            assert status["worker_priority"] == 0 and scheduler == os.SCHED_OTHER
            assert refused == bool(asked)
