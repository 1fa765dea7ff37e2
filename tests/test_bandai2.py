"""Bandai dataset-2 is read with the bandai1 rig: its segments point where dataset-1's do."""

import numpy as np

from imu_pose.canonical import segment_orientations
from imu_pose.datasets import describe, discover
from imu_pose.recording import load_recording
from imu_pose.segments import SEGMENTS, TPOSE_BONE_DIRECTION


def _bone_angles_from_up_deg(files):
    """Mean angle (deg) of each segment's bone from straight up over the frames of ``files``."""
    cosines = {segment: [] for segment in SEGMENTS}
    for file in files:
        recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
        orientations = segment_orientations(recording.motion, recording.rig)
        assert orientations.segments == SEGMENTS
        for segment in SEGMENTS:
            cosines[segment].append(orientations.rotation(segment).apply(TPOSE_BONE_DIRECTION[segment])[:, 1])
    return {s: float(np.degrees(np.arccos(np.mean(np.concatenate(c))))) for s, c in cosines.items()}


def test_bandai1_rig_serves_dataset_2(data_root):
    """Measured on 2027-01-06 over 8 normal walks each: every bone within 8 deg of dataset-1's (the
    head 8, the rest 0-6). Their mean posture differs in the arms' roll (30 deg): style or actor,
    not which way a bone points."""
    path = next((data_root / "bandai2").glob("dataset-2_walk_normal_*.bvh.xz"))
    assert describe(path).rig == "bandai1" and load_recording(path, "bvh").rig.name == "bandai1"  # detected too
    walks = {
        dataset: [f for f in discover(data_root, dataset) if f.category == "walk" and f.subject == "normal"][:8]
        for dataset in ("bandai1", "bandai2")
    }
    one, two = (_bone_angles_from_up_deg(walks[d]) for d in ("bandai1", "bandai2"))
    assert one["l_thigh"] > 150 and one["pelvis"] < 10  # upright: thighs down, pelvis up
    assert {s: round(two[s] - one[s]) for s in SEGMENTS if abs(two[s] - one[s]) > 10} == {}
