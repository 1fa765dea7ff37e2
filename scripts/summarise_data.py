"""Print frames and duration per dataset folder of the shared data, reading every file.

python scripts/summarise_data.py [DATA_ROOT]
"""

import sys
import time
from pathlib import Path

from imu_pose.datasets import DATASETS, default_data_root, discover
from imu_pose.recording import load_recording


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else default_data_root()
    if root is None:
        print("no shared data folder found; pass it as the argument", file=sys.stderr)
        return 2
    print(f"{'folder':<12} {'files':>5} {'frames':>9} {'hours':>7} {'rates (Hz)':<14} read time")
    for dataset in DATASETS:
        files = discover(root, dataset)
        started = time.perf_counter()
        frames, seconds, rates = 0, 0.0, set()
        for file in files:
            motion = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz).motion
            frames += motion.n_frames
            seconds += motion.duration_s
            rates.add(round(motion.rate_hz, 2))
        elapsed = time.perf_counter() - started
        rate_text = ",".join(f"{r:g}" for r in sorted(rates))
        hours = seconds / 3600
        print(f"{dataset:<12} {len(files):>5} {frames:>9} {hours:>7.3f} {rate_text:<14} {elapsed:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
