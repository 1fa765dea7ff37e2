"""The same CMU trials read from the exp-map and the BVH copies agree on both knees.

The two copies were converted by different tools from different skeletons: measured here, the
knee curves differ by 1.8 to 3.7 deg RMSE (07_01 worst: the exp-map copy clamps the knee at 0 deg
where the BVH reads 5 deg). A wrong joint, axis or sign convention gives tens of degrees.
"""

import numpy as np
import pytest

from imu_pose.alignment import aligned_rmse
from imu_pose.canonical import segment_orientations
from imu_pose.recording import load_recording

PAIRS = [("walking_4", "07_01"), ("walking_5", "07_02"), ("walking_1", "02_01"), ("walking_2", "05_01")]


def _knees(recording):
    orientations = segment_orientations(recording.motion, recording.rig)
    flexion = {}
    for side in ("l", "r"):
        relative = orientations.rotation(f"{side}_thigh").inv() * orientations.rotation(f"{side}_shank")
        flexion[side] = relative.as_euler("XZY", degrees=True)[:, 0]
    return flexion


@pytest.mark.parametrize(("expmap", "bvh"), PAIRS)
def test_knee_flexion_agrees_across_formats(data_root, expmap, bvh):
    expmap_path = data_root / f"cmu_expmap/train/walking/{expmap}.txt.xz"
    bvh_path = data_root / f"cmu_bvh/{bvh}.bvh.gz"
    if not (expmap_path.is_file() and bvh_path.is_file()):
        pytest.skip("cross-format pair not in the shared data")
    from_expmap = _knees(load_recording(expmap_path, "cmu-expmap"))
    bvh_recording = load_recording(bvh_path, "bvh")
    from_bvh = _knees(bvh_recording)
    lead_in = bvh_recording.rig.lead_in_frames  # the BVH copy starts that much later
    for side in ("l", "r"):
        rmse, lag = aligned_rmse(from_expmap[side], from_bvh[side], max_lag=16)
        assert abs(lag - lead_in) <= 2, f"{side} knee: the copies should be aligned within 2 frames"
        assert rmse < 4.0, f"{side} knee RMSE {rmse:.2f} deg"
        expmap_part = from_expmap[side][lead_in:]
        n = min(len(expmap_part), len(from_bvh[side]))
        assert np.corrcoef(expmap_part[:n], from_bvh[side][:n])[0, 1] > 0.98
