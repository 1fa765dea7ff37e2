"""A burst: ``--devices`` devices' sensors at 10 times their message rate for 10 s, into a running daemon.

The suit (Human3.6M S5 walking_1, 12 IMUs at 100 Hz, 5 samples per message; the same under each
device's name, ``burst0``, ``burst1``, ...) is published by a separate process at 10x real time,
looping; the daemon (in this process, its inbox bounded to ``--max-queued`` messages) drops what
it cannot keep up with, oldest first. One device at 10x overloaded this 2-core machine until the
live path got faster; since 2026-12-24 it keeps up, so ``--stall-s`` holds the worker still
mid-burst (as a process stands still when the machine's other work takes its core) and the drops
no longer depend on the machine's speed. Then, as a burst ends, the first device's suit goes on
in real time (the others fall silent): until the daemon has published ``TAIL_IN_PRESENT_S`` of
its frames in the present (how soon depends on the machine: the backlog is worked off at the
daemon's speed), at most ``MAX_TAIL_S``. Prints the messages sent, accepted and dropped, the
memory of this process before, at the peak and after, how long status queries took during the
burst, the latency of the estimates published during it, and how long after the burst the
daemon was back in the present.

    python bench/service_burst.py [--max-queued 2000] [--devices 1] [--stall-s 0]
"""

import argparse
import json
import math
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from aepm.weights import default_weights, load_model
from aepm.windows import MODEL_RATE_HZ
from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from service.daemon import Daemon
from service.settings import load_settings
from service.traffic import messages_accounted
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

PUBLISHER = """
import json, sys, threading, time
import zenoh
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize
from service.replay import replay_messages
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

endpoint, file = sys.argv[1], sys.argv[2]
speed, seconds, tail_s = (float(a) for a in sys.argv[3:6])
names = sys.argv[6:]  # the devices; the first goes on in the tail
stop = threading.Event()  # a line on stdin ends the tail: the daemon is back in the present
threading.Thread(target=lambda: (sys.stdin.readline(), stop.set()), daemon=True).start()
known = describe(file)
recording = load_recording(known.path, known.format, known.rig, rate_hz=known.rate_hz)
suit = synthesize(recording, PRESETS["full"].segments, noise=NOISE_PROFILES["mems"], seed=0)
messages = sorted((m for name in names for m in replay_messages(name, suit, recording, 5) if "/imu/" in m.key),
                  key=lambda m: m.t_s)  # the devices' messages interleaved, as their hubs would send them
tail_prefix = f"kneestream/{names[0]}/"
duration_s = messages[-1].t_s + 0.02
session = open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
time.sleep(1.0)
print("start", flush=True)
# The burst: `seconds` of wall time at `speed`; then, as a real burst ends, the suit goes on in
# real time until stopped, at most `tail_s` (sensor time runs on from where the burst left it).
burst_end_s = speed * seconds  # sensor time at which the burst ends
sent, offset_s, started, last_t_s = 0, 0.0, time.perf_counter(), 0.0
while last_t_s < burst_end_s + tail_s:
    for m in messages:
        t_s = m.t_s + offset_s
        if t_s > burst_end_s + tail_s or (stop.is_set() and t_s > burst_end_s):
            break
        if t_s > burst_end_s and not m.key.startswith(tail_prefix):
            continue
        due = started + t_s / speed if t_s <= burst_end_s else started + seconds + (t_s - burst_end_s)
        if (delay := due - time.perf_counter()) > 0:
            time.sleep(delay)
        payload = m.payload
        if offset_s:  # later passes: the times shifted past the previous pass
            body = json.loads(m.payload)
            body["t"] = [t + offset_s for t in body["t"]]
            payload = json.dumps(body)
        session.put(m.key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        sent, last_t_s = sent + 1, t_s
        if t_s <= burst_end_s:
            burst_sent = sent
    else:
        offset_s += duration_s
        continue
    break
print(sent, last_t_s, burst_sent, flush=True)
session.close()
"""


def rss_mb() -> float:
    return int(re.search(r"VmRSS:\s+(\d+)", Path("/proc/self/status").read_text()).group(1)) / 1024


TAIL_IN_PRESENT_S = 1.5  # of frames published after the burst, in the present, before the tail ends
MAX_TAIL_S = 60.0  # a daemon not back in the present by then never is: the tail ends all the same


def back_in_present_s(estimates: list[dict], burst_end_s: float, run_s: float = TAIL_IN_PRESENT_S) -> float:
    """Sensor time after ``burst_end_s`` at which the daemon was back in the present: the first
    frame of the first ``run_s`` of consecutive frames published (ok or degraded) after the burst;
    inf if none yet."""
    after = [e["t"] for e in estimates if e["t"] > burst_end_s and e["status"] in ("ok", "degraded")]
    start = 0
    for k in range(1, len(after)):
        if not math.isclose(after[k] - after[k - 1], 1 / MODEL_RATE_HZ, abs_tol=1e-6):
            start = k
        elif after[k] - after[start] >= run_s - 1e-9:
            return after[start] - burst_end_s
    return math.inf


def burst(data_root: Path, endpoint: str, max_queued: int, devices: int = 1, speed: float = 10.0,
          seconds: float = 10.0, stall_s: float = 0.0) -> dict:  # fmt: skip
    """Run the burst, then the first device's suit in real time until the daemon has published
    ``TAIL_IN_PRESENT_S`` of its frames in a row after it; returns its figures, the first device's
    status and every device's counters summed (``counters``) after the daemon has drained.

    ``stall_s``: the daemon's worker held still that long in the middle of the burst, as a process
    that stands still would (the machine's other work, swapping): messages then wait longer than
    ``max_queue_age_s`` and are dropped however fast the machine is."""
    names = [f"burst{k}" for k in range(devices)]
    settings = load_settings(devices=names, listen=[endpoint], max_queued_messages=max_queued, input_timeout_s=30.0)
    daemon = Daemon(settings, load_model(default_weights("full")))
    session = open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
    estimates: list[dict] = []
    subscriber = session.declare_subscriber("kneestream/burst0/knee/estimate",
                                            lambda s: estimates.append(json.loads(s.payload.to_bytes())))  # fmt: skip
    before_mb, peak_mb, status_s, queued = rss_mb(), 0.0, [], []
    file = data_root / "h36m/S5/walking_1.txt.xz"
    arguments = [endpoint, str(file), str(speed), str(seconds), str(MAX_TAIL_S), *names]
    publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER, *arguments], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, text=True)  # fmt: skip
    assert publisher.stdout is not None and publisher.stdin is not None
    publisher.stdout.readline()
    if stall_s > 0:  # the worker takes this lock for every message (so do status queries)

        def stand_still() -> None:
            with daemon._lock:
                time.sleep(stall_s)

        threading.Timer(seconds / 2, stand_still).start()
    burst_end_s, stopped = speed * seconds, False
    done = threading.Event()
    result: list[str] = []
    reader = threading.Thread(target=lambda: (result.append(publisher.stdout.readline()), done.set()))
    reader.start()
    while not done.wait(0.5):  # during the burst: status queries over Zenoh, and the memory
        asked = time.perf_counter()
        replies = [r for r in session.get("kneestream/burst0/status", timeout=5.0) if r.ok]
        status_s.append(time.perf_counter() - asked if replies else float("inf"))
        if replies:
            queued.append(json.loads(replies[0].ok.payload.to_bytes())["queued"])
        peak_mb = max(peak_mb, rss_mb())
        if not stopped and math.isfinite(back_in_present_s(list(estimates), burst_end_s)):  # a copy: they come
            publisher.stdin.write("stop\n")
            publisher.stdin.flush()
            stopped = True
    publisher.wait(timeout=30)
    publisher.stdin.close()
    sent, last_sent_t_s, burst_sent = int(result[0].split()[0]), float(result[0].split()[1]), int(result[0].split()[2])
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and messages_accounted(daemon.all_counters()) < sent:
        time.sleep(0.2)
    # Every message is counted on arrival; its frame's estimate follows once the model has run,
    # later on a loaded machine: wait until estimates have stopped coming for a second.
    settled_at, seen = time.monotonic(), len(estimates)
    while time.monotonic() < deadline and time.monotonic() - settled_at < 1.0:
        time.sleep(0.1)
        if len(estimates) != seen:
            settled_at, seen = time.monotonic(), len(estimates)
    status, counters = daemon.status("burst0"), daemon.all_counters()
    subscriber.undeclare()
    session.close()
    daemon.close()
    published = [e for e in estimates if e["status"] in ("ok", "degraded")]
    latency = np.array([e["latency_ms"] for e in published if e["t"] <= burst_end_s])
    return {
        "sent": sent, "last_sent_t_s": last_sent_t_s, "rate_per_s": burst_sent / seconds, "status": status,
        "counters": counters,
        "queued_max": max(queued, default=0),
        "rss_mb": (before_mb, peak_mb, rss_mb()), "status_reply_s": max(status_s, default=float("inf")),
        "estimates": estimates, "latency_ms": latency, "burst_end_s": burst_end_s,
        "back_in_present_s": back_in_present_s(estimates, burst_end_s),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-queued", type=int, default=2000)
    parser.add_argument("--devices", type=int, default=1, help="devices bursting at once (the first goes on after)")
    parser.add_argument("--stall-s", type=float, default=0.0, help="the worker held still this long mid-burst")
    args = parser.parse_args()
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    r = burst(
        default_data_root() or sys.exit(NO_SHARED_DATA), endpoint, args.max_queued, args.devices, stall_s=args.stall_s
    )
    counters = r["counters"]
    print(
        f"sent {r['sent']} messages in 10 s ({r['rate_per_s']:.0f}/s; nominal {240 * args.devices}/s), "
        f"inbox bound {args.max_queued}"
    )
    print(f"accepted {counters.get('accepted', 0)}, dropped oldest-first {counters.get('dropped_overload', 0)}, "
          f"rejected {sum(v for k, v in counters.items() if k.startswith('rejected_'))}, "
          f"frames skipped (the first device) {r['status']['frames_skipped']}")  # fmt: skip
    before, peak, after = r["rss_mb"]
    print(f"memory (RSS, MB): before {before:.0f}, peak {peak:.0f}, after {after:.0f}; inbox at most {r['queued_max']}")
    print(f"status query during the burst: slowest reply {r['status_reply_s'] * 1e3:.0f} ms")
    if len(r["latency_ms"]):
        print(f"latency of estimates during the burst (ms): median {np.median(r['latency_ms']):.0f}, "
              f"p99 {np.percentile(r['latency_ms'], 99):.0f}")  # fmt: skip
    print(f"back in the present {r['back_in_present_s']:.2f} s after the burst (the suit in real time by then)")


if __name__ == "__main__":
    main()
