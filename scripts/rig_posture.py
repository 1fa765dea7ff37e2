"""Mean walking posture per rig, and the built-in reference that `kneestream rig suggest` uses.

Per segment the mean rotation (rotation vector, degrees) over upright frames of the training
walks: the pelvis with its heading removed, every other segment relative to its parent (see
imu_pose/walking_posture.py). Rigs whose zero pose is no natural posture get a `turn` in their
mapping (imu_pose/rig.py); this prints what the turn has to remove, then the reference (the mean
of the rigs' means) and each segment's spread (the farthest rig from it), in the form that
imu_pose/walking_posture.py keeps.

    python scripts/rig_posture.py [DATA_ROOT]
"""

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.canonical import segment_orientations
from imu_pose.datasets import default_data_root, discover
from imu_pose.recording import load_recording
from imu_pose.segments import SEGMENTS
from imu_pose.walking_posture import mean_posture, posture_samples, upright_frames

WALKS = {
    "h36m": lambda f: f.category == "walking" and f.subject != "S5",
    "cmu_expmap": lambda f: f.category in ("walking", "walking_extra") and f.subject == "train",
    "cmu_bvh": lambda f: f.category == "walk" and f.subject not in ("03", "06"),
    "bandai1": lambda f: f.category == "walk",
}


def rig_posture(root: Path, dataset: str) -> tuple[int, dict[str, Rotation]]:
    """How many walks, and their pooled mean posture."""
    files = [f for f in discover(root, dataset) if WALKS[dataset](f)]
    samples = []
    for file in files:
        recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
        orientations = segment_orientations(recording.motion, recording.rig)
        samples.append(posture_samples(orientations, upright_frames(orientations)))
    return len(files), mean_posture(samples)


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else default_data_root()
    if root is None:
        print("no shared data folder found; pass it as the argument", file=sys.stderr)
        return 2
    print("mean rotation vector (x, y, z) in degrees per segment over the upright frames of the training walks")
    postures = {}
    for dataset in WALKS:
        n_walks, postures[dataset] = rig_posture(root, dataset)
        print(f"\n{dataset} ({n_walks} walks)")
        for segment, mean in postures[dataset].items():
            x, y, z = mean.as_rotvec(degrees=True)
            print(f"  {segment:<12} {x:7.1f} {y:7.1f} {z:7.1f}")
    print("\nREFERENCE_POSTURE_DEG = {")
    spread = {}
    for segment in SEGMENTS:
        means = [p[segment] for p in postures.values() if segment in p]
        reference = Rotation.concatenate(means).mean()
        spread[segment] = max(np.degrees((reference.inv() * m).magnitude()) for m in means)
        x, y, z = reference.as_rotvec(degrees=True)
        print(f'    "{segment}": ({x:.1f}, {y:.1f}, {z:.1f}),')
    print("}\nREFERENCE_SPREAD_DEG = {")
    for segment, degrees in spread.items():
        print(f'    "{segment}": {degrees:.1f},')
    print("}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
