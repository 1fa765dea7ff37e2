"""Synthetic IMU streams from mocap, and the VQF front end on them."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.noise import NOISE_PROFILES
from imu_pose.orientation import OrientationFilter, estimate
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import CANONICAL_TO_ENU, MagneticDisturbance, earth_field_ut, synthesize


@pytest.fixture(scope="module")
def walk(data_root):
    return load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")


def _sensor_truth(suit, segment):
    truth = Rotation.from_quat(suit.truth.quats[:, suit.truth.segments.index(segment)])
    return truth * suit.mounts[segment].rotation  # sensor -> world


def test_noise_free_gyro_integrates_to_the_mocap_orientation(walk):
    suit = synthesize(walk, PRESETS["full"].segments, noise=NOISE_PROFILES["none"], seed=1)
    for segment in ("pelvis", "r_thigh", "l_forearm"):
        stream, sensor = suit.streams[segment], _sensor_truth(suit, segment)
        orientation = sensor[0]
        for k in range(1, len(stream.t_s)):
            orientation = orientation * Rotation.from_rotvec(stream.gyr_rad_s[k] / suit.rate_hz)
            if k % 100 == 0:
                assert (orientation * sensor[k].inv()).magnitude() < 1e-9
        assert np.degrees(np.abs(stream.gyr_rad_s).max()) > 50, "the walk should turn the sensors"


def test_noise_free_accelerometer_at_rest_reads_plus_g_up(walk):
    suit = synthesize(walk, PRESETS["legs4"].segments, noise=NOISE_PROFILES["none"], seed=2)
    still = suit.sample_times_s < 2.9
    for segment in PRESETS["legs4"].segments:
        stream, sensor = suit.streams[segment], _sensor_truth(suit, segment)
        up = sensor[still].inv().apply([0.0, 1.0, 0.0])
        np.testing.assert_allclose(stream.acc_m_s2[still], 9.81 * up, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(stream.gyr_rad_s[still], axis=1), 0.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(stream.mag_ut, axis=1), np.linalg.norm(earth_field_ut()), atol=1e-9)


def test_mems_noise_drops_and_jitters_with_a_seed(walk):
    a = synthesize(walk, ("pelvis",), noise=NOISE_PROFILES["mems"], seed=5)
    b = synthesize(walk, ("pelvis",), noise=NOISE_PROFILES["mems"], seed=5)
    clean = synthesize(walk, ("pelvis",), noise=NOISE_PROFILES["none"], seed=5)
    np.testing.assert_array_equal(a.streams["pelvis"].gyr_rad_s, b.streams["pelvis"].gyr_rad_s)
    assert len(a.streams["pelvis"].t_s) <= len(clean.streams["pelvis"].t_s)
    jitter = a.streams["pelvis"].t_s - np.round(a.streams["pelvis"].t_s * 100) / 100
    assert 10e-6 < np.std(jitter) < 100e-6


def test_magnetic_disturbance_changes_only_its_span(walk):
    disturbance = MagneticDisturbance(5.0, 1.0, (30.0, 0.0, 0.0), ("pelvis",))
    suit = synthesize(walk, ("pelvis", "l_thigh"), noise=NOISE_PROFILES["none"], seed=3, disturbances=(disturbance,))
    field = np.linalg.norm(suit.streams["pelvis"].mag_ut, axis=1)
    span = (suit.sample_times_s >= 5.0) & (suit.sample_times_s < 6.0)
    assert np.all(np.abs(field[span] - 49.0) > 1.0) and np.allclose(field[~span], 49.0)
    assert np.allclose(np.linalg.norm(suit.streams["l_thigh"].mag_ut, axis=1), 49.0)


@pytest.mark.parametrize(("noise", "limit_deg"), [("none", 3.0), ("mems", 8.0)])
def test_vqf_tracks_synthetic_sensors_in_enu(walk, noise, limit_deg):
    """Without noise VQF follows within a few degrees; MEMS accelerometer bias tilts (and through
    the 65 deg field inclination turns) its estimate by a constant few degrees more, which the
    sensor-to-segment calibration absorbs."""
    suit = synthesize(walk, ("pelvis", "r_thigh"), noise=NOISE_PROFILES[noise], seed=4)
    for segment in ("pelvis", "r_thigh"):
        stream = suit.streams[segment]
        wxyz = estimate(stream.gyr_rad_s, stream.acc_m_s2, stream.mag_ut, suit.rate_hz)
        index = np.searchsorted(suit.sample_times_s, stream.t_s - 1e-3)
        truth = CANONICAL_TO_ENU * _sensor_truth(suit, segment)[index]
        error = (Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]) * truth.inv()).magnitude()
        assert np.degrees(np.sqrt(np.mean(error**2))) < limit_deg


def test_streaming_filter_equals_batch(walk):
    suit = synthesize(walk, ("pelvis",), noise=NOISE_PROFILES["mems"], seed=6)
    stream = suit.streams["pelvis"]
    batch = estimate(stream.gyr_rad_s, stream.acc_m_s2, stream.mag_ut, suit.rate_hz)
    streaming = OrientationFilter(suit.rate_hz)
    one_by_one = np.array(
        [streaming.update(g, a, m) for g, a, m in zip(stream.gyr_rad_s, stream.acc_m_s2, stream.mag_ut, strict=True)]
    )
    np.testing.assert_array_equal(one_by_one, batch)
