"""Beyond one machine: the daemon, a replay and a listener as clients of a real Zenoh router."""

import socket
import threading
import time

from aepm.weights import default_weights, load_model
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
from service.zenoh_session import open_session


def test_daemon_replay_and_listener_work_through_a_router(data_root):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    router = open_session("router", [endpoint], [])
    daemon = Daemon(load_settings(device="routed", sensors="full", mode="client", max_queue_age_s=60.0,
                                  connect=[endpoint]), load_model(default_weights("full")))  # fmt: skip
    clients = [open_session("client", [], [endpoint]) for _ in range(2)]
    lines: list[str] = []
    listener = Listener(clients[0], "routed", truth=True, on_line=lines.append)
    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["full"].segments, noise=NOISE_PROFILES["mems"], seed=0)
    messages = replay_messages("routed", suit, recording, 10)
    time.sleep(1.0)
    publish(clients[1], messages, speed=0.0, stop=threading.Event())
    n_imu = sum("/imu/" in m.key for m in messages)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and daemon.all_counters().get("accepted", 0) < n_imu:
        time.sleep(0.2)
    time.sleep(0.5)
    listener.close()
    daemon.close()
    for session in (*clients, router):
        session.close()
    estimates = [KneeEstimate.model_validate_json(line) for line in lines]
    assert daemon.all_counters().get("accepted", 0) == n_imu
    assert sum(e.status == "ok" for e in estimates) > 50 and listener.scored > 50
