"""Latency and device capacity of the live service, on this machine.

``kneestream serve`` runs in its own process (the `full` preset: 12 IMUs at 100 Hz per device,
50 Hz model rate); this script replays Human3.6M S5 walking_1 to it in real time for every device
(the same suit under each device's name), and subscribes to the estimates. Per run it prints:

- latency: the daemon's ``latency_ms`` (the arrival of the message that completed a frame, to the
  publication of its estimate), median and p99, over the estimates after calibration; and end to
  end (the frame's last sample sent by this script, to its estimate received here);
- whether every frame was published (none skipped, none dropped from the inbox);
- how late this script sent its messages (p99 and the worst): a stall of its own shows there;

and, given several device counts, the capacity: the largest count served with every frame and
p99 latency at most 20 ms.

    python bench/service_latency.py                       # one device, peer to peer and through a router
    python bench/service_latency.py --devices 1,2,4,6,8   # capacity: the largest count with no drop, p99 <= 20 ms
    python bench/service_latency.py --devices 2,4 --daemons 2   # one daemon per core, devices shared out
    python bench/service_latency.py --weights FILE        # another AEPM (a span model streams)
    python bench/service_latency.py --devices 8 --record --view   # recording on, the live view open

Sensors batch ``--samples-per-message`` samples per message (2: one message per sensor per model
frame). This script's own publishing shares the 2 cores with the daemon.
"""

import argparse
import gc
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from websockets.sync.client import connect

from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from service.replay import replay_messages
from service.scenario import walk_suit
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

CAPACITY_P99_MS = 20.0  # the latency a device may have at most to count as served (issue 7)

ROUTER = """
import sys, zenoh
from service.zenoh_session import open_session
session = open_session("router", [sys.argv[1]], [])
print("ready", flush=True)
sys.stdin.read()
session.close()
"""


def _free_endpoint() -> str:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def run(n_devices: int, motion_s: float, samples_per_message: int, router: bool, n_daemons: int = 1,
        weights: str | None = None, worker_priority: int = 0, record: bool = False,
        view: bool = False) -> dict:  # fmt: skip
    recording, suit = walk_suit(default_data_root() / "h36m/S5/walking_1.txt.xz", round(motion_s * 50))  # 50 Hz mocap
    devices = [f"bench{k}" for k in range(n_devices)]
    messages = sorted((m for d in devices for m in replay_messages(d, suit, recording, samples_per_message)
                       if "/imu/" in m.key), key=lambda m: m.t_s)  # fmt: skip

    endpoint = _free_endpoint()
    processes = []
    if router:
        processes.append(subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, text=True))  # fmt: skip
        processes[-1].stdout.readline()
        where = ["--mode", "client", "--connect", endpoint]
    else:
        where = ["--listen", endpoint]
    serves = []
    record_dir = tempfile.mkdtemp(prefix="kneestream-bench-") if record else None
    view_port = int(_free_endpoint().rsplit(":", 1)[1]) if view else None
    cockpit = (["--record", record_dir] if record_dir else []) + (["--http", str(view_port)] if view_port else [])
    for k in range(n_daemons):  # each daemon its share of the devices (a peer listens on its own port)
        mine = devices[k::n_daemons]
        own = where if router or k == 0 else ["--listen", _free_endpoint(), "--connect", endpoint]
        model = ["--weights", weights] if weights else []
        env = {**os.environ, "KNEESTREAM_WORKER_PRIORITY": str(worker_priority)}
        serves.append(subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--devices", ",".join(mine),
                                        *own, *model, *(cockpit if k == 0 else [])], stderr=subprocess.PIPE, text=True,
                                       env=env))  # fmt: skip
        while '"event": "serving"' not in serves[-1].stderr.readline():
            pass
    session = (
        open_session("client", [], [endpoint]) if router else open_session("peer", [EPHEMERAL_LOOPBACK], [endpoint])
    )
    received: list[tuple[float, str, bytes]] = []  # (arrival, key, estimate), parsed after the run

    def on_estimate(sample: zenoh.Sample) -> None:
        received.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    subscriber = session.declare_subscriber("kneestream/*/knee/estimate", on_estimate)
    watcher = ViewWatcher(view_port) if view_port else None
    time.sleep(1.5)  # the peers find each other
    # The replay's messages live until the end: out of the collector's sight, so that no full
    # collection of them (0.1-0.2 s with 6 devices) stalls the sending and bursts the frames it held
    # back into the daemons (the daemon freezes its own start-up objects alike).
    gc.collect()
    gc.freeze()
    publishers = {key: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                  for key in {m.key for m in messages}}  # fmt: skip
    started = time.monotonic()
    lag_s = np.zeros(len(messages))  # how late each message left this script: its own stalls
    for k, message in enumerate(messages):
        delay = started + message.t_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publishers[message.key].put(message.payload)
        lag_s[k] = time.monotonic() - started - message.t_s
    sent_s = time.monotonic() - started
    time.sleep(1.0)
    updates_per_s = watcher.close() if watcher else None
    statuses = [json.loads(r.ok.payload.to_bytes()) for d in devices for r in session.get(f"kneestream/{d}/status")
                if r.ok]  # fmt: skip
    subscriber.undeclare()
    for publisher in publishers.values():
        publisher.undeclare()
    session.close()
    for serve in serves:
        serve.send_signal(signal.SIGINT)
        serve.wait(timeout=30)
    for process in processes:
        process.communicate("", timeout=30)

    gc.unfreeze()
    parsed = ((at, key.split("/")[1], json.loads(payload)) for at, key, payload in received)
    estimates = [(at, d, e) for at, d, e in parsed if e["status"] in ("ok", "degraded")]
    latency = np.array([e["latency_ms"] for _, _, e in estimates])
    end_to_end = np.array([(at - started - e["t"]) * 1e3 for at, _, e in estimates])
    last_s = min(s.t_s[-1] for s in suit.streams.values())
    complete = True
    for device in devices:
        t = np.array([e["t"] for _, d, e in estimates if d == device])
        complete &= len(t) > 0 and bool(np.allclose(np.diff(t), 0.02, atol=1e-6)) and t[-1] >= last_s - 0.04
    dropped = sum(s["counters"].get("dropped_overload", 0) + s["frames_skipped"] for s in statuses)
    return {
        "devices": n_devices, "router": router, "samples_per_message": samples_per_message,
        "priority": min((s.get("worker_priority", 0) for s in statuses), default=0),
        "estimates": len(estimates), "every_frame": complete and dropped == 0 and len(statuses) == n_devices,
        "latency_ms": (float(np.median(latency)), float(np.percentile(latency, 99))),
        "end_to_end_ms": (float(np.median(end_to_end)), float(np.percentile(end_to_end, 99))),
        "send_lag_ms": (float(np.percentile(lag_s, 99) * 1e3), float(lag_s.max() * 1e3)),
        "view_updates_per_s": updates_per_s,
        # the first daemon records: its share of the devices
        "record_mb_per_device_hour": _mb_per_device_hour(record_dir, len(devices[::n_daemons]), sent_s)
        if record_dir else None,
    }  # fmt: skip


class ViewWatcher:
    """The live view's WebSocket, read as a page reads it: how many updates a second it sends, with
    every device in each."""

    def __init__(self, port: int) -> None:
        self.times: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(port,), daemon=True)
        self._thread.start()

    def _read(self, port: int) -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not self._stop.is_set():
            try:
                with connect(f"ws://127.0.0.1:{port}/updates") as socket_:
                    while not self._stop.is_set():
                        json.loads(socket_.recv(timeout=5))
                        self.times.append(time.monotonic())
            except (OSError, TimeoutError):
                time.sleep(0.2)  # the daemon (and its view) is still starting

    def close(self) -> float:
        self._stop.set()
        self._thread.join(timeout=10)
        times = self.times[len(self.times) // 10 :]  # past the start
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 else 0.0


def _mb_per_device_hour(folder: str, n_devices: int, seconds: float) -> float:
    size = sum(path.stat().st_size for path in Path(folder).glob("*.mcap"))
    shutil.rmtree(folder)
    return size / 2**20 / n_devices / (seconds / 3600)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--devices", default="1", help="device counts to try, e.g. 1,2,4,8")
    parser.add_argument("--seconds", type=float, default=20.0, help="motion replayed after the calibration")
    parser.add_argument("--samples-per-message", type=int, default=2)
    parser.add_argument("--no-router", action="store_true", help="skip the run through a router")
    parser.add_argument("--daemons", type=int, default=1, help="daemons sharing the devices (one per core)")
    parser.add_argument("--weights", help="the daemons' AEPM (default: the shipped full model)")
    parser.add_argument("--worker-priority", type=int, default=0,
                        help="the daemons' worker_priority (SCHED_FIFO; 0: the normal scheduler)")  # fmt: skip
    parser.add_argument("--record", action="store_true", help="the (first) daemon records its devices (serve --record)")
    parser.add_argument("--view", action="store_true", help="the (first) daemon serves the live view, read meanwhile")
    args = parser.parse_args()
    if default_data_root() is None:  # before any output
        sys.exit(NO_SHARED_DATA)
    counts = [int(c) for c in args.devices.split(",")]
    runs = [(n, False) for n in counts] + ([] if args.no_router or counts != [1] else [(1, True)])
    print(
        f"{args.daemons} daemon(s), {args.samples_per_message} samples per message, "
        f"worker priority {args.worker_priority or 'normal'}"
    )
    print("| devices | through | estimates | every frame | latency median / p99 (ms) | end to end median / p99 (ms) "
          "| bench's send lag p99 / max (ms) |")  # fmt: skip
    print("|---:|---|---:|---|---|---|---|")
    served = []  # device counts served peer to peer with every frame, p99 within CAPACITY_P99_MS
    for n_devices, router in runs:
        r = run(n_devices, args.seconds, args.samples_per_message, router, args.daemons, args.weights,
                args.worker_priority, args.record, args.view)  # fmt: skip
        through, every = "router" if router else "peer", "yes" if r["every_frame"] else "NO"
        if r["priority"] != args.worker_priority:
            print(f"(the daemons' workers ran at priority {r['priority']}, not {args.worker_priority})")
        print(f"| {n_devices} | {through} | {r['estimates']} | {every} "
              f"| {r['latency_ms'][0]:.2f} / {r['latency_ms'][1]:.2f} "
              f"| {r['end_to_end_ms'][0]:.2f} / {r['end_to_end_ms'][1]:.2f} "
              f"| {r['send_lag_ms'][0]:.2f} / {r['send_lag_ms'][1]:.2f} |", flush=True)  # fmt: skip
        if r["view_updates_per_s"] is not None:
            print(f"(the live view sent {r['view_updates_per_s']:.1f} updates/s)")
        if r["record_mb_per_device_hour"] is not None:
            print(f"(the recording: {r['record_mb_per_device_hour']:.0f} MB per device-hour)")
        if not router and r["every_frame"] and r["latency_ms"][1] <= CAPACITY_P99_MS:
            served.append(n_devices)
    if len(counts) > 1:
        print(f"capacity: {max(served, default=0)} device(s) with every frame published and p99 <= "
              f"{CAPACITY_P99_MS:g} ms (of {args.devices})")  # fmt: skip


if __name__ == "__main__":
    main()
