"""The left-knee bias correction (aepm/left_knee_bias.py): its slow mean is causal and exact, the
mirrored track's masked knee is the left one, and a constant bias of the reference is removed."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aepm.evaluate import estimate_track
from aepm.left_knee_bias import (
    LeftKneeBias,
    StreamingSymmetry,
    causal_mean,
    corrected_right_deg,
    fit_range,
    left_knee_flexion_deg,
    mirrored,
)
from aepm.mirror import mirror_permutation, mirror_windows
from aepm.model import AEPM, AEPMConfig
from aepm.windows import TokenTrack, knee_index, n_tokens


def test_the_slow_mean_is_a_causal_exponential_mean_from_no_bias():
    x = np.random.default_rng(0).normal(size=300)
    alpha = 1.0 - np.exp(-1.0 / (2.0 * 50.0))
    expected, acc = [], 0.0
    for value in x:
        acc = (1 - alpha) * acc + alpha * value
        expected.append(acc)
    np.testing.assert_allclose(causal_mean(x, 2.0), expected, rtol=1e-10)
    # a constant bias is learnt as 1 - e^(-t/tau): 63 % of it after tau (2 s, 100 frames)
    assert causal_mean(np.full(101, 7.0), 2.0)[100] == pytest.approx(7.0 * (1 - np.exp(-101 / 100)))
    changed = x.copy()
    changed[200:] += 50.0  # a later frame changes nothing before it
    np.testing.assert_array_equal(causal_mean(changed, 2.0)[:200], causal_mean(x, 2.0)[:200])


def _track_with_knees(right_deg: np.ndarray, left_deg: np.ndarray) -> TokenTrack:
    tokens = np.random.default_rng(1).normal(size=(len(right_deg), n_tokens("full"), 3)).astype(np.float32) * 0.2
    right, left = knee_index("full"), int(mirror_permutation("full")[knee_index("full")])
    for index, flexion in ((right, right_deg), (left, left_deg)):
        tokens[:, index] = Rotation.from_euler("X", flexion[:, None], degrees=True).as_rotvec()
    return TokenTrack("synthetic", "walking", tokens, right_deg)


def test_the_mirrored_track_estimates_the_left_knee():
    right, left = np.linspace(5, 60, 80), np.linspace(40, 10, 80)
    track = _track_with_knees(right, left)
    np.testing.assert_allclose(left_knee_flexion_deg(track, "full"), left, atol=1e-4)
    flipped = mirrored(track, "full")
    np.testing.assert_allclose(flipped.knee_flexion_deg, left, atol=1e-4)
    # the knee the model masks and estimates is now the left one: its flexion survives the mirror
    np.testing.assert_allclose(left_knee_flexion_deg(flipped, "full"), right, atol=1e-4)


def test_a_constant_offset_of_both_knees_is_taken_off_by_symmetry():
    model = AEPM(AEPMConfig(n_tokens=n_tokens("full"), knee_index=knee_index("full"), n_heads=2)).eval()
    left = 20.0 + 10.0 * np.sin(np.linspace(0, 12, 400))
    track, first = _track_with_knees(left.copy(), left), model.config.n_frames - 1
    estimate = left[first:] + 7.0  # an estimate 7 deg too flexed where the knees flex alike
    corrected = corrected_right_deg(model, track, "full", estimate, LeftKneeBias("symmetry", 1.0))
    # the bias is learnt from none: after 5 tau (5 s, 250 frames) all but e^-5 of it is off
    settled = np.arange(len(estimate)) >= 250
    np.testing.assert_allclose(corrected[settled], left[first:][settled], atol=7.0 * np.exp(-5))
    assert np.all(np.diff(corrected - left[first:]) <= 1e-12)  # and it only ever shrinks


def test_the_streaming_symmetry_is_the_offline_one_frame_by_frame():
    model = AEPM(AEPMConfig(n_tokens=n_tokens("full"), knee_index=knee_index("full"), n_heads=2)).eval()
    right = 30.0 + 25.0 * np.sin(np.linspace(0, 20, 300))
    left = 35.0 + 25.0 * np.sin(np.linspace(0, 20, 300) + np.pi)  # half a cycle apart, 5 deg more flexed
    track, first = _track_with_knees(right, left), model.config.n_frames - 1
    estimate = right[first:] * 0.8 + 9.0  # a compressed range, as on new people
    offline = corrected_right_deg(model, track, "full", estimate, LeftKneeBias("symmetry", 3.0))
    stream = StreamingSymmetry("full", LeftKneeBias("symmetry", 3.0))
    live = [stream.update(float(e), track.tokens[first + k]) for k, e in enumerate(estimate)]
    np.testing.assert_allclose(live, offline, atol=1e-4)
    assert np.abs(offline - estimate).max() > 3.0
    # with a range map the two still agree, and it is the map of the plain correction
    ranged = LeftKneeBias("symmetry", 3.0, range_slope=0.9, range_offset_deg=2.0)
    offline_ranged = corrected_right_deg(model, track, "full", estimate, ranged)
    stream = StreamingSymmetry("full", ranged)
    live = [stream.update(float(e), track.tokens[first + k]) for k, e in enumerate(estimate)]
    np.testing.assert_allclose(live, offline_ranged, atol=1e-4)
    np.testing.assert_allclose(offline_ranged, 0.9 * offline + 2.0, atol=1e-9)


def test_the_range_fit_finds_the_map_and_weighs_every_recording_alike():
    rng = np.random.default_rng(0)
    corrected = [rng.uniform(0, 90, 2000), rng.uniform(0, 90, 200)]
    truth = [0.9 * c + 2.0 for c in corrected]
    assert fit_range(corrected, truth) == pytest.approx((0.9, 2.0), abs=1e-9)
    # a short recording off the line pulls the fit as hard as the long one on it
    truth[1] = corrected[1] + 10.0
    slope, offset = fit_range(corrected, truth)
    long_only, _ = fit_range(corrected[:1], truth[:1])
    assert long_only == pytest.approx(0.9) and 0.93 < slope < 0.98 and offset > 4.0


def test_on_a_symmetric_body_the_mirrored_pass_sees_the_right_estimates_error():
    model = AEPM(AEPMConfig(n_tokens=n_tokens("full"), knee_index=knee_index("full"), n_heads=2)).eval()
    knee_deg = 20.0 + 10.0 * np.sin(np.linspace(0, 12, 200))
    track = _track_with_knees(knee_deg, knee_deg)
    symmetric = (track.tokens + mirror_windows(track.tokens, "full")) / 2  # its own mirror image
    track = TokenTrack("synthetic", "walking", symmetric.astype(np.float32), knee_deg)
    estimate = estimate_track(model, track, "full").mean_deg
    # a slow mean this fast is the error itself: what is left is the truth
    corrected = corrected_right_deg(model, track, "full", estimate, LeftKneeBias("mirror", 1e-4))
    np.testing.assert_allclose(corrected, knee_deg[model.config.n_frames - 1 :], atol=1e-3)
    assert np.abs(estimate - knee_deg[model.config.n_frames - 1 :]).max() > 1.0  # there was an error


def test_a_bias_setting_outside_its_range_is_refused():
    with pytest.raises(ValueError, match="choose symmetry, mirror"):
        LeftKneeBias("median", 10.0)
    with pytest.raises(ValueError, match="must be > 0"):
        LeftKneeBias("mirror", 0.0)
    with pytest.raises(ValueError, match="implausible"):
        LeftKneeBias("symmetry", 10.0, range_slope=0.1)
    with pytest.raises(ValueError, match="implausible"):
        LeftKneeBias("symmetry", 10.0, range_offset_deg=45.0)
    with pytest.raises(ValueError, match="choose mean, median"):
        LeftKneeBias("symmetry", 10.0, centre="mode")


def test_the_median_centre_is_the_samples_median_where_the_mean_is_pulled_away():
    from aepm.evaluate import TrackEstimate

    # near a straight knee the samples spread one way: most at 3 deg, a few far up
    samples = np.array([[3.0], [3.5], [2.5], [3.0], [40.0]]) * np.ones((1, 4))
    estimate = TrackEstimate(np.zeros(4), samples, samples.mean(axis=0), samples.std(axis=0), np.zeros((4, 3)), None)
    assert LeftKneeBias("symmetry", 1.0, centre="median").centre_deg(estimate) == pytest.approx(np.full(4, 3.0))
    assert LeftKneeBias("symmetry", 1.0).centre_deg(estimate) == pytest.approx(np.full(4, 10.4))


def test_the_variance_is_fitted_on_the_corrected_series_the_service_publishes():
    from dataclasses import replace

    from fusion.fit_variance import held_out_series
    from fusion.thigh import ThighConfig, ThighRegressor

    model = AEPM(AEPMConfig(n_tokens=n_tokens("full"), knee_index=knee_index("full"), n_heads=2)).eval()
    right = 30.0 + 25.0 * np.sin(np.linspace(0, 20, 300))
    track = _track_with_knees(right, right + 6.0)
    thigh_quats = Rotation.from_euler("X", np.linspace(0, 40, len(right) + 1)[:, None], degrees=True).as_quat()
    track = replace(track, thigh_quats=thigh_quats.astype(np.float32))
    thigh = ThighRegressor(ThighConfig()).eval()
    bias = LeftKneeBias("symmetry", 2.0)
    raw = held_out_series(model, thigh, track, "full", "synthetic", "angles", "calibration")
    corrected = held_out_series(model, thigh, track, "full", "synthetic", "angles", "calibration", bias)
    expected = corrected_right_deg(model, track, "full", raw.aepm.mean_deg, bias)
    np.testing.assert_allclose(corrected.aepm.mean_deg, expected, atol=1e-6)
    assert np.abs(corrected.aepm.mean_deg - raw.aepm.mean_deg).max() > 3.0
    # the spread is the model's own, and the thigh estimator is not corrected
    np.testing.assert_allclose(corrected.aepm.var_deg2, raw.aepm.var_deg2, rtol=1e-6)
    np.testing.assert_array_equal(corrected.thigh.mean_deg, raw.thigh.mean_deg)

    # a fitted range: fitted on the calibration series only, mapping every series' AEPM mean
    from fusion.fit_variance import with_fitted_range

    calibration = replace(corrected, truth_deg=0.9 * corrected.aepm.mean_deg + 2.0)  # (an untrained model's
    fold = replace(corrected, split="fold", truth_deg=corrected.truth_deg + 50.0)  # own would be implausible)
    mapped, ranged = with_fitted_range([calibration, fold], bias)
    assert (ranged.range_slope, ranged.range_offset_deg) == pytest.approx((0.9, 2.0))
    assert (ranged.mode, ranged.tau_s) == (bias.mode, bias.tau_s)
    for before, after in zip([calibration, fold], mapped, strict=True):
        np.testing.assert_allclose(after.aepm.mean_deg, 0.9 * before.aepm.mean_deg + 2.0, atol=1e-6)
        np.testing.assert_array_equal(after.aepm.var_deg2, before.aepm.var_deg2)
    # and the corrected estimate with the fitted bias is the mapped series
    np.testing.assert_allclose(corrected_right_deg(model, track, "full", raw.aepm.mean_deg, ranged),
                               mapped[0].aepm.mean_deg, atol=1e-5)  # fmt: skip
