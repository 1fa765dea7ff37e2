"""Calibration and the whole IMU front end on synthetic suits, against the mocap truth."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from aepm.windows import track_from_file, track_from_imu
from imu_pose.calibration import CalibrationError
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import describe
from imu_pose.front_end import StreamingFrontEnd, _SensorTrack, run_front_end, slerp_tracks
from imu_pose.noise import NOISE_PROFILES
from imu_pose.orientation import OrientationFilter, OrientationSettings
from imu_pose.presets import PRESETS, joint_tokens
from imu_pose.recording import load_recording
from imu_pose.resample import resample
from imu_pose.synthetic import CANONICAL_TO_ENU, synthesize


def _rms_error_deg(wxyz: np.ndarray, truth: Rotation) -> float:
    error = (Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]) * truth.inv()).magnitude()
    return float(np.degrees(np.sqrt(np.mean(error**2))))


def _true_facing_deg(truth) -> float:
    pelvis = truth.quats[0, 0]
    heading = np.degrees(2 * np.arctan2(pelvis[1], pelvis[3]))
    return (heading + 360.0) % 360.0 - 180.0  # the T-pose faces the first frame's heading


@pytest.mark.parametrize("preset", ["full", "legs4"])
def test_imu_joint_angles_follow_the_mocap(data_root, preset):
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    segments = PRESETS[preset].segments
    suit = synthesize(recording, segments, noise=NOISE_PROFILES["mems"], seed=3)
    truth = segment_orientations(resample(recording.motion, 50.0), recording.rig)
    frame_times = suit.motion_start_s + np.arange(truth.n_frames) / 50.0
    result = run_front_end(suit.streams, suit.rate_hz, frame_times)
    facing_error = (np.degrees(result.calibration.facing_rad) - _true_facing_deg(truth) + 180) % 360 - 180
    assert abs(facing_error) < 3.0
    # The right shank has no sensor: take it from the truth to form the same tokens.
    orientations = replace(
        result.orientations,
        rate_hz=50.0,
        segments=(*result.orientations.segments, "r_shank"),
        quats=np.concatenate([result.orientations.quats, truth.quats[:, [truth.segments.index("r_shank")]]], axis=1),
    )
    from_imu, from_mocap = joint_tokens(orientations, PRESETS[preset]), joint_tokens(truth, PRESETS[preset])
    for token in range(1, PRESETS[preset].n_tokens - 1):
        error = (
            Rotation.from_rotvec(from_imu[:, token]).inv() * Rotation.from_rotvec(from_mocap[:, token])
        ).magnitude()
        assert np.degrees(np.sqrt(np.mean(error**2))) < 5.0, PRESETS[preset].token_names[token]


def test_movement_during_calibration_is_refused(data_root):
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=3)
    with pytest.raises(CalibrationError, match=r"moved during calibration \(gyro rms"):
        run_front_end(suit.streams, suit.rate_hz, np.array([5.0]), still_span_s=(4.5, 7.5))  # spans the knee raise
    with pytest.raises(CalibrationError, match="still pose too short"):
        run_front_end(suit.streams, suit.rate_hz, np.array([5.0]), still_span_s=(0.5, 1.0))


@pytest.mark.parametrize("preset", ["sparse8", "legs4"])
def test_facing_comes_from_the_protocol_whatever_the_activity(data_root, preset):
    """Posing hardly moves the legs or turns the joints about one axis: the facing must come from
    the protocol's moves, not the activity."""
    recording = load_recording(data_root / "h36m/S5/posing_1.txt.xz", "h36m")
    suit = synthesize(recording, PRESETS[preset].segments, noise=NOISE_PROFILES["mems"], seed=8)
    truth = segment_orientations(resample(recording.motion, 50.0), recording.rig)
    result = run_front_end(suit.streams, suit.rate_hz, suit.motion_start_s + np.arange(50) / 50.0)
    facing_error = (np.degrees(result.calibration.facing_rad) - _true_facing_deg(truth) + 180) % 360 - 180
    assert abs(facing_error) < 3.0


def test_calibration_without_the_moves_is_refused(data_root):
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=3)
    with pytest.raises(CalibrationError, match="too little joint movement"):
        run_front_end(suit.streams, suit.rate_hz, np.array([9.0]), facing_span_s=(0.5, 2.75))


def test_a_filter_settled_on_the_still_pose_holds_it(data_root):
    """Settling replays the still samples with the gyroscope bias set to their mean: at every
    sample of the last pass the filter is within a fraction of a degree of the truth (without an
    accelerometer offset, which tilts a sensor's estimate by design)."""
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    noise = replace(NOISE_PROFILES["mems"], acc_bias_m_s2=0.0)
    suit = synthesize(recording, ("pelvis", "r_thigh"), noise=noise, seed=5)
    for segment in ("pelvis", "r_thigh"):
        stream = suit.streams[segment]
        still = (stream.t_s >= 0.25) & (stream.t_s < 2.75)
        index = np.searchsorted(suit.sample_times_s, stream.t_s[still] - 1e-3)
        truth = CANONICAL_TO_ENU * Rotation.from_quat(suit.truth.quats[index, suit.truth.segments.index(segment)])
        settled = OrientationFilter(suit.rate_hz).settle(
            stream.gyr_rad_s[still], stream.acc_m_s2[still], stream.mag_ut[still]
        )
        error = Rotation.from_quat(settled[:, [1, 2, 3, 0]]) * (truth * suit.mounts[segment].rotation).inv()
        assert np.degrees(error.magnitude()).max() < 0.75, segment


def test_segment_orientations_equal_scipys_products(data_root):
    """The calibration's turns, applied on plain arrays (``imu_pose.quaternions``), against scipy."""
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=3)
    calibration = run_front_end(suit.streams, suit.rate_hz, np.array([9.0])).calibration
    wxyz = {
        s: Rotation.random(5, random_state=i).as_quat()[:, [3, 0, 1, 2]] for i, s in enumerate(calibration.mounting)
    }
    subset = {s: wxyz[s] for s in ("r_thigh", "pelvis")}  # any of the sensors, in any order
    for given in (wxyz, subset):
        orientations = calibration.segment_orientations(given, 50.0)
        assert orientations.segments == tuple(s for s in calibration.mounting if s in given)
        for index, segment in enumerate(orientations.segments):
            sensor = Rotation.from_quat(given[segment][:, [1, 2, 3, 0]])
            reference = calibration.canonical_to_enu.inv() * sensor * calibration.mounting[segment].inv()
            relative = Rotation.from_quat(orientations.quats[:, index]).inv() * reference
            assert np.degrees(relative.magnitude()).max() < 1e-9


def test_streaming_front_end_fed_a_few_samples_at_a_time_equals_batch(data_root):
    """What the service will do with each message: the same filters, calibration and frames."""
    recording = load_recording(data_root / "cmu_bvh/07_01.bvh.gz", "bvh")
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=3)
    stream_end_s = min(stream.t_s[-1] for stream in suit.streams.values())
    frame_times = np.arange(suit.motion_start_s, stream_end_s, 1 / 50.0)
    batch = run_front_end(suit.streams, suit.rate_hz, frame_times)
    live = StreamingFrontEnd(tuple(suit.streams), suit.rate_hz)
    rng = np.random.default_rng(0)
    cursors = dict.fromkeys(suit.streams, 0)
    frames, n_done = [], 0
    while any(cursors[s] < len(st.t_s) for s, st in suit.streams.items()):
        for segment, stream in suit.streams.items():
            k, n = cursors[segment], int(rng.integers(1, 8))
            if k < len(stream.t_s):
                live.push(segment, stream.t_s[k : k + n], stream.gyr_rad_s[k : k + n], stream.acc_m_s2[k : k + n],
                          stream.mag_ut[k : k + n])  # fmt: skip
                cursors[segment] = k + n
        newest = min(t.last_t_s for t in live.sensors.values())
        due = frame_times[n_done:][frame_times[n_done:] - live.frame_snap_s <= newest]  # as the pipeline
        if live.calibration is not None and len(due):
            frames.append(live.orientations(due).quats)
            n_done += len(due)
            live.forget_before(due[-1])
    assert live.calibration.facing_rad == pytest.approx(batch.calibration.facing_rad, abs=1e-12)
    np.testing.assert_allclose(np.concatenate(frames), batch.orientations.quats, atol=1e-9)


def test_an_imu_track_scores_against_the_mocap_knee(data_root):
    """Through the front end every token but the knee comes from the IMUs; the (masked) knee token
    holds the mocap truth the evaluation scores against."""
    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    imu = track_from_imu(file, "sparse8", NOISE_PROFILES["mems"], seed=2)
    mocap = track_from_file(file, "sparse8")
    knee = PRESETS["sparse8"].knee_index
    assert imu.tokens.shape == mocap.tokens.shape
    np.testing.assert_allclose(imu.tokens[:, knee], mocap.tokens[:, knee], atol=1e-5)
    np.testing.assert_allclose(imu.knee_flexion_deg, mocap.knee_flexion_deg)
    sternum = (Rotation.from_rotvec(imu.tokens[:, 1]).inv() * Rotation.from_rotvec(mocap.tokens[:, 1])).magnitude()
    assert 0.0 < np.degrees(np.sqrt(np.mean(sternum**2))) < 5.0  # the sternum token: IMU, not a copy


def test_slerp_of_the_tracks_equals_scipys_slerp():
    """The compiled interpolation (live and offline) against scipy's ``Slerp``, the reference."""
    rng = np.random.default_rng(3)
    tracks = []
    for n in (1, 2, 40, 0):  # tracks of unequal lengths are padded; one without samples is the identity
        track = _SensorTrack("pelvis", 100.0, False, OrientationSettings())
        if n:
            times = np.sort(rng.uniform(0.0, 1.0, n))
            track.times, track.wxyz = [times], [Rotation.random(n, random_state=n).as_quat()[:, [3, 0, 1, 2]]]
        tracks.append(track)
    grid_s = np.concatenate([np.linspace(-0.1, 1.1, 50), tracks[2].times[0][[0, 5, -1]]])
    mine = slerp_tracks(tracks, grid_s)
    np.testing.assert_allclose(mine[:, 3], np.tile([1.0, 0.0, 0.0, 0.0], (len(grid_s), 1)))
    for index, track in enumerate(tracks[:3]):
        times, wxyz = track.times[0], track.wxyz[0]
        if len(times) == 1:
            reference = np.repeat(wxyz, len(grid_s), axis=0)
        else:
            slerp = Slerp(times, Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]))
            reference = slerp(np.clip(grid_s, times[0], times[-1])).as_quat()[:, [3, 0, 1, 2]]
        same_sign = np.sign(np.sum(mine[:, index] * reference, axis=1, keepdims=True))
        np.testing.assert_allclose(mine[:, index] * same_sign, reference, atol=1e-12)


def test_a_frame_time_next_to_a_sample_takes_that_sample_whatever_comes_after():
    """Snapping: within ``snap_s`` of a sample, that sample (so the frame need not wait for the next
    one); elsewhere the slerp; and the same either way before and after later samples arrive."""
    times = np.array([0.0, 0.0099, 0.0201, 0.03])
    wxyz = Rotation.random(4, random_state=7).as_quat()[:, [3, 0, 1, 2]]
    track = _SensorTrack("pelvis", 100.0, False, OrientationSettings())
    track.times, track.wxyz = [times], [wxyz]
    grid_s = np.array([0.01, 0.015, 0.02])
    snapped = slerp_tracks([track], grid_s, snap_s=0.001)[:, 0]

    def same_rotation(a: np.ndarray, b: np.ndarray) -> bool:  # q and -q are one rotation
        return bool(np.allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=1e-12))

    assert same_rotation(snapped[[0, 2]], wxyz[[1, 2]])
    assert same_rotation(snapped[1], slerp_tracks([track], grid_s[1:2])[0, 0])
    assert not same_rotation(snapped[1], wxyz[1]) and not same_rotation(snapped[1], wxyz[2])
    early = _SensorTrack("pelvis", 100.0, False, OrientationSettings())
    early.times, early.wxyz = [times[:2]], [wxyz[:2]]  # the frame at 0.01 s before the sample at 0.0201 s
    assert same_rotation(slerp_tracks([early], grid_s[:1], snap_s=0.001)[0, 0], snapped[0])
