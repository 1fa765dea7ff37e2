"""`rig suggest` against the built-in BVH rigs: per segment, the angle between the draft's
orientation and the built-in mapping's, for a draft from all of a rig's walks and for drafts from
one walk each (median and largest over the walks).

    python scripts/rig_suggest_check.py [DATA_ROOT]
"""

import sys
from pathlib import Path

import numpy as np

from imu_pose.bvh_reader import read_bvh
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import default_data_root, discover
from imu_pose.recording import load_recording
from imu_pose.rig import Rig
from imu_pose.rig_suggest import suggest_rig
from imu_pose.segments import SEGMENTS

WALKS = {
    "cmu_bvh": lambda f: f.category == "walk" and f.subject not in ("03", "06"),
    "bandai1": lambda f: f.category == "walk",
}


def angles_deg(path: Path, built_in: str, draft: Rig) -> dict[str, float]:
    """Per segment, the largest angle over the walk's frames between built-in and draft orientations."""
    recording = load_recording(path, "bvh", built_in)
    theirs = segment_orientations(recording.motion, recording.rig)
    ours = segment_orientations(recording.motion, draft)
    return {
        s: float(np.degrees((theirs.rotation(s).inv() * ours.rotation(s)).magnitude()).max())
        for s in theirs.segments
        if s in ours.segments
    }


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else default_data_root()
    if root is None:
        print("no shared data folder found; pass it as the argument", file=sys.stderr)
        return 2
    for rig, is_walk in WALKS.items():
        walks = [f.path for f in discover(root, rig) if is_walk(f)]
        motions = [read_bvh(w) for w in walks]
        pooled = angles_deg(walks[0], rig, suggest_rig(motions, "pooled").as_rig())
        single = [angles_deg(w, rig, suggest_rig([m], "one").as_rig()) for w, m in zip(walks, motions, strict=True)]
        print(f"\n{rig}: {len(walks)} walks; angle (deg) between draft and built-in orientations")
        print(f"  {'segment':<12} {'all walks':>9} {'one walk: median':>17} {'max':>6}")
        for segment in SEGMENTS:
            each = [a.get(segment, np.nan) for a in single]
            print(f"  {segment:<12} {pooled.get(segment, np.nan):9.1f} {np.median(each):17.1f} {np.max(each):6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
