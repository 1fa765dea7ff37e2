"""Mean walking posture per rig: the mean rotation of every `full` joint token, in degrees.

Rigs whose zero pose is no natural posture get a `turn` in their mapping (see imu_pose/rig.py);
this prints what the turn has to remove, on the training walks of every dataset.

    python scripts/rig_posture.py [DATA_ROOT]
"""

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.canonical import segment_orientations
from imu_pose.datasets import default_data_root, discover
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording

WALKS = {
    "h36m": lambda f: f.category == "walking" and f.subject != "S5",
    "cmu_expmap": lambda f: f.category in ("walking", "walking_extra") and f.subject == "train",
    "cmu_bvh": lambda f: f.category == "walk" and f.subject not in ("03", "06"),
    "bandai1": lambda f: f.category == "walk",
}


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else default_data_root()
    if root is None:
        print("no shared data folder found; pass it as the argument", file=sys.stderr)
        return 2
    preset = PRESETS["full"]
    print("mean rotation vector (x, y, z) in degrees of each joint token over the training walks")
    for dataset, is_walk in WALKS.items():
        files = [f for f in discover(root, dataset) if is_walk(f)]
        relatives: list[list[np.ndarray]] = [[] for _ in preset.joints]
        for file in files:
            recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
            orientations = segment_orientations(recording.motion, recording.rig)
            for index, (child, parent) in enumerate(preset.joints):
                relative = orientations.rotation(parent).inv() * orientations.rotation(child)
                relatives[index].append(relative.as_quat())
        print(f"\n{dataset} ({len(files)} walks)")
        for (child, parent), quats in zip(preset.joints, relatives, strict=True):
            mean = Rotation.from_quat(np.concatenate(quats)).mean().as_rotvec(degrees=True)
            print(f"  {child + '<-' + parent:<26} {mean[0]:7.1f} {mean[1]:7.1f} {mean[2]:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
