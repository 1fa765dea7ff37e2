"""IMU front-end speed: a 12-sensor suit (`full` preset) at 100 Hz, batch and streaming, one core.

Batch: every sensor's whole recording through VQF, then calibration and segment orientations at
the model rate, as `kneestream evaluate --input imu` runs it; printed as a multiple of real time.
Streaming: one frame of 12 samples (one per sensor) through the per-sensor filters and the
calibration to segment orientations, median time.

    python bench/front_end_speed.py [--data ../shared/data]
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from imu_pose.datasets import NO_SHARED_DATA, default_data_root
from imu_pose.front_end import run_front_end
from imu_pose.noise import NOISE_PROFILES
from imu_pose.orientation import OrientationFilter
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="default: the shared data")
    args = parser.parse_args()
    args.data = args.data or default_data_root() or sys.exit(NO_SHARED_DATA)
    recording = load_recording(args.data / "h36m/S5/walking_1.txt.xz", "h36m")
    segments = PRESETS["full"].segments
    suit = synthesize(recording, segments, noise=NOISE_PROFILES["mems"], seed=0)
    duration_s = suit.sample_times_s[-1]
    frame_times = np.arange(suit.motion_start_s, duration_s, 1 / 50.0)
    started = time.perf_counter()
    calibration = run_front_end(suit.streams, suit.rate_hz, frame_times).calibration
    batch_s = time.perf_counter() - started
    filters = {s: OrientationFilter(suit.rate_hz) for s in segments}
    timings = []
    n = min(len(suit.streams[s].t_s) for s in segments)
    for k in range(n):
        started = time.perf_counter()
        wxyz = np.empty((len(segments), 4))
        for i, s in enumerate(segments):
            stream = suit.streams[s]
            wxyz[i] = filters[s].update(stream.gyr_rad_s[k], stream.acc_m_s2[k], stream.mag_ut[k])
        calibration.segment_orientations({s: wxyz[i][None] for i, s in enumerate(segments)}, 50.0)
        timings.append(time.perf_counter() - started)
    print(f"suit: {len(segments)} sensors at {suit.rate_hz:g} Hz, {duration_s:.1f} s")
    print(f"batch: {batch_s:.2f} s, {duration_s / batch_s:.0f}x real time")
    print(f"streaming: {1e3 * statistics.median(timings):.3f} ms per frame of {len(segments)} samples (median)")


if __name__ == "__main__":
    main()
