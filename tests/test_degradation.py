"""The live pipeline when sensors stop: real suit, real filters, the shipped AEPM and thigh models.

A 20 s stretch of S5 walking goes through the pipeline clean and with sensors silent for 5 s
(motion time 7 s to 12 s); the estimates are compared with the clean run and with the truth.
"""

import numpy as np
import pytest
import torch

from aepm.evaluate import estimate_track
from aepm.weights import default_weights, load_model
from aepm.windows import track_from_file
from fusion.kalman import FusionSettings
from fusion.offline import FusedSeries, aepm_series, fuse_series, thigh_series
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.variance import load_calibrations
from fusion.weights import default_calibrations, default_thigh_weights
from imu_pose.datasets import describe
from service.pipeline import DevicePipeline, PipelineSettings
from service.scenario import Silence, fused_series, run_scenario, truth_at, walk_suit
from tests.helpers import window_fill_s

UPPER_BODY = ("sternum", "head", "l_shoulder", "r_shoulder", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm")
SILENT_S = (7.0, 12.0)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One window per frame, as the daemon runs it (``serve`` sets one thread)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def walk(data_root):
    recording, suit = walk_suit(data_root / "h36m/S5/walking_1.txt.xz", 1000)
    parts = load_model(default_weights("full")), ThighEstimator(load_thigh(default_thigh_weights()))
    return recording, suit, parts, load_calibrations(default_calibrations("full"))


def _run(walk, silences) -> tuple[np.ndarray, np.ndarray, FusedSeries]:
    recording, suit, (model, thigh), calibrations = walk
    pipeline = DevicePipeline(PipelineSettings("full"), model, thigh, calibrations=calibrations)
    estimates = run_scenario(pipeline, suit, silences)
    t_s = np.array([e.t for e in estimates])
    series = fused_series(estimates, pipeline.fusion.filter.counters)
    assert np.all(np.isfinite(series.fused.mean_deg)) and np.all(np.isfinite(series.fused.var_deg2))
    assert np.all(series.fused.var_deg2 > 0)
    return t_s - suit.motion_start_s, truth_at(recording, suit, t_s), series


@pytest.fixture(scope="module")
def clean(walk):
    return _run(walk, ())


def _rmse(error: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(error**2)))


def test_upper_body_silent_degrades_to_the_thigh_estimator_and_recovers(walk, clean):
    t_s, truth, series = _run(walk, (Silence(UPPER_BODY, *SILENT_S),))
    start, end = SILENT_S
    silent = (t_s >= start + 0.3) & (t_s < end)  # after the 0.2 s that make a sensor silent
    before = (t_s >= start - 2.0) & (t_s < start)
    assert set(series.status[silent]) == {"degraded"}
    assert np.all(np.isnan(series.aepm.mean_deg[silent])) and np.all(np.isfinite(series.thigh.mean_deg[silent]))
    fused_rmse, thigh_rmse = (_rmse(s.mean_deg[silent] - truth[silent]) for s in (series.fused, series.thigh))
    assert fused_rmse <= 1.05 * thigh_rmse + 0.5, (fused_rmse, thigh_rmse)
    assert np.mean(series.fused.var_deg2[silent]) > 1.5 * np.mean(series.fused.var_deg2[before])
    recovered = t_s >= end + window_fill_s(walk[2][0]) + 0.5  # AEPM's window refilled, and the filter settled
    assert set(series.status[recovered]) == {"ok"}
    clean_t, clean_truth, clean_series = clean
    after_clean = clean_t >= end + window_fill_s(walk[2][0]) + 0.5
    assert _rmse(series.fused.mean_deg[recovered] - truth[recovered]) <= (
        _rmse(clean_series.fused.mean_deg[after_clean] - clean_truth[after_clean]) + 1.0
    )
    assert np.all(series.status[t_s < start] == clean_series.status[clean_t < start])


def test_right_thigh_silent_says_no_input_and_recovers(walk, clean):
    t_s, truth, series = _run(walk, (Silence(("r_thigh",), *SILENT_S),))
    start, end = SILENT_S
    silent = (t_s >= start + 0.3) & (t_s < end)
    # Both sources read the right thigh (AEPM's hip token is pelvis to thigh): nothing is measured.
    assert set(series.status[silent]) == {"no_input"}
    assert series.fused.var_deg2[silent][-1] >= 1.0e3
    recovered = t_s >= end + window_fill_s(walk[2][0]) + 0.5
    assert set(series.status[recovered]) == {"ok"}
    assert np.max(series.fused.var_deg2[recovered]) < 0.1 * series.fused.var_deg2[silent][-1]
    clean_t, clean_truth, clean_series = clean
    settled, clean_settled = t_s >= end + 3.0, clean_t >= end + 3.0
    for source in ("aepm", "fused"):  # the thigh's filter restarted and has converged again
        assert _rmse(getattr(series, source).mean_deg[settled] - truth[settled]) <= (
            _rmse(getattr(clean_series, source).mean_deg[clean_settled] - clean_truth[clean_settled]) + 1.0
        )


def test_thigh_estimates_stopping_leave_aepm_carrying_on(data_root):
    """The fusion as offline evaluation runs it, S5 walking from mocap angles: the thigh estimator's
    estimates stop for 5 s (as when its input is refused); the fused estimate follows AEPM."""
    model, thigh = load_model(default_weights("full")), load_thigh(default_thigh_weights())
    track = track_from_file(describe(data_root / "h36m/S5/walking_1.txt.xz"), "full")
    estimate = estimate_track(model, track, "full")
    aepm, thigh_raw = aepm_series(estimate), thigh_series(thigh, track, model.config.n_frames)
    t_s = np.arange(len(aepm.mean_deg)) / 50.0
    present = np.ones((len(t_s), 2), bool)
    present[(t_s >= SILENT_S[0]) & (t_s < SILENT_S[1]), 1] = False
    calibrations = load_calibrations(default_calibrations("full"))
    fused = fuse_series(aepm, thigh_raw, FusionSettings(), calibrations, present)
    silent = (t_s >= SILENT_S[0] + 0.2) & (t_s < SILENT_S[1])
    assert set(fused.status[silent]) == {"degraded"}
    assert np.all(np.isfinite(fused.fused.mean_deg)) and np.all(np.isfinite(fused.fused.var_deg2))
    truth = estimate.truth_deg
    assert _rmse(fused.fused.mean_deg[silent] - truth[silent]) <= _rmse(aepm.mean_deg[silent] - truth[silent]) + 0.5
    assert set(fused.status[t_s >= SILENT_S[1] + 0.1]) == {"ok"}


@pytest.mark.parametrize("silent_s", [0.5, 5.0])
def test_one_sensor_silent_degrades_at_once_and_recovers(walk, clean, silent_s):
    """The left forearm stops for 0.5 s or 5 s: no frame without it is ``ok``, AEPM is back a
    window after its return (its frames with every sensor), and the walk's accuracy with it."""
    start = SILENT_S[0]
    end = start + silent_s
    t_s, truth, series = _run(walk, (Silence(("l_forearm",), start, end),))
    without = (t_s >= start + 0.01) & (t_s < end)  # frames between its last sample and its next
    assert set(series.status[without]) == {"degraded"}
    assert np.all(np.isnan(series.aepm.mean_deg[without]))
    back = t_s >= end + window_fill_s(walk[2][0]) + 0.03
    assert set(series.status[back]) == {"ok"}
    clean_t, clean_truth, clean_series = clean
    settled, clean_settled = t_s >= end + 3.0, clean_t >= end + 3.0
    assert _rmse(series.aepm.mean_deg[settled] - truth[settled]) <= (
        _rmse(clean_series.aepm.mean_deg[clean_settled] - clean_truth[clean_settled]) + 1.0
    )
