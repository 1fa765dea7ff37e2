"""Print files, frames, hours and people per dataset folder of the shared data, and per split
(aepm/splits.toml), reading every file.

python scripts/summarise_data.py [DATA_ROOT]

People, as ``aepm.splits.person_of`` names them: Human3.6M subjects, CMU subjects (cmu_bvh and
cmu_amc count the same person once), HDM05 actors and Bandai dataset-2's two actors (masculine +
normal, feminine + youthful: the style groups its root offsets fall into). cmu_expmap names no
subjects and bandai1 no actors: "?".
"""

import sys
import time
from pathlib import Path

from aepm.splits import person_of, split_files
from imu_pose.datasets import DATASETS, DatasetFile, default_data_root, discover
from imu_pose.recording import load_recording

SPLITS = ("train", "validation", "test", "calibration")


def _people(files: list[DatasetFile]) -> str:
    named = {person_of(f) for f in files}
    known = len(named - {None})
    return f"{known}" + ("+?" if None in named else "")


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else default_data_root()
    if root is None:
        print("no shared data folder found; pass it as the argument", file=sys.stderr)
        return 2
    seconds_of: dict[Path, tuple[int, float]] = {}
    print(f"{'folder':<12} {'files':>5} {'frames':>9} {'hours':>7} {'people':>6} {'rates (Hz)':<14} read time")
    for dataset in DATASETS:
        files = discover(root, dataset)
        started = time.perf_counter()
        rates = set()
        for file in files:
            motion = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz).motion
            seconds_of[file.path] = (motion.n_frames, motion.duration_s)
            rates.add(round(motion.rate_hz, 2))
        elapsed = time.perf_counter() - started
        frames = sum(seconds_of[f.path][0] for f in files)
        hours = sum(seconds_of[f.path][1] for f in files) / 3600
        rate_text = ",".join(f"{r:g}" for r in sorted(rates))
        counts = f"{len(files):>5} {frames:>9} {hours:>7.3f} {_people(files):>6}"
        print(f"{dataset:<12} {counts} {rate_text:<14} {elapsed:.1f} s")
    print("\nper split (train as the paper's split: calibration people included; calibration overlaps validation)")
    print(f"{'split':<12} {'folder':<12} {'files':>5} {'frames':>9} {'hours':>7} {'people':>6}")
    for split in SPLITS:
        chosen = split_files(root, split)
        for dataset in DATASETS:
            files = [f for f in chosen if f.dataset == dataset]
            if files:
                frames = sum(seconds_of[f.path][0] for f in files)
                hours = sum(seconds_of[f.path][1] for f in files) / 3600
                print(f"{split:<12} {dataset:<12} {len(files):>5} {frames:>9} {hours:>7.3f} {_people(files):>6}")
        frames = sum(seconds_of[f.path][0] for f in chosen)
        hours = sum(seconds_of[f.path][1] for f in chosen) / 3600
        print(f"{split:<12} {'(all)':<12} {len(chosen):>5} {frames:>9} {hours:>7.3f} {_people(chosen):>6}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
