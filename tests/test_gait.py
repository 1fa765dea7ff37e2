"""The thigh's gait detector, and the fusion holding the thigh estimate back outside gait."""

import numpy as np
import pytest

from aepm.windows import MODEL_RATE_HZ, track_from_file
from fusion.calibrated import CalibratedFusion, SourceEstimate
from fusion.gait import GaitSettings, ThighGaitDetector
from fusion.kalman import FusionSettings
from fusion.thigh import thigh_features
from imu_pose.datasets import describe

T_S = np.arange(0.0, 6.0, 1.0 / MODEL_RATE_HZ)


def _in_gait(sagittal_deg: np.ndarray) -> np.ndarray:
    detector = ThighGaitDetector(GaitSettings(), MODEL_RATE_HZ)
    return np.array([detector.update(float(a)) for a in sagittal_deg])


def test_a_thigh_swinging_as_in_gait_is_gait_after_a_second_of_it():
    in_gait = _in_gait(5.0 + 18.0 * np.sin(2 * np.pi * T_S))  # -13 to 23 deg, once a second
    first = np.flatnonzero(in_gait)[0]
    assert 1.9 <= first / MODEL_RATE_HZ <= 2.1  # a full window, then a second of gait-like windows
    assert in_gait[first:].all()


@pytest.mark.parametrize(
    "sagittal_deg",
    [
        70.0 + 2.0 * np.sin(2 * np.pi * T_S),  # seated
        30.0 + 25.0 * np.sin(2 * np.pi * 0.5 * T_S),  # crouching and rising: flexed past the band
        np.where(T_S < 0.6, 5.0 + 18.0 * np.sin(2 * np.pi * T_S), 5.0),  # one short swing, then still
        5.0 + 0.5 * np.sin(2 * np.pi * T_S),  # standing
    ],
)
def test_a_thigh_that_does_not_swing_as_in_gait_never_is(sagittal_deg):
    assert not _in_gait(sagittal_deg).any()


def test_a_gap_in_the_thighs_samples_starts_the_detector_again():
    sagittal_deg = 5.0 + 18.0 * np.sin(2 * np.pi * T_S)
    sagittal_deg[150] = np.nan
    in_gait = _in_gait(sagittal_deg)
    assert in_gait[149] and not in_gait[150:249].any() and in_gait[249:].all()  # 50 + 50 frames again


@pytest.mark.parametrize(("file", "low", "high"), [("walking_1", 0.7, 1.0), ("sitting_1", 0.0, 0.05)])
def test_on_recorded_motion_walking_is_gait_and_sitting_is_not(data_root, file, low, high):
    track = track_from_file(describe(data_root / f"h36m/S1/{file}.txt.xz"), "full")
    sagittal_deg = np.degrees(thigh_features(track.thigh_quats, MODEL_RATE_HZ)[:, 0])
    assert low <= _in_gait(sagittal_deg).mean() <= high


def test_outside_gait_the_thigh_is_held_back_while_aepm_estimates_and_carries_it_alone():
    settings = FusionSettings(sources=("aepm", "thigh"))
    held, alone = CalibratedFusion(settings), CalibratedFusion(settings)
    for k in range(100):
        t_s = k / MODEL_RATE_HZ
        step = held.step(t_s, SourceEstimate(60.0, 25.0), SourceEstimate(90.0, 25.0), thigh_in_gait=False)
        reference = alone.step(t_s, SourceEstimate(60.0, 25.0), None)
        assert step.fused.angle_deg == pytest.approx(reference.fused.angle_deg)
        assert step.fused.status == "ok"  # the thigh's sensor works: nothing is missing
    assert held.filter.counters.held_back == {"thigh": 100} and "thigh" not in held.filter.counters.accepted
    # AEPM's estimates stop: the thigh estimate, gait or not, is then all there is
    for k in range(100, 150):
        step = held.step(k / MODEL_RATE_HZ, None, SourceEstimate(90.0, 25.0), thigh_in_gait=False)
    assert step.fused.status == "degraded" and step.fused.angle_deg == pytest.approx(90.0, abs=1.0)
