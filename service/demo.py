"""``kneestream demo``: the live service on this machine, in one command.

It starts ``kneestream serve`` (Zenoh in peer mode on a loopback port, no router),
``kneestream listen --truth`` and ``kneestream replay`` of a walking trial as three processes,
shows the estimates as they arrive, then stops them and reports the RMSE against the truth, the
estimates received per second against the model rate, and a figure of truth and estimate.
"""

import json
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

import matplotlib

matplotlib.use("Agg")  # files only: the demo runs on machines without a display
import matplotlib.pyplot as plt
import numpy as np

from aepm.windows import MODEL_RATE_HZ
from imu_pose.datasets import default_data_root

DEFAULT_TRIAL = "h36m/S5/walking_1.txt.xz"  # a test-subject walk: the model never trained on it
CMU_HINT = (
    "the CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu) is free for all uses; "
    "its BVH conversion (cgspeed) gives files this command reads: kneestream demo --recording FILE.bvh"
)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _kneestream(*args: str, **popen: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "service.cli", *args], text=True, **popen)


def _lines(stream: IO[str], into: queue.Queue) -> None:
    for line in stream:
        into.put(line)


def _wait_for_line(path: Path, text: str, process: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text():
        if process.poll() is not None or time.monotonic() > deadline:
            raise ValueError(f"kneestream serve did not start; see {path}")
        time.sleep(0.2)


def _trial(data_root: Path | None, recording: Path | None) -> tuple[Path, str]:
    if recording is not None:
        if not recording.is_file():
            raise ValueError(f"{recording}: no such recording")
        return recording, "h36m" if ".txt" in recording.name else "bvh"
    root = data_root or default_data_root()
    if root is None or not (root / DEFAULT_TRIAL).is_file():
        raise ValueError(f"no shared data with {DEFAULT_TRIAL}; pass --data DIR, or a recording: {CMU_HINT}")
    return root / DEFAULT_TRIAL, "h36m"


def run_demo(data_root: Path | None, out_dir: Path, recording: Path | None = None, speed: float = 2.0) -> int:
    path, file_format = _trial(data_root, recording)
    out_dir.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    log_path = out_dir / "serve.log"
    with log_path.open("w") as log:
        serve = _kneestream("serve", "--device", "demo", "--listen", endpoint, stderr=log)
        listen = _kneestream("listen", "--device", "demo", "--connect", endpoint, "--truth",
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)  # fmt: skip
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=_lines, args=(listen.stdout, lines), daemon=True).start()
        estimates: list[dict] = []
        try:
            _wait_for_line(log_path, '"event": "serving"', serve)
            time.sleep(1.0)  # the listener finds the daemon
            print(f"kneestream demo: serving on {endpoint}; replaying {path.name} at {speed:g}x real time")
            replay = _kneestream("replay", str(path), "--format", file_format, "--device", "demo", "--speed",
                                 str(speed), "--samples-per-message", "5", "--connect", endpoint,
                                 stderr=subprocess.DEVNULL)  # fmt: skip
            shown = time.monotonic()
            while replay.poll() is None or not lines.empty():
                try:
                    estimates.append(json.loads(lines.get(timeout=0.2)))
                except queue.Empty:
                    continue
                if time.monotonic() - shown > 1.0:
                    shown = time.monotonic()
                    last = estimates[-1]
                    rmse = last.get("running_rmse_deg")
                    print(f"  t {last['t']:6.1f} s  {last['status']:<11}  knee {last['angle_deg']:6.1f} deg"
                          + (f"  running RMSE {rmse:5.2f} deg" if rmse is not None else ""), flush=True)  # fmt: skip
            while True:  # the daemon may still be working through its queue: until it says no_input
                try:
                    estimates.append(json.loads(lines.get(timeout=3.0)))
                except queue.Empty:
                    break
                if estimates[-1]["status"] == "no_input":
                    break
        finally:
            for process in (listen, serve):
                process.send_signal(signal.SIGINT)
            codes = [process.wait(timeout=10) for process in (listen, serve)]
    return _report(estimates, out_dir, path.name, codes, log_path)


def _report(estimates: list[dict], out_dir: Path, name: str, codes: list[int], log_path: Path) -> int:
    scored = [e for e in estimates if "truth_deg" in e and e["status"] != "no_input"]
    if not scored:
        print(f"kneestream demo: no estimates against the truth arrived (daemon log: {log_path})", file=sys.stderr)
        return 1
    t = np.array([e["t"] for e in scored])
    estimate = np.array([e["angle_deg"] for e in scored])
    truth = np.array([e["truth_deg"] for e in scored])
    sigma = np.sqrt([e["var_deg2"] for e in scored])
    ok = [e for e in estimates if e["status"] in ("ok", "degraded")]
    span_s = ok[-1]["t"] - ok[0]["t"]
    rate = (len(ok) - 1) / span_s if span_s > 0 else float("nan")
    rmse = float(np.sqrt(np.mean((estimate - truth) ** 2)))
    figure, axis = plt.subplots(figsize=(11, 3.2))
    axis.fill_between(t, estimate - 2 * sigma, estimate + 2 * sigma, color="tab:blue", alpha=0.2, lw=0, label="±2σ")
    axis.plot(t, estimate, color="tab:blue", lw=1.0, label="live estimate")
    axis.plot(t, truth, color="black", lw=1.0, label="truth (mocap)")
    axis.set_xlabel("sensor time (s)")
    axis.set_ylabel("right knee flexion (deg)")
    axis.set_title(f"kneestream demo, {name}: RMSE {rmse:.2f} deg", fontsize=9)
    axis.legend(loc="upper right", fontsize=7, ncol=3)
    figure.tight_layout()
    figure_path = out_dir / "demo_knee.png"
    figure.savefig(figure_path, dpi=90)
    plt.close(figure)
    print(f"estimates: {len(ok)} at {rate:.1f} per second of sensor time (model rate {MODEL_RATE_HZ:g})")
    print(f"RMSE against the truth: {rmse:.2f} deg over {len(scored)} estimates")
    print(f"figure: {figure_path}; daemon log: {log_path}")
    return 0 if all(code == 0 for code in codes) else 1
