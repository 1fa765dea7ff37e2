import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.canonical import segment_orientations
from imu_pose.presets import PRESETS, joint_tokens, knee_euler_deg, knee_flexion_deg, paper_tokens
from imu_pose.recording import load_recording
from tests.helpers import turned_about_vertical

# A walk for every rig that has one: (path under the data root, format)
WALKS = [
    ("h36m/S5/walking_1.txt.xz", "h36m"),
    ("cmu_expmap/train/walking/walking_4.txt.xz", "cmu-expmap"),
    ("cmu_bvh/07_01.bvh.gz", "bvh"),
    ("bandai1/dataset-1_walk_normal_001.bvh.gz", "bvh"),
]
# One recording of every built-in rig (cmu_asf_bvh has jumps only).
RIG_SAMPLES = [*WALKS, ("cmu_bvh/16_01.bvh.gz", "bvh")]


def _load(data_root, relative, format):
    path = data_root / relative
    if not path.is_file():
        pytest.skip(f"{relative} not in the shared data")
    return load_recording(path, format, rate_hz=120.0 if "16_" in relative else None)


def test_h36m_knee_flexion_is_its_exp_map_component(data_root):
    for name in ("walking_1", "sittingdown_2", "phoning_1"):
        recording = _load(data_root, f"h36m/S5/{name}.txt.xz", "h36m")
        flexion = knee_flexion_deg(segment_orientations(recording.motion, recording.rig))
        knee = recording.motion.raw_expmap[:, 3]  # row 0 translation, row 1 root, row 3 = joint 2
        assert np.all(knee[:, 1:] == 0), "the Human3.6M knee has one degree of freedom"
        np.testing.assert_allclose(np.abs(flexion), np.degrees(np.abs(knee[:, 0])), atol=1e-6)
        # The file's sign is the row-vector convention: flexion is the negated component.
        np.testing.assert_allclose(flexion, -np.degrees(knee[:, 0]), atol=1e-6)


@pytest.mark.parametrize(("relative", "format"), RIG_SAMPLES)
def test_turning_the_whole_motion_changes_no_model_input(data_root, relative, format):
    recording = _load(data_root, relative, format)
    turned = turned_about_vertical(recording.motion, 1.234)
    before = segment_orientations(recording.motion, recording.rig)
    after = segment_orientations(turned, recording.rig)
    for preset in PRESETS.values():
        np.testing.assert_allclose(joint_tokens(after, preset), joint_tokens(before, preset), atol=1e-6)
    np.testing.assert_allclose(knee_flexion_deg(after), knee_flexion_deg(before), atol=1e-6)
    if recording.motion.raw_expmap is not None and format == "h36m":
        np.testing.assert_array_equal(paper_tokens(recording.motion.raw_expmap).shape[1:], (16, 3))


@pytest.mark.parametrize(("relative", "format"), WALKS)
def test_walks_look_like_walks_in_every_rig(data_root, relative, format):
    """The T-pose of each rig mapping is right: walking people stand upright, arms and legs hang."""
    recording = _load(data_root, relative, format)
    orientations = segment_orientations(recording.motion, recording.rig)
    flexion = knee_flexion_deg(orientations)
    assert -10 < flexion.min() < 15 and 45 < flexion.max() < 90
    down = np.array([0.0, -1.0, 0.0])
    up = -down
    for segment in ("pelvis", "sternum", "head"):
        assert np.median(orientations.rotation(segment).apply(up) @ up) > 0.85, segment
    for segment in ("l_thigh", "r_thigh", "l_shank", "r_shank"):
        assert np.median(orientations.rotation(segment).apply(down) @ down) > 0.8, segment
    for segment, bone in (("l_upper_arm", [1, 0, 0]), ("r_upper_arm", [-1, 0, 0])):
        assert np.median(orientations.rotation(segment).apply(bone) @ down) > 0.7, segment
    # The knee is close to a hinge: ab/adduction and axial rotation stay small.
    assert np.percentile(np.abs(knee_euler_deg(orientations)[:, 1:]), 95) < 15


def test_zero_pose_of_cmu_bvh_is_the_t_pose(data_root):
    recording = _load(data_root, "cmu_bvh/07_01.bvh.gz", "bvh")
    motion = recording.motion
    zero = type(motion)(
        motion.source,
        motion.format,
        motion.rate_hz,
        motion.skeleton,
        np.tile([0.0, 0.0, 0.0, 1.0], (1, motion.skeleton.n_joints, 1)),
        motion.skeleton.offsets_m[None],
    )
    orientations = segment_orientations(zero, recording.rig)
    angles = Rotation.from_quat(orientations.quats.reshape(-1, 4)).magnitude()
    np.testing.assert_allclose(angles, 0.0, atol=1e-12)
