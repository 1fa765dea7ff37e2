"""What the daemon's worker spends per device and model frame, by stage, without Zenoh.

One device's replay (Human3.6M S5 walking_1, the `full` suit, 2 samples per message) goes message
by message through the code the worker runs (parse, device pipeline, AEPM's serving path, thigh
estimator, fusion, the estimate's JSON), in this process on one thread; the first third (the
calibration protocol and the first windows) warms up, the rest is timed. Prints each stage's time
per frame and the critical path: from the message that completes a frame to its estimate.

Back to back, the messages are pushed as fast as they go; ``--real-time`` sends each at its
sensor time, as the daemon receives them. On this virtual machine the same work, run after the
gap between two messages, takes about twice as long (cold caches, as far as we can tell: waiting
busy instead of asleep does not help), so the real-time figure is what the daemon's latency
starts from.

    python bench/worker_cost.py                                     # the shipped full (window) model
    python bench/worker_cost.py --weights aepm/weights/full-stream.pt [--real-time]
    python bench/worker_cost.py --weights ensemble.pt          # an ensemble (kneestream ensemble): its members together
"""

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from aepm.serving import serving_estimator
from aepm.weights import default_weights, load_model
from fusion.calibrated import SourceEstimate
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from service.messages import parse_imu_batch
from service.pipeline import DevicePipeline, PipelineSettings, aepm_samples, prefixes_wanted
from service.replay import ReplayMessage, replay_messages
from service.scenario import walk_suit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", help="the AEPM (default: the shipped full model)")
    parser.add_argument("--seconds", type=float, default=20.0, help="motion replayed after the calibration")
    parser.add_argument("--real-time", action="store_true", help="each message at its sensor time, not back to back")
    args = parser.parse_args()
    torch.set_num_threads(1)
    weights, thigh_weights = args.weights or default_weights("full"), default_thigh_weights()
    model, thigh = load_model(weights), ThighEstimator(load_thigh(thigh_weights))
    estimator = serving_estimator(model)
    root = default_data_root() or sys.exit(NO_SHARED_DATA)
    recording, suit = walk_suit(root / "h36m/S5/walking_1.txt.xz", round(args.seconds * 50))
    messages = [m for m in replay_messages("bench", suit, recording, 2) if "/imu/" in m.key]
    first = parse_imu_batch(messages[0].payload.encode())
    settings = PipelineSettings("full", suit.rate_hz, round(first.t[0] * suit.rate_hz) / suit.rate_hz)
    pipeline = DevicePipeline(settings, model, thigh, estimator, calibrations_for(weights, thigh_weights)[1])
    spent: dict[str, float] = defaultdict(float)
    critical: list[float] = []

    def clock(stage: str, since: float) -> float:
        now = time.perf_counter()
        spent[stage] += now - since
        return now

    def push(message: ReplayMessage) -> None:
        started = time.perf_counter()
        batch = parse_imu_batch(message.payload.encode())
        now = clock("parse (12 messages)", started)
        frames = pipeline.advance(message.key.rsplit("/", 1)[1], batch, started)
        now = clock("filters and frame", now)
        if frames:
            samples, following = aepm_samples(estimator, frames)
            now = clock("AEPM", now)
            windows = [f.thigh_window for f in frames if f.thigh_window is not None]
            thighs = iter(thigh.estimate_windows(np.stack(windows)) if windows else ())
            now = clock("thigh estimator", now)
            for k, frame in enumerate(frames):
                raw_thigh = None if frame.thigh_window is None else SourceEstimate(*next(thighs))
                estimate = pipeline.finish(frame, samples.get(k), raw_thigh, following.get(k))
                if estimate is not None:
                    estimate.model_dump_json()
                    critical.append(time.perf_counter() - started)
            now = clock("fusion and message", now)
        for wanting, prefix in prefixes_wanted(estimator, [pipeline]):
            wanting.set_prefix(prefix)
        clock("AEPM between frames", now)

    warm = len(messages) // 3
    for message in messages[:warm]:
        push(message)
    spent.clear()
    critical.clear()
    started = time.perf_counter()
    for message in messages[warm:]:
        if args.real_time and (wait_s := started + message.t_s - messages[warm].t_s - time.perf_counter()) > 0:
            time.sleep(wait_s)
        push(message)
    per_frame_ms = 1e3 / len(critical)
    total_ms = sum(spent.values()) * per_frame_ms
    timing = "in real time" if args.real_time else "back to back"
    print(f"{Path(weights).name}, {timing}: {len(critical)} frames, {total_ms:.2f} ms of work per frame")
    for stage, seconds in spent.items():
        print(f"  {stage:22s} {seconds * per_frame_ms:.3f} ms")
    print(f"critical path: median {np.median(critical) * 1e3:.2f} ms, p99 {np.percentile(critical, 99) * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
