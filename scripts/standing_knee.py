"""What each take's knees read while its person stands still and upright: the datasets' standing
knee, the zero their knee truth is measured from.

A frame counts as standing when the root and both ankles move under 0.15 m/s, both thighs hang
within 15 deg of straight down and each hip is at least 0.8 of its leg's length above its ankle
(which leaves out kneeling, where the thighs hang too). A take with at least ``--min-frames`` such frames prints its
median right and left flexion there. Reading a dataset's training people only is the caller's
choice (``--subjects``); this chooses nothing, it describes the files (docs/data.md).

    python scripts/standing_knee.py hdm05
    python scripts/standing_knee.py h36m --subjects S11
"""

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from imu_pose.canonical import segment_orientations  # noqa: E402
from imu_pose.datasets import DATASETS, discover, require_data_root  # noqa: E402
from imu_pose.errors import MotionFileError  # noqa: E402
from imu_pose.motion import Motion  # noqa: E402
from imu_pose.presets import knee_flexion_deg  # noqa: E402
from imu_pose.recording import Recording, load_recording  # noqa: E402

STILL_M_S = 0.15  # root and both ankles slower than this
HANGING_DEG = 15.0  # both thighs within this of straight down
UPRIGHT_SHARE = 0.8  # hip above ankle by at least this share of thigh plus shank
_UP = {"+y": np.array([0.0, 1.0, 0.0]), "+z": np.array([0.0, 0.0, 1.0])}


def _speed_m_s(positions_m: np.ndarray, rate_hz: float) -> np.ndarray:
    """(F,) speed of a (F, 3) path; the first frame, which has no frame before it, is not still."""
    return np.r_[np.inf, np.linalg.norm(np.diff(positions_m, axis=0), axis=1) * rate_hz]


def _from_down_deg(top_m: np.ndarray, bottom_m: np.ndarray, up: np.ndarray) -> np.ndarray:
    bone = bottom_m - top_m
    bone /= np.linalg.norm(bone, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(-(bone @ up), -1.0, 1.0)))


def standing_frames(recording: Recording) -> np.ndarray:
    """(F,) bool: still and upright, as the module says."""
    motion: Motion = recording.motion
    positions = motion.global_pose().positions_m  # (F, J, 3) in the file's world
    segments, skeleton, up = recording.rig.segments, motion.skeleton, _UP[recording.rig.up]

    def at(name: str) -> np.ndarray:
        return positions[:, skeleton.index(name)]

    still = _speed_m_s(at(segments["pelvis"].joint), motion.rate_hz) < STILL_M_S
    for side in "lr":
        thigh, shank = segments[f"{side}_thigh"], segments[f"{side}_shank"]
        ankle = at(shank.tip) if shank.tip else at(shank.joint)
        still &= _speed_m_s(ankle, motion.rate_hz) < STILL_M_S
        hip, knee = at(thigh.joint), at(shank.joint)
        still &= _from_down_deg(hip, knee, up) < HANGING_DEG
        leg_m = np.linalg.norm(knee - hip, axis=1) + np.linalg.norm(ankle - knee, axis=1)
        still &= (hip - ankle) @ up >= UPRIGHT_SHARE * leg_m
    return still


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dataset", choices=DATASETS)
    parser.add_argument("--subjects", help="comma-separated folder subjects (default: all)")
    parser.add_argument("--min-frames", type=int, default=10, help="standing frames a take needs (default 10)")
    parser.add_argument("--data-root")
    args = parser.parse_args(argv)
    try:
        files = discover(require_data_root(args.data_root), args.dataset)
    except (FileNotFoundError, ValueError) as error:
        print(f"standing_knee: {error}", file=sys.stderr)
        return 1
    wanted = set(args.subjects.split(",")) if args.subjects else None
    per_subject: dict[str, list[float]] = defaultdict(list)
    print("subject | category | take | frames | standing | right knee deg | left knee deg")
    for file in files:
        if wanted is not None and file.subject not in wanted:
            continue
        try:
            recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
        except MotionFileError as error:
            print(f"standing_knee: skipped {error}", file=sys.stderr)
            continue
        standing = standing_frames(recording)
        if standing.sum() < args.min_frames:
            continue
        orientations = segment_orientations(recording.motion, recording.rig)
        right = knee_flexion_deg(orientations)[standing]
        left_rotation = orientations.rotation("l_thigh").inv() * orientations.rotation("l_shank")
        left = left_rotation.as_euler("XZY", degrees=True)[standing, 0]  # as knee_euler_deg, left
        per_subject[file.subject].append(float(np.median(right)))
        print(f"{file.subject} | {file.category} | {file.path.name} | {recording.motion.n_frames} | "
              f"{int(standing.sum())} | {np.median(right):.1f} | {np.median(left):.1f}")  # fmt: skip
    print("\nsubject | takes standing | right knee: lowest, median, highest take")
    for subject, values in sorted(per_subject.items()):
        print(f"{subject} | {len(values)} | {min(values):.1f}, {np.median(values):.1f}, {max(values):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
