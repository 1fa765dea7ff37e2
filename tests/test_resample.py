import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.canonical import segment_orientations
from imu_pose.motion import Motion
from imu_pose.presets import knee_flexion_deg
from imu_pose.recording import load_recording
from imu_pose.resample import resample
from imu_pose.skeleton import Skeleton


def test_slerp_of_a_steady_turn_is_exact():
    skeleton = Skeleton(("root",), (-1,), np.zeros((1, 3)))
    rate_hz, omega = 120.0, np.array([0.3, -1.2, 0.5])  # rad/s
    times = np.arange(121) / rate_hz
    quats = Rotation.from_rotvec(times[:, None] * omega).as_quat()[:, None]
    motion = Motion("steady", "test", rate_hz, skeleton, quats, np.zeros((121, 1, 3)))
    at_50 = resample(motion, 50.0)
    assert at_50.n_frames == 51 and at_50.rate_hz == 50.0
    expected = Rotation.from_rotvec((np.arange(51) / 50.0)[:, None] * omega)
    got = Rotation.from_quat(at_50.local_quats[:, 0])
    assert np.max((got * expected.inv()).magnitude()) < 1e-9


def test_120_to_50_and_back_keeps_the_knee(data_root):
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    original = knee_flexion_deg(segment_orientations(recording.motion, recording.rig))
    there_and_back = resample(resample(recording.motion, 50.0), 120.0)
    again = knee_flexion_deg(segment_orientations(there_and_back, recording.rig))
    n = len(again)
    assert n >= len(original) - 3
    assert np.sqrt(np.mean((again - original[:n]) ** 2)) < 0.5


def test_every_source_rate_reaches_the_model_rate(data_root):
    for relative, format, source_hz in (
        ("h36m/S1/walking_1.txt.xz", "h36m", 50.0),
        ("cmu_bvh/07_01.bvh.gz", "bvh", 120.0),
        ("bandai1/dataset-1_walk_normal_001.bvh.gz", "bvh", 30.0),
    ):
        motion = load_recording(data_root / relative, format).motion
        assert motion.rate_hz == source_hz
        for target_hz in (50.0, 60.0):
            resampled = resample(motion, target_hz)
            assert abs(resampled.duration_s - motion.duration_s) <= 1.0 / min(target_hz, source_hz)
