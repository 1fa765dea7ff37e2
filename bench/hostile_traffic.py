"""Hostile and careless traffic against ``kneestream serve`` in a process of its own: the
reproductions of issue 28, with the figures each gives.

A plain Zenoh client on loopback feeds the daemon a synthetic suit (Human3.6M S5 walking_1,
``mems`` noise, 12 IMUs at 100 Hz, 2 samples per message: the calibration protocol at 4x real
time, then walking in real time) and does what an outsider would. Each scenario prints what a
controller subscribed to the estimates saw. ``--code DIR`` runs the daemon from another checkout
(for example ``git worktree add ../before be6640d``, then ``--code ../before``), to measure the same scenarios before a
change; the client side is this checkout's.

    python bench/hostile_traffic.py [--scenario NAME ...] [--code DIR]
"""

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import zenoh

from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.synthetic import synthesize
from service.loopback import free_endpoint
from service.replay import ReplayMessage, replay_messages
from service.scenario import walk_suit
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

BLOCK = zenoh.CongestionControl.BLOCK
PROTOCOL_SPEED = 4.0


class Serve:
    """``kneestream serve`` as a child process, from ``code`` (a checkout) or this one."""

    def __init__(self, code: Path, *flags: str, env: dict[str, str] | None = None) -> None:
        self.endpoint = free_endpoint()
        env = {**os.environ, "PYTHONPATH": str(code), **(env or {})}
        self.process = subprocess.Popen(
            [sys.executable, "-c", "import sys; from service.cli import main; sys.exit(main())", "serve",
             "--listen", self.endpoint, *flags],
            cwd=code, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.stderr: list[str] = []
        threading.Thread(target=lambda: self.stderr.extend(self.process.stderr), daemon=True).start()  # type: ignore[arg-type]

    def rss_mb(self) -> float:
        for line in Path(f"/proc/{self.process.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        return math.nan

    def tracebacks(self) -> int:
        return sum(line.startswith("Traceback") for line in self.stderr)

    def close(self) -> None:
        self.process.send_signal(signal.SIGCONT)
        self.process.terminate()
        self.process.wait(timeout=20)


class Client:
    def __init__(self, serve: Serve, device: str = "k1") -> None:
        self.device = device
        self.session = open_session("peer", [EPHEMERAL_LOOPBACK], [serve.endpoint])
        self.received: list[tuple[float, dict]] = []
        self.subscriber = self.session.declare_subscriber(f"kneestream/{device}/knee/estimate", self._on_estimate)
        deadline = time.monotonic() + 120  # the daemon loads its models first
        while time.monotonic() < deadline and not any(
            r.ok is not None for r in self.session.liveliness().get(f"kneestream/{device}/alive", timeout=1.0)
        ):
            time.sleep(0.2)
        time.sleep(0.5)

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        with contextlib.suppress(ValueError):  # this client's own junk on wildcard keys reaches it too
            self.received.append((time.perf_counter(), json.loads(sample.payload.to_bytes())))

    def put(self, key: str, payload: str | bytes) -> None:
        self.session.put(key, payload, congestion_control=BLOCK)

    def stream(self, messages: list[ReplayMessage], speed: float = 1.0, device: str | None = None) -> list[float]:
        """Publish at ``speed`` x real time; returns each message's send time (perf_counter)."""
        started, first_s, sent = time.perf_counter(), messages[0].t_s, []
        for message in messages:
            if (delay := started + (message.t_s - first_s) / speed - time.perf_counter()) > 0:
                time.sleep(delay)
            key = message.key if device is None else message.key.replace("/k1/", f"/{device}/", 1)
            self.put(key, message.payload)
            sent.append(time.perf_counter())
        return sent

    def status(self, key: str | None = None) -> list[dict]:
        replies = self.session.get(key or f"kneestream/{self.device}/status", timeout=3.0)
        return [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]

    def statuses(self, since_s: float, until_s: float = math.inf) -> dict[str, int]:
        return dict(Counter(e["status"] for at, e in list(self.received) if since_s <= at < until_s))

    def close(self) -> None:
        self.subscriber.undeclare()
        self.session.close()


def _suit(data_root: Path, rate_hz: float = 100.0) -> tuple[list[ReplayMessage], float, dict[int, float]]:
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 1500)
    if rate_hz != 100.0:
        suit = synthesize(recording, PRESETS["full"].segments, imu_rate_hz=rate_hz, noise=NOISE_PROFILES["mems"])
    messages = replay_messages("k1", suit, recording, 2 if rate_hz >= 100 else 1)
    truth = {round(m.t_s * 50): json.loads(m.payload)["angle_deg"] for m in messages if "/truth/" in m.key}
    return [m for m in messages if "/imu/" in m.key], suit.motion_start_s, truth


def _calibrated(client: Client, messages: list[ReplayMessage], start_s: float, walk_s: float = 2.0) -> float:
    client.stream([m for m in messages if m.t_s < start_s], PROTOCOL_SPEED)
    client.stream([m for m in messages if start_s <= m.t_s < start_s + walk_s])
    return start_s + walk_s


@contextlib.contextmanager
def _walking(code: Path, data_root: Path) -> Iterator[tuple[Serve, Client, list[ReplayMessage], float, dict]]:
    """A daemon (``--device k1``) and a client, calibrated on the suit and walking 2 s: (daemon,
    client, the suit's messages, the next sensor time, the truth by model frame)."""
    messages, start_s, truth = _suit(data_root)
    serve = Serve(code, "--device", "k1")
    client = Client(serve)
    try:
        yield serve, client, messages, _calibrated(client, messages, start_s), truth
    finally:
        client.close()
        serve.close()


def _batch(t_s: list[float]) -> str:
    n = len(t_s)
    return json.dumps({"v": 1, "t": t_s, "gyr": [[0.0, 0.0, 0.0]] * n, "acc": [[0.0, 0.0, 9.81]] * n,
                       "mag": [[20.0, 0.0, -40.0]] * n})  # fmt: skip


def dead_suit_junk(code: Path, data_root: Path) -> dict:
    """1. The replay stops; b"junk" on imu/junk every 0.1 s for 3 s."""
    with _walking(code, data_root) as (_serve, client, _messages, _next_s, _truth):
        stopped = time.perf_counter()
        for _ in range(30):
            client.put("kneestream/k1/imu/junk", b"junk")
            time.sleep(0.1)
        state = client.status()[0]["state"]
        figures = {"statuses_during_junk": client.statuses(stopped), "state_after_3_s": state}
        no_input = [at for at, e in client.received if at >= stopped and e["status"] == "no_input"]
        figures["first_no_input_after_s"] = round(no_input[0] - stopped, 3) if no_input else None
    return figures


def forged_restart(code: Path, data_root: Path) -> dict:
    """2. Six batches 100 s ahead, two samples a second apart, on segments other than r_thigh."""
    with _walking(code, data_root) as (_serve, client, messages, next_s, _truth):
        injected = time.perf_counter()
        for segment in [s for s in PRESETS["full"].segments if s != "r_thigh"][:6]:
            client.put(f"kneestream/k1/imu/{segment}", _batch([next_s + 100.0, next_s + 101.0]))
        client.stream([m for m in messages if next_s <= m.t_s < next_s + 5.0])
        counters = client.status()[0]["counters"]
        figures = {"statuses_5_s_after": client.statuses(injected), "clock_restarts": counters.get("clock_restarts", 0),
                   "rejected_future": counters.get("rejected_future", 0)}  # fmt: skip
    return figures


def queries(code: Path, data_root: Path) -> dict:
    """3. One discovery query, wildcard status queries, then 1,000 calibration requests a second for 5 s."""
    with _walking(code, data_root) as (_serve, client, messages, next_s, _truth):
        asked = time.perf_counter()
        discovery = sorted({str(r.ok.key_expr) for r in client.session.get("kneestream/k1/**", timeout=2.0) if r.ok})
        client.stream([m for m in messages if next_s <= m.t_s < next_s + 2.0])
        after_discovery = client.statuses(asked)
        star = [s["device"] for s in client.status("kneestream/*/status")]
        everything = [s.get("state", s.get("calibration")) for s in client.status("kneestream/**")]
        before = client.status()[0]["counters"]
        flood_from = time.perf_counter()

        def flood() -> None:
            for k in range(5000):
                client.session.get("kneestream/k1/calibrate?request=calibrate", handler=lambda reply: None)
                time.sleep(max(0.0, flood_from + (k + 1) / 1000 - time.perf_counter()))

        flooder = threading.Thread(target=flood)
        flooder.start()
        sent = client.stream([m for m in messages if next_s + 2.0 <= m.t_s < next_s + 7.0])
        flooder.join()
        time.sleep(1.0)
        counters = client.status()[0]["counters"]
        told = sorted(at for at, _ in client.received if at >= flood_from)
        gaps = np.diff([flood_from, *told, time.perf_counter()])
        handled = sum(v for k, v in counters.items() if k == "accepted" or k.startswith(("rejected_", "dropped")))
        handled -= sum(v for k, v in before.items() if k == "accepted" or k.startswith(("rejected_", "dropped")))
        figures = {"discovery_replies": discovery, "statuses_2_s_after_discovery": after_discovery,
                   "kneestream/*/status devices": star, "kneestream/** answers": everything,
                   "flood_longest_silence_s": round(float(gaps.max()), 3), "flood_imu_sent": len(sent),
                   "flood_imu_unaccounted": len(sent) - handled,
                   "calibrations_requested": counters.get("calibrations_requested", 0)}  # fmt: skip
    return figures


def wrong_rate(code: Path, data_root: Path, rate_hz: float = 200.0) -> dict:
    """4. A suit at ``rate_hz`` into a daemon at its default 100 Hz, 10 s of walking."""
    messages, start_s, truth = _suit(data_root, rate_hz)
    serve = Serve(code, "--device", "k1")
    client = Client(serve)
    _calibrated(client, messages, start_s, 10.0)
    time.sleep(0.5)
    ok = [e for _, e in client.received if e["status"] == "ok" and round(e["t"] * 50) in truth]
    errors = np.array([e["angle_deg"] - truth[round(e["t"] * 50)] for e in ok])
    counters = client.status()[0]["counters"]
    rmse_deg = round(float(np.sqrt(np.mean(errors**2))), 2) if len(ok) else None
    rejected = {k: v for k, v in counters.items() if k.startswith("rejected_")}
    figures = {"statuses": client.statuses(0.0), "ok_rmse_deg": rmse_deg, "rejected": rejected}
    client.close()
    serve.close()
    return figures


def squeezed_batch(code: Path, data_root: Path) -> dict:
    """4. One batch of 1,000 samples spread over 9 ms on r_thigh, then 10 s of walking."""
    with _walking(code, data_root) as (_serve, client, messages, next_s, truth):
        injected = time.perf_counter()
        n = 1000
        client.put("kneestream/k1/imu/r_thigh", json.dumps({"v": 1, "t": [next_s + 0.005 + k * 9e-6 for k in range(n)],
                                                            "gyr": [[3.0, 0.0, 0.0]] * n, "acc": [[0.0, 0.0, 9.81]] * n,
                                                            "mag": [[20.0, 0.0, -40.0]] * n}))  # fmt: skip
        client.stream([m for m in messages if next_s <= m.t_s < next_s + 10.0])
        time.sleep(0.5)
        ok = [e for at, e in client.received if at >= injected and e["status"] == "ok" and round(e["t"] * 50) in truth]
        errors = np.abs([e["angle_deg"] - truth[round(e["t"] * 50)] for e in ok])
        counters = client.status()[0]["counters"]
        figures = {"statuses_10_s_after": client.statuses(injected),
                   "ok_rmse_deg": round(float(np.sqrt(np.mean(errors**2))), 2),
                   "ok_max_error_deg": round(float(errors.max()), 1),
                   "rejected_wrong_rate": counters.get("rejected_wrong_rate", 0)}  # fmt: skip
    return figures


def device_names(code: Path, data_root: Path, n_names: int = 50_000, length: int = 2000) -> dict:
    """5. ``--devices '*'`` (slots given back after 2 s of silence where the daemon can): one message
    each on 16 valid names (every slot), then on ``n_names`` names of ``length`` characters; 3 s
    later, a real device."""
    messages, start_s, _ = _suit(data_root)
    serve = Serve(code, "--devices", "*", env={"KNEESTREAM_DEVICE_RELEASE_S": "2"})
    client = Client(serve, "real")
    payload = _batch([1.0])
    for k in range(16):
        client.put(f"kneestream/squatter{k}/imu/pelvis", payload)
    before_mb = serve.rss_mb()
    for k in range(n_names):
        client.put(f"kneestream/{str(k).rjust(length, 'n')}/imu/pelvis", payload)
    time.sleep(3.0)
    after_mb = serve.rss_mb()
    client.stream([m for m in messages if m.t_s < start_s + 2.0], PROTOCOL_SPEED, device="real")
    time.sleep(1.0)
    status = client.status()
    figures = {"rss_before_mb": round(before_mb), "rss_after_mb": round(after_mb),
               "real_device_state": status[0]["state"] if status else None,
               "real_device_estimates": len(client.received),
               "real_device_counters": status[0]["counters"] if status else None,
               "daemon": status[0].get("daemon") if status else None}  # fmt: skip
    client.close()
    serve.close()
    return figures


def bad_keys(code: Path, data_root: Path) -> dict:
    """6. Puts on keys too short to parse: kneestream/k1/imu, kneestream/**, kneestream/k1/**."""
    serve = Serve(code, "--device", "k1")
    client = Client(serve)
    for key in ("kneestream/k1/imu", "kneestream/**", "kneestream/k1/**"):
        for _ in range(100):
            client.put(key, _batch([1.0]))
    time.sleep(1.0)
    counters = client.status()[0]["counters"]
    figures = {"tracebacks_in_log": serve.tracebacks(), "counters": counters,
               "daemon_counters": client.status()[0].get("daemon", {}).get("counters")}  # fmt: skip
    client.close()
    serve.close()
    return figures


def stall(code: Path, data_root: Path, stopped_s: float = 3.0) -> dict:
    """7. SIGSTOP for 3 s while the suit streams in real time, then SIGCONT."""
    with _walking(code, data_root) as (serve, client, messages, next_s, _truth):
        walk = [m for m in messages if next_s <= m.t_s < next_s + 8.0]
        started = time.perf_counter()
        timer = threading.Timer(1.0, lambda: serve.process.send_signal(signal.SIGSTOP))
        resume = threading.Timer(1.0 + stopped_s, lambda: serve.process.send_signal(signal.SIGCONT))
        timer.start()
        resume.start()
        client.stream(walk)
        time.sleep(0.5)
        # A frame's samples were all sent by started + (t - first) + 0.02 s (real time): how late it came.
        late = [
            at - (started + e["t"] - walk[0].t_s + 0.02)
            for at, e in client.received
            if at >= started and e["status"] == "ok"
        ]
        status = client.status()[0]
        resumed_s = started + 1.0 + stopped_s
        # AEPM's window refills first (0.5 s for 25 frames, 1.14 s for the shipped full's 57)
        figures = {"ok_in_the_2_s_after": sum(1 for at, e in client.received
                                              if resumed_s <= at < resumed_s + 2.0 and e["status"] == "ok"),
                   "ok_later_than_0.6_s": sum(x > 0.6 for x in late), "ok_latest_s": round(max(late), 3),
                   "frames_skipped": status.get("frames_skipped"),
                   "max_latency_ms": round(max(e["latency_ms"] for at, e in client.received if at >= started), 1),
                   }  # fmt: skip
    return figures


SCENARIOS = {"dead_suit_junk": dead_suit_junk, "forged_restart": forged_restart, "queries": queries,
             "wrong_rate": wrong_rate, "wrong_rate_50": lambda code, root: wrong_rate(code, root, 50.0),
             "squeezed_batch": squeezed_batch, "device_names": device_names, "bad_keys": bad_keys,
             "stall": stall}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", nargs="*", choices=sorted(SCENARIOS), default=list(SCENARIOS))
    parser.add_argument("--code", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--data-root", type=Path, default=None)
    args = parser.parse_args()
    data_root = args.data_root or default_data_root()
    if data_root is None or not (data_root / "h36m").is_dir():
        raise SystemExit(NO_SHARED_DATA)
    for name in args.scenario:
        started = time.perf_counter()
        figures = SCENARIOS[name](args.code.resolve(), data_root)
        print(json.dumps({"scenario": name, "seconds": round(time.perf_counter() - started, 1), **figures}), flush=True)


if __name__ == "__main__":
    main()
