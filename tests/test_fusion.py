"""Kalman fusion: agreement narrows, outliers are gated, silence degrades, nothing non-finite leaves."""

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from fusion.kalman import AngleRateFilter, KneeFusion


def _walk_deg(t_s: np.ndarray) -> np.ndarray:
    return 30.0 + 25.0 * np.sin(2 * np.pi * t_s)  # a knee swinging once a second


def test_two_agreeing_sources_give_a_narrower_estimate_than_either():
    fusion, rng = KneeFusion(), np.random.default_rng(0)
    errors = []
    for t in np.arange(0.0, 10.0, 0.02):
        fusion.update("aepm", t, _walk_deg(t) + rng.normal(0, 3.0), 9.0)
        fusion.update("thigh", t, _walk_deg(t) + rng.normal(0, 6.0), 36.0)
        estimate = fusion.estimate(t)
        errors.append(estimate.angle_deg - _walk_deg(t))
        assert estimate.status == "ok"
    assert estimate.var_deg2 < 9.0
    assert np.sqrt(np.mean(np.square(errors[100:]))) < 3.0
    assert 0.5 < fusion.counters.mean_nis < 1.5


def test_an_outlier_is_gated_and_counted():
    fusion = KneeFusion()
    for t in np.arange(0.0, 2.0, 0.02):
        fusion.update("aepm", t, _walk_deg(t), 4.0)
    assert not fusion.update("aepm", 2.0, _walk_deg(2.0) + 90.0, 4.0)
    assert fusion.counters.gated == {"aepm": 1}
    assert abs(fusion.estimate(2.0).angle_deg - _walk_deg(2.0)) < 3.0


def test_a_silent_source_degrades_the_estimate_and_its_return_recovers_it():
    fusion = KneeFusion()
    times = np.arange(0.0, 12.0, 0.02)
    statuses, variances = [], []
    for t in times:
        fusion.update("thigh", t, _walk_deg(t), 36.0)
        if not 4.0 <= t < 9.0:  # AEPM stops for 5 s
            fusion.update("aepm", t, _walk_deg(t), 9.0)
        estimate = fusion.estimate(t)
        statuses.append(estimate.status)
        variances.append(estimate.var_deg2)
    statuses, variances = np.array(statuses), np.array(variances)
    assert set(statuses[(times > 4.3) & (times < 9.0)]) == {"degraded"}
    assert variances[(times > 5.0) & (times < 9.0)].mean() > 2 * variances[(times > 2.0) & (times < 4.0)].mean()
    assert set(statuses[times >= 9.2]) == {"ok"}
    alone = KneeFusion()
    alone.update("aepm", 0.0, 10.0, 9.0)
    assert alone.estimate(1.0).status == "no_input" and alone.estimate(1.0).var_deg2 > 9.0


def test_with_no_source_the_angle_holds_while_its_variance_grows():
    fusion = KneeFusion()
    for t in np.arange(0.0, 2.0, 0.02):  # a knee flexing at 30 deg/s, then nothing measures it
        fusion.update("aepm", t, 10.0 + 30.0 * t, 9.0)
        fusion.update("thigh", t, 10.0 + 30.0 * t, 9.0)
    last = fusion.estimate(1.98)
    later = [fusion.estimate(t) for t in (2.5, 4.0, 7.0)]
    assert all(e.status == "no_input" for e in later)
    assert all(abs(e.angle_deg - last.angle_deg) < 3.0 for e in later)  # not 150 deg further on
    assert last.var_deg2 < later[0].var_deg2 <= later[1].var_deg2 <= later[2].var_deg2


def test_non_finite_input_is_rejected_and_never_leaves_the_filter():
    fusion, rng = KneeFusion(), np.random.default_rng(1)
    garbage = [np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0]
    for k, t in enumerate(np.arange(0.0, 4.0, 0.02)):
        fusion.update(
            "aepm", t, float(rng.choice(garbage)) if k % 3 == 0 else 20.0, float(rng.choice([9.0, np.nan, -1.0, 0.0]))
        )
        fusion.update("thigh", float(rng.choice([t, np.nan])), 20.0, 36.0)
        estimate = fusion.estimate(t)
        assert np.isfinite(estimate.angle_deg) and np.isfinite(estimate.var_deg2) and estimate.var_deg2 > 0
    assert fusion.counters.invalid["aepm"] > 0 and fusion.counters.invalid["thigh"] > 0


def test_the_filters_arithmetic_equals_filterpys():
    """``AngleRateFilter`` against filterpy's ``KalmanFilter``, the reference: irregular steps,
    measurements of very different variances, rates reset as the fusion does."""
    rng, q = np.random.default_rng(4), 4.0e5
    mine = AngleRateFilter(20.0, 2500.0, 1.0e4)
    reference = KalmanFilter(dim_x=2, dim_z=1)
    reference.x, reference.P, reference.H = np.array([[20.0], [0.0]]), np.diag([2500.0, 1.0e4]), np.array([[1.0, 0.0]])
    for step in range(500):
        dt = float(rng.choice([0.01, 0.02, 0.0213, 0.3]))
        reference.F = np.array([[1.0, dt], [0.0, 1.0]])
        reference.Q = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q)
        reference.predict()
        mine.predict(dt, q)
        for _ in range(int(rng.integers(0, 3))):
            z, r = float(rng.normal(40.0, 20.0)), float(10.0 ** rng.uniform(-1, 3))
            reference.update(np.array([[z]]), R=np.array([[r]]))
            mine.update(z, r)
        if step % 97 == 0:
            reference.x[1, 0] = mine.rate_deg_s = 0.0
        np.testing.assert_allclose([mine.angle_deg, mine.rate_deg_s], reference.x[:, 0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose([[mine.p00, mine.p01], [mine.p01, mine.p11]], reference.P, rtol=1e-9, atol=1e-9)
