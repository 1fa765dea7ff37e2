"""Variance recalibration: the fit recovers a known miscalibration, and files round-trip."""

import json

import numpy as np
import pytest

from aepm.left_knee_bias import LeftKneeBias
from fusion.calibrated import CalibratedFusion, SourceEstimate
from fusion.kalman import FusionSettings
from fusion.variance import (
    Posture,
    SourceCalibrations,
    VarianceModel,
    calibration_figures,
    fit_variance,
    load_calibrations,
    save_calibrations,
    served_left_knee_bias,
)


def test_fit_recovers_a_known_miscalibration():
    rng = np.random.default_rng(0)
    n = 200_000
    claimed = rng.uniform(0.5, 40.0, n)  # deg², what a source says
    disagreement = rng.exponential(50.0, n)
    disagreement[:1000] = np.nan  # frames without both sources
    truth = VarianceModel(np.log(3.0), 0.8, 0.4, missing_d_deg2=50.0)
    errors = rng.normal(0.0, np.sqrt(truth.apply(claimed, disagreement, 0.0, False)))  # what its errors show
    fitted = fit_variance(errors, claimed, disagreement)
    assert (fitted.var_power, fitted.d_power) == pytest.approx((0.8, 0.4), abs=0.03)
    assert fitted.missing_d_deg2 == pytest.approx(50.0, rel=0.05)
    before = calibration_figures(errors, claimed)
    after = calibration_figures(errors, fitted.apply(claimed, disagreement, 0.0, False))
    assert before["mean_z2"] > 2.0
    assert after["coverage_1sigma"] == pytest.approx(0.683, abs=0.01)
    assert after["coverage_2sigma"] == pytest.approx(0.954, abs=0.01)
    assert after["mean_z2"] == pytest.approx(1.0, abs=0.05)
    assert after["nll"] < before["nll"]


def test_the_fit_reads_the_posture_where_the_errors_depend_on_it():
    # Errors far larger out of gait and at large flexion than the source claims, as in sitting:
    # the form without the posture cannot tell those frames apart, the one with it recovers both gains.
    rng = np.random.default_rng(1)
    n = 200_000
    claimed = rng.uniform(2.0, 40.0, n)
    disagreement = rng.exponential(50.0, n)
    flexion = rng.uniform(-20.0, 140.0, n)  # beyond the clipped range on both sides
    out_of_gait = rng.random(n) < 0.4
    truth = VarianceModel(np.log(2.0), 1.0, 0.2, flexion_gain=1.5, out_of_gait_gain=1.0)
    errors = rng.normal(0.0, np.sqrt(truth.apply(claimed, disagreement, flexion, out_of_gait)))
    plain = fit_variance(errors, claimed, disagreement)
    assert (plain.flexion_gain, plain.out_of_gait_gain) == (0.0, 0.0)
    fitted = fit_variance(errors, claimed, disagreement, posture=Posture(flexion, out_of_gait))
    assert (fitted.flexion_gain, fitted.out_of_gait_gain) == pytest.approx((1.5, 1.0), abs=0.05)
    # the frames the plain form covers worst: out of gait at large flexion
    hard = out_of_gait & (flexion > 90.0)
    covered = {
        name: calibration_figures(errors[hard], model.apply(claimed, disagreement, flexion, out_of_gait)[hard])
        for name, model in (("plain", plain), ("posture", fitted))
    }
    assert covered["plain"]["coverage_2sigma"] < 0.85
    assert covered["posture"]["coverage_2sigma"] == pytest.approx(0.954, abs=0.02)


def test_the_posture_terms_change_what_the_filter_publishes_and_round_trip(tmp_path):
    reads_posture = SourceCalibrations(fused=VarianceModel(0.0, 1.0, 0.0, flexion_gain=1.0, out_of_gait_gain=0.5))
    path = tmp_path / "variance.json"
    save_calibrations(reads_posture, {"split": "calibration"}, path)
    assert load_calibrations(path) == reads_posture

    def published_var(in_gait: bool, angle_deg: float) -> float:
        fusion = CalibratedFusion(FusionSettings(), reads_posture)
        return fusion.step(0.0, SourceEstimate(angle_deg, 25.0), None, in_gait).fused.var_deg2

    assert published_var(False, 10.0) == pytest.approx(published_var(True, 10.0) * np.exp(0.5), rel=1e-6)
    assert published_var(True, 60.0) == pytest.approx(published_var(True, 10.0) * np.exp(0.5), rel=1e-6)


def test_calibrations_round_trip_and_bad_files_fail_in_one_line(tmp_path):
    calibrations = SourceCalibrations(aepm=VarianceModel(1.0, 0.5, 0.3), thigh=VarianceModel(2.0, 1.0, 0.0, 40.0))
    path = tmp_path / "variance.json"
    save_calibrations(calibrations, {"split": "calibration"}, path)
    assert load_calibrations(path) == calibrations
    (tmp_path / "bad.json").write_text('{"calibrations": {"aepm": {}}}')
    with pytest.raises(ValueError, match="not a variance calibration file"):
        load_calibrations(tmp_path / "bad.json")


def test_the_left_knee_correction_travels_with_the_variances_it_was_fitted_with(tmp_path):
    fitted = SourceCalibrations(aepm=VarianceModel(1.0, 0.5, 0.3), left_knee_bias=LeftKneeBias("symmetry", 8.0))
    path = tmp_path / "variance.json"
    save_calibrations(fitted, {"split": "calibration"}, path)
    loaded = load_calibrations(path)
    assert loaded == fitted and loaded.left_knee_bias == LeftKneeBias("symmetry", 8.0)
    # served as calibrated by default, its time constant or another; none on request
    assert served_left_knee_bias("as-calibrated", None, loaded) == LeftKneeBias("symmetry", 8.0)
    assert served_left_knee_bias("as-calibrated", 3.0, loaded) == LeftKneeBias("symmetry", 3.0)
    assert served_left_knee_bias("none", None, loaded) is None
    # a calibration fitted without it, or none at all, serves none unless asked for
    assert served_left_knee_bias("as-calibrated", None, SourceCalibrations()) is None
    assert served_left_knee_bias("as-calibrated", None, None) is None
    assert served_left_knee_bias("symmetry", None, None) == LeftKneeBias("symmetry", 10.0)
    with pytest.raises(ValueError, match="choose as-calibrated, symmetry, none"):
        served_left_knee_bias("median", None, loaded)
    # its centre and range map travel with it, and a file from before them reads as mean, identity
    ranged = LeftKneeBias("symmetry", 8.0, range_slope=0.9, range_offset_deg=1.5, centre="median")
    save_calibrations(SourceCalibrations(left_knee_bias=ranged), {}, path)
    assert served_left_knee_bias("as-calibrated", 3.0, load_calibrations(path)) == LeftKneeBias(
        "symmetry", 3.0, 0.9, 1.5, "median"
    )
    payload = json.loads(path.read_text())
    payload["left_knee_bias"] = {"mode": "symmetry", "tau_s": 8.0}
    path.write_text(json.dumps(payload))
    assert load_calibrations(path).left_knee_bias == LeftKneeBias("symmetry", 8.0, 1.0, 0.0, "mean")


def test_calibrated_fusion_publishes_calibrated_variances():
    aepm_model = VarianceModel(np.log(10.0), 1.0, 0.5, missing_d_deg2=3.0)
    fused_model = VarianceModel(np.log(2.0), 1.0, 1.0, missing_d_deg2=3.0)
    calibrations = SourceCalibrations(aepm=aepm_model, fused=fused_model)
    sources = FusionSettings(sources=("aepm", "thigh"))
    fusion = CalibratedFusion(sources, calibrations)
    step = fusion.step(0.0, SourceEstimate(30.0, 1.0), None)
    assert np.isnan(step.disagreement_deg2)  # only one source so far: the models' stand-in D
    assert step.aepm.var_deg2 == pytest.approx(10.0 * 4.0**0.5)
    raw = CalibratedFusion(sources, SourceCalibrations(aepm=aepm_model))
    raw_var = raw.step(0.0, SourceEstimate(30.0, 1.0), None).fused.var_deg2
    assert step.fused.var_deg2 == pytest.approx(2.0 * raw_var * 4.0)
    assert step.fused.angle_deg == pytest.approx(30.0)
    both = fusion.step(0.02, SourceEstimate(30.0, 1.0), SourceEstimate(36.0, 25.0))
    assert both.disagreement_deg2 == pytest.approx(36.0)
    assert both.aepm.var_deg2 == pytest.approx(10.0 * 37.0**0.5) and both.fused.status == "ok"


def test_a_variance_calibration_serves_only_the_weights_it_was_fitted_for(tmp_path):
    """A spread's calibration is one model's: the shipped `full` AEPM gets its own, another model
    none (its sources keep their own variances), and a file named for other weights is refused."""
    from aepm.weights import default_weights
    from fusion.weights import calibrations_for, default_calibrations, default_thigh_weights

    shipped, thigh = default_weights("full"), default_thigh_weights()
    path, calibrations = calibrations_for(shipped, thigh)
    assert path == default_calibrations("full") and calibrations is not None
    other = tmp_path / "other.pt"
    other.write_bytes(shipped.read_bytes() + b"\0")  # any other file: other weights
    assert calibrations_for(other, thigh) == (None, None)
    with pytest.raises(ValueError, match="fitted for other AEPM or thigh weights"):
        calibrations_for(other, thigh, default_calibrations("full"))
    with pytest.raises(ValueError, match="no such variance calibration"):
        calibrations_for(shipped, thigh, tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="not a variance calibration"):
        calibrations_for(shipped, thigh, tmp_path / "bad.json")


def test_a_fit_over_two_held_out_splits_reports_each_and_covers_both():
    """The fold split (people as new as the calibration subjects, scored by fold models) joins the
    fit: one calibration then covers a harder new person too, and each split gets its figures."""
    from fusion.fit_variance import HeldOutSeries, fit_from_series
    from fusion.offline import KneeSeries

    rng = np.random.default_rng(1)
    t = np.arange(1500) / 50.0
    series = []
    for split, error_sd_deg in (("calibration", 4.0), ("calibration", 4.0), ("fold", 8.0), ("fold", 8.0)):
        truth = 40.0 + 30.0 * np.sin(2 * np.pi * 0.9 * t + rng.uniform(0, 6))
        drift = np.convolve(rng.normal(0.0, error_sd_deg, len(t) + 24), np.ones(25) / 5.0, "valid")  # sd ≈ error_sd
        aepm = KneeSeries(truth + drift, np.full(len(t), 9.0))
        thigh = KneeSeries(truth + rng.normal(0.0, 6.0, len(t)), np.full(len(t), 16.0), np.ones(len(t), bool))
        series.append(HeldOutSeries(f"{split}-{len(series)}", "angles", split, truth, aepm, thigh))
    calibrations, figures = fit_from_series(series)
    by_split = figures["by_split"]
    assert set(by_split) == {"calibration", "fold"} and by_split["fold"]["n_recordings"] == 2
    assert by_split["fold"]["aepm"]["rmse_deg"] > 1.5 * by_split["calibration"]["aepm"]["rmse_deg"]
    assert by_split["fold"]["aepm"]["mean_z2"] > by_split["calibration"]["aepm"]["mean_z2"]
    assert figures["aepm"]["calibrated"]["coverage_1sigma"] == pytest.approx(0.683, abs=0.05)
    _, alone = fit_from_series(series[:2])  # the calibration subjects by themselves
    assert alone["by_split"]["calibration"]["aepm"]["mean_z2"] > 1.25 * by_split["calibration"]["aepm"]["mean_z2"]
    assert calibrations.aepm != VarianceModel()


def test_a_fit_reading_the_posture_widens_the_variance_where_the_thigh_is_out_of_gait():
    """Recordings whose AEPM errors are three times larger while the thigh is out of gait (as in
    sitting), where neither source's claim nor their disagreement grows: only the fit asked to read
    the posture tells those frames apart."""
    from fusion.fit_variance import HeldOutSeries, fit_from_series
    from fusion.kalman import FusionSettings
    from fusion.offline import KneeSeries, fuse_series

    rng = np.random.default_rng(2)
    t = np.arange(1500) / 50.0
    series = []
    for k in range(4):
        truth = 40.0 + 30.0 * np.sin(2 * np.pi * 0.9 * t + rng.uniform(0, 6))
        in_gait = (t // 5.0) % 2 == 0  # 5 s in gait, 5 s out, in turn
        noise = np.convolve(rng.normal(0.0, 4.0, len(t) + 24), np.ones(25) / 5.0, "valid")
        aepm = KneeSeries(truth + np.where(in_gait, 1.0, 3.0) * noise, np.full(len(t), 9.0))
        # the thigh estimate as far off as AEPM: their disagreement cannot tell the frames apart
        thigh = KneeSeries(aepm.mean_deg + rng.normal(0.0, 2.0, len(t)), np.full(len(t), 16.0), in_gait)
        series.append(HeldOutSeries(f"calibration-{k}", "angles", "calibration", truth, aepm, thigh))
    plain, _ = fit_from_series(series)
    reading, _ = fit_from_series(series, posture=True)
    assert plain.aepm.out_of_gait_gain == 0.0 and reading.aepm.out_of_gait_gain > 1.0  # about log 9
    out_of_gait = np.concatenate([~s.thigh.in_gait for s in series])
    errors = np.concatenate([s.aepm.mean_deg - s.truth_deg for s in series])
    coverage = {}
    for name, calibrations in (("plain", plain), ("posture", reading)):
        calibrated = [fuse_series(s.aepm, s.thigh, FusionSettings(), calibrations).aepm for s in series]
        var = np.concatenate([c.var_deg2 for c in calibrated])
        coverage[name] = calibration_figures(errors[out_of_gait], var[out_of_gait])["coverage_2sigma"]
    assert coverage["plain"] < 0.9 and coverage["posture"] == pytest.approx(0.954, abs=0.02)


def test_a_fit_weighing_people_alike_is_not_one_persons_of_many_recordings():
    """Eight short recordings of one Bandai actor (two styles, one person) with small errors and one
    recording each of two Human3.6M people with large ones: every recording alike, the fit is the
    actor's and covers the other two poorly; every person alike, it covers them far better."""
    from fusion.fit_variance import HeldOutSeries, fit_from_series, person_weights
    from fusion.kalman import FusionSettings
    from fusion.offline import KneeSeries, fuse_series

    rng = np.random.default_rng(3)
    t = np.arange(1000) / 50.0
    sources = [f"/data/bandai2/dataset-2_walk_{style}_00{k}.bvh" for k in range(4) for style in ("normal", "masculine")]
    sources += ["/data/h36m/S8/walking_1.txt", "/data/h36m/S9/walking_1.txt"]
    series = []
    for source in sources:
        error_sd_deg = 9.0 if "h36m" in source else 2.0
        truth = 40.0 + 30.0 * np.sin(2 * np.pi * 0.9 * t + rng.uniform(0, 6))
        drift = np.convolve(rng.normal(0.0, error_sd_deg, len(t) + 24), np.ones(25) / 5.0, "valid")
        aepm = KneeSeries(truth + drift, np.full(len(t), 9.0))
        thigh = KneeSeries(truth + rng.normal(0.0, 6.0, len(t)), np.full(len(t), 16.0), np.ones(len(t), bool))
        series.append(HeldOutSeries(source, "angles", "fold", truth, aepm, thigh))
    weights = person_weights(series)
    per_series = [w.sum() for w in np.split(weights, len(series))]
    assert sum(per_series[:8]) == pytest.approx(per_series[8]) == pytest.approx(per_series[9])  # a third each
    hard = series[8:]
    errors = np.concatenate([s.aepm.mean_deg - s.truth_deg for s in hard])
    coverage = {}
    for weigh_people in (False, True):
        calibrations, _ = fit_from_series(series, weigh_people=weigh_people)
        var = np.concatenate([fuse_series(s.aepm, s.thigh, FusionSettings(), calibrations).aepm.var_deg2 for s in hard])
        coverage[weigh_people] = calibration_figures(errors, var)["coverage_2sigma"]
    assert coverage[False] < 0.8 and coverage[True] > coverage[False] + 0.1
