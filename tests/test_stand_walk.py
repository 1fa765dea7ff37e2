"""The stand-walk calibration (a still N-pose, then a walk) on synthetic suits made from mocap walks:
as good as tpose-moves on the same recording, and refused with a reason when it cannot be done."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.variance import SourceCalibrations
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.calibration import CalibrationError
from imu_pose.datasets import describe
from imu_pose.front_end import StreamingFrontEnd
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.stand_walk import StandWalkSettings
from imu_pose.synthetic import SensorStream, synthesize
from service.protocol_comparison import compare

WALK = "bandai1/dataset-1_walk_normal_001.bvh.gz"  # 6.5 s of walking straight ahead


def _suit(data_root, preset="legs4", protocol="stand-walk", path=WALK, seed=4, motion=None):
    file = describe(data_root / path)
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    if motion is not None:
        recording = replace(recording, motion=motion(recording.motion))
    return synthesize(recording, PRESETS[preset].segments, noise=NOISE_PROFILES["mems"], seed=seed, protocol=protocol)


def _pushed(streams: dict[str, SensorStream], rate_hz: float, batch: int | None = None,
            settings: StandWalkSettings | None = None) -> StreamingFrontEnd:  # fmt: skip
    """A stand-walk front end fed whole streams one after the other, or ``batch`` samples of each in turn."""
    front = StreamingFrontEnd(tuple(streams), rate_hz, protocol="stand-walk", stand_walk_settings=settings)
    n = max(len(s.t_s) for s in streams.values())
    for start in range(0, n, batch or n):
        for segment, s in streams.items():
            part = slice(start, start + (batch or n))
            if len(s.t_s[part]):
                front.push(segment, s.t_s[part], s.gyr_rad_s[part], s.acc_m_s2[part], s.mag_ut[part])
    return front


@pytest.mark.parametrize("preset", ["legs4", "sparse8", "full"])
def test_stand_walk_calibrates_as_well_as_tpose_moves(data_root, preset):
    weights = default_weights(preset)
    model, thigh = load_model(weights), load_thigh(default_thigh_weights())
    _, calibrations = calibrations_for(weights, default_thigh_weights())
    results = compare(describe(data_root / WALK), preset, 4, model, thigh, calibrations or SourceCalibrations())
    walk, tpose = results["stand-walk"], results["tpose-moves"]
    assert abs(walk["facing_error_deg"]) < 5.0
    # Averaged over the segments: each sensor's noise (its accelerometer bias above all) is drawn
    # anew for each suit, so one segment's error differs between the two by that alone.
    walk_deg, tpose_deg = (np.mean(list(r["segment_rms_deg"].values())) for r in (walk, tpose))
    assert walk_deg < tpose_deg + 1.0 and max(walk["segment_rms_deg"].values()) < 5.0
    assert walk["knee_rmse_deg"] < tpose["knee_rmse_deg"] + 1.0


def test_the_stretches_found_do_not_depend_on_batching(data_root):
    suit = _suit(data_root)
    whole, batched = _pushed(suit.streams, suit.rate_hz), _pushed(suit.streams, suit.rate_hz, batch=3)
    assert whole.spans is not None and whole.spans == batched.spans
    assert 0.0 <= whole.spans.still_s[0] < 0.2 and abs(whole.spans.still_s[1] - 3.0) < 0.2  # the N-pose: 0-3 s
    assert whole.spans.walk_s[0] >= whole.spans.still_s[1]
    assert whole.calibration.facing_rad == pytest.approx(batched.calibration.facing_rad, abs=1e-9)
    assert whole.ready_s == batched.ready_s == pytest.approx(whole.spans.walk_s[1], abs=0.011)


def test_no_still_pose_is_refused(data_root):
    suit = _suit(data_root)
    walking = {s: SensorStream(*(x[st.t_s >= 3.5] for x in (st.t_s, st.gyr_rad_s, st.acc_m_s2, st.mag_ut)))
               for s, st in suit.streams.items()}  # fmt: skip
    with pytest.raises(CalibrationError, match="no still standing pose"):
        _pushed(walking, suit.rate_hz, settings=StandWalkSettings(max_still_wait_s=2.0))


def test_standing_on_without_walking_is_refused(data_root):
    suit = _suit(data_root, path="bandai1/dataset-1_bow_normal_001.bvh.gz")  # bows: the legs hardly move
    with pytest.raises(CalibrationError, match="no walking within 1 s"):
        _pushed(suit.streams, suit.rate_hz, settings=StandWalkSettings(max_walk_wait_s=1.0))


def test_turning_while_walking_is_refused(data_root):
    def turning(motion):  # the whole walk turning left at 45 deg/s about the vertical
        turn = Rotation.from_rotvec(np.outer(np.arange(motion.n_frames) / motion.rate_hz * np.radians(45.0),
                                             [0.0, 1.0, 0.0]))  # fmt: skip
        quats, translations = motion.local_quats.copy(), np.array(motion.translations_m)
        quats[:, 0] = (turn * Rotation.from_quat(quats[:, 0])).as_quat()
        translations[:, 0] = turn.apply(translations[:, 0])
        return replace(motion, local_quats=quats, translations_m=translations)

    suit = _suit(data_root, motion=turning)
    with pytest.raises(CalibrationError, match="turning while walking"):
        _pushed(suit.streams, suit.rate_hz)
