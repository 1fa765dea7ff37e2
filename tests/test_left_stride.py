"""The left knee half a stride earlier: against a plain reference, on a synthetic walk, and in the filter."""

import numpy as np
import pytest

from fusion.calibrated import CalibratedFusion, SourceEstimate
from fusion.kalman import FusionSettings
from fusion.left_stride import LeftStride, LeftStrideSettings, left_stride_series
from fusion.variance import SourceCalibrations, VarianceModel, load_calibrations, save_calibrations

RATE_HZ = 50.0


def knee_walk_deg(t_s: np.ndarray, stride_s: float) -> np.ndarray:
    """A knee in gait: a big swing flexion and a small stance one, each stride."""
    phase = 2 * np.pi * t_s / stride_s
    return 35.0 + 25.0 * np.sin(phase) + 10.0 * np.sin(2 * phase + 0.6)


def plain_left_stride(left: np.ndarray, reference: np.ndarray, k: int, s: LeftStrideSettings) -> tuple | None:
    """The estimate at frame ``k`` spelt out: every lag's correlation over the window, one by one."""
    if k + 1 < s.window_frames + s.max_lag_frames:
        return None
    ref = reference[k + 1 - s.window_frames : k + 1]
    best = max(
        range(s.min_lag_frames, s.max_lag_frames + 1),
        key=lambda lag: np.corrcoef(left[k + 1 - s.window_frames - lag : k + 1 - lag], ref)[0, 1],
    )
    delayed = left[k + 1 - s.window_frames - best : k + 1 - best]
    difference = delayed - ref
    return left[k - best], max(float(np.mean((difference - difference.mean()) ** 2)), s.min_var_deg2)


def test_the_streaming_source_equals_the_plain_reference():
    rng = np.random.default_rng(0)
    t = np.arange(600) / RATE_HZ
    left = knee_walk_deg(t, 1.1) + rng.normal(0, 2.0, len(t))
    reference = knee_walk_deg(t - 0.55, 1.1) + rng.normal(0, 4.0, len(t))
    source, settings = LeftStride(), LeftStrideSettings()
    for k in range(len(t)):
        got, want = source.update(left[k], reference[k]), plain_left_stride(left, reference, k, settings)
        assert (got is None) == (want is None)
        if got is not None:
            assert got == pytest.approx(want, rel=1e-9)


def test_it_finds_the_right_knee_in_a_walk_from_a_biased_compressed_estimate():
    # AEPM's estimate: the right knee's shape, too flexed and with a compressed range (as on new
    # people); the left knee half a stride earlier is the right knee itself.
    rng = np.random.default_rng(1)
    t = np.arange(1500) / RATE_HZ
    stride_s = 1.2
    right = knee_walk_deg(t, stride_s)
    left = knee_walk_deg(t + stride_s / 2, stride_s) + rng.normal(0, 1.0, len(t))  # half a stride ahead
    aepm = 12.0 + 0.6 * right + rng.normal(0, 3.0, len(t))
    mean, var = left_stride_series(left, aepm)
    ready = np.isfinite(mean)
    assert ready.sum() == len(t) - (100 + 40 - 1)
    assert np.sqrt(np.mean((mean[ready] - right[ready]) ** 2)) < 1.5
    assert np.sqrt(np.mean((aepm[ready] - right[ready]) ** 2)) > 8.0
    assert np.all(var[ready] >= 1.0)
    # no estimate while AEPM has had none within the window, nor while the left leg is silent
    aepm[700] = np.nan
    left_gap = left.copy()
    left_gap[1000] = np.nan
    mean_gap, _ = left_stride_series(left_gap, aepm)
    assert np.all(np.isnan(mean_gap[700:800])) and np.isfinite(mean_gap[800])
    assert np.all(np.isnan(mean_gap[1000:1140])) and np.isfinite(mean_gap[1140])


def test_the_filter_takes_the_source_in_gait_only_and_the_calibration_carries_it(tmp_path):
    with_left = SourceCalibrations(left=VarianceModel())
    path = tmp_path / "variance.json"
    save_calibrations(with_left, {"split": "calibration"}, path)
    assert load_calibrations(path) == with_left
    save_calibrations(SourceCalibrations(), {"split": "calibration"}, path)
    assert load_calibrations(path).left is None  # a file without it: the source is off

    t = np.arange(400) / RATE_HZ
    right = knee_walk_deg(t, 1.2)
    left = knee_walk_deg(t + 0.6, 1.2)
    aepm = 15.0 + right  # a biased AEPM the left stride corrects

    def fused_error_deg(calibrations: SourceCalibrations, in_gait: bool) -> float:
        fusion = CalibratedFusion(FusionSettings(), calibrations)
        errors = []
        for k in range(len(t)):
            step = fusion.step(t[k], SourceEstimate(aepm[k], 25.0), None, in_gait, left[k])
            errors.append(step.fused.angle_deg - right[k])
        return float(np.sqrt(np.mean(np.square(errors[200:]))))

    alone = fused_error_deg(SourceCalibrations(), True)
    assert alone == pytest.approx(15.0, abs=0.5)
    assert fused_error_deg(with_left, True) < 0.5 * alone
    assert fused_error_deg(with_left, False) == pytest.approx(alone, abs=1e-9)
