"""The compiled live frame against the numpy path it replaces in the service (the reference).

Random tracks, mountings and facings; frame times on, near and between samples (snapping both
ways), and pelvis headings and thigh angles that wrap past ±π between the two frames.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fusion.thigh import frame_thigh_features, thigh_angles_rad, thigh_features
from imu_pose.calibration import Calibration
from imu_pose.canonical import SegmentOrientations
from imu_pose.front_end import StreamingFrontEnd
from imu_pose.presets import PRESETS, heading_rad, joint_tokens

RATE_HZ = 100.0


def _front_end(preset: str, seed: int) -> StreamingFrontEnd:
    """A calibrated front end whose sensors hold a few jittered samples each."""
    rng = np.random.default_rng(seed)
    segments = PRESETS[preset].segments
    mounting = {s: Rotation.random(random_state=seed * 100 + i) for i, s in enumerate(segments)}
    front = StreamingFrontEnd(segments, RATE_HZ, calibration=Calibration(mounting, float(rng.uniform(-np.pi, np.pi))))
    for i, track in enumerate(front.sensors.values()):
        n = int(rng.integers(1, 6)) if seed % 3 else 4  # equal counts (the live case) or padded ones
        times = 1.0 + np.arange(n) / RATE_HZ + rng.normal(0.0, 2e-4, n)
        track.times, track.wxyz = [times], [Rotation.random(n, random_state=seed * 1000 + i).as_quat()[:, [3, 0, 1, 2]]]
    return front


def _reference(front: StreamingFrontEnd, before_s: float, t_s: float, preset: str) -> tuple[np.ndarray, np.ndarray]:
    """What the service computed before: numpy's orientations, then ``joint_tokens``' last frame."""
    sensors = front.orientations(np.array([before_s, t_s]))
    shank = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (2, 1, 4))
    orientations = SegmentOrientations(
        sensors.rate_hz, (*sensors.segments, "r_shank"), np.concatenate([sensors.quats, shank], axis=1)
    )
    return joint_tokens(orientations, PRESETS[preset])[-1], orientations.quats


@pytest.mark.parametrize("preset", list(PRESETS))
def test_a_live_frame_equals_the_numpy_path(preset: str):
    wraps = 0
    for seed in range(40):
        front = _front_end(preset, seed)
        first = min(track.times[0][0] for track in front.sensors.values())
        for t_s in (first + 0.02, first + 0.0201, first + 0.015, first - 0.01):  # on, near, between, before
            tokens, orientations = front.frame_tokens(t_s - 0.02, t_s, PRESETS[preset])
            reference_tokens, reference_quats = _reference(front, t_s - 0.02, t_s, preset)
            np.testing.assert_allclose(tokens, reference_tokens, atol=1e-9)
            np.testing.assert_allclose(orientations.quats, reference_quats, atol=1e-12)
            assert orientations.segments[-1] == "r_shank" and orientations.rate_hz == pytest.approx(50.0)
            headings = heading_rad(reference_quats[:, 0])
            wraps += abs(headings[1] - headings[0]) >= np.pi
    assert wraps > 10  # the unwrap's other branch was taken too


def test_a_live_frames_thigh_features_equal_numpys():
    rotations = Rotation.random(400, random_state=7).as_quat().reshape(200, 2, 4)
    rotations[::7, 1] *= -1.0  # the same rotations, the other sign
    wraps = 0
    for pair in rotations:
        reference = thigh_features(pair, 50.0)
        np.testing.assert_allclose(frame_thigh_features(pair, 50.0), reference[-1], rtol=1e-6, atol=1e-6)
        assert frame_thigh_features(pair, 50.0).dtype == np.float32
        sagittal = thigh_angles_rad(pair)[:, 0]
        wraps += abs(sagittal[1] - sagittal[0]) >= np.pi  # the rate is that of the unwrapped angle
    assert wraps > 10
