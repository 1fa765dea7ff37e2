"""The device pipeline, fed message by message, gives the offline evaluation's numbers: AEPM's
and, with the shipped thigh estimator and variance calibration, the fused estimate's."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from aepm.evaluate import estimate_track
from aepm.left_knee_bias import LeftKneeBias, left_knee_flexion_deg, with_left_knee_bias
from aepm.model import AEPM
from aepm.train import TrainSettings
from aepm.windows import MODEL_RATE_HZ, track_from_imu
from fusion.kalman import FusionSettings
from fusion.offline import aepm_series, fuse_series, thigh_series
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.variance import VarianceModel, load_calibrations
from fusion.weights import default_calibrations, default_thigh_weights
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize
from service.messages import ImuBatch
from service.pipeline import DevicePipeline, PipelineSettings, aepm_samples


def _model(preset: str, temporal_span: int = 0) -> AEPM:
    torch.manual_seed(0)
    model = AEPM(TrainSettings(preset=preset, temporal_span=temporal_span).model_config()).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.2)
    return model


def _batches(suit, size: int) -> list[tuple[str, ImuBatch]]:
    """Every sensor's samples in batches of ``size``, interleaved in time as a network delivers them."""
    messages = []
    for segment, stream in suit.streams.items():
        for k in range(0, len(stream.t_s), size):
            part = slice(k, k + size)
            batch = ImuBatch(v=1, t=stream.t_s[part].tolist(), gyr=stream.gyr_rad_s[part].tolist(),
                             acc=stream.acc_m_s2[part].tolist(), mag=stream.mag_ut[part].tolist())  # fmt: skip
            messages.append((segment, batch))
    return sorted(messages, key=lambda m: m[1].t[-1])


SYMMETRY_FROM_THE_MEDIAN_RANGED = LeftKneeBias("symmetry", 0.1, range_slope=0.9, range_offset_deg=2.0, centre="median")


@pytest.mark.parametrize(
    ("temporal_span", "bias", "left_stride"),
    [
        (0, None, False),
        (7, None, False),
        (7, LeftKneeBias("symmetry", 0.1), False),
        (7, SYMMETRY_FROM_THE_MEDIAN_RANGED, False),
        (7, LeftKneeBias("symmetry", 0.1), True),
    ],
)
def test_live_estimates_equal_offline_evaluation(data_root, temporal_span, bias, left_stride):
    """With a span model, offline evaluation runs along the track and the stream frame by frame;
    with the left knee's symmetry, the stream's slow mean is the offline one's, and so are its
    samples' median and the range map; with the left-stride source, the stream's measured left knee
    and its lag are the offline ones, and so is the fused estimate. (The stream's
    starts 1 s before the track's, at the protocol's end: with tau 0.1 s that is forgotten to
    e^-20 of the bias 100 frames on.)"""
    # the left stride needs 2.8 s of history before its first estimate: a longer walk for it
    file = describe(data_root / ("cmu_bvh/12_02.bvh.gz" if left_stride else "cmu_bvh/07_01.bvh.gz"))
    model = _model("legs4", temporal_span)
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=1)
    track = track_from_imu(file, "legs4", NOISE_PROFILES["mems"], seed=1)
    offline = estimate_track(model, track, "legs4")
    if bias is not None:
        uncorrected = offline.mean_deg
        offline = with_left_knee_bias(model, track, "legs4", offline, bias)
        assert np.abs(offline.mean_deg - uncorrected).max() > 1.0  # the correction is no nought
        if bias.centre == "median":
            plain = with_left_knee_bias(model, track, "legs4", estimate_track(model, track, "legs4"),
                                        LeftKneeBias("symmetry", 0.1, 0.9, 2.0))  # fmt: skip
            assert np.abs(offline.mean_deg - plain.mean_deg).max() > 1.0  # the median is not the mean
    thigh, calibrations = load_thigh(default_thigh_weights()), load_calibrations(default_calibrations("full"))
    left_knee_deg = None
    if left_stride:
        calibrations = replace(calibrations, left=VarianceModel(log_scale=float(np.log(10.0))))
        left_knee_deg = left_knee_flexion_deg(track, "legs4")[24:]
    thigh_raw = thigh_series(thigh, track, 25)
    offline_fusion = fuse_series(aepm_series(offline), thigh_raw, FusionSettings(), calibrations, None, left_knee_deg)
    fused = offline_fusion.fused
    if left_stride:  # the source took part: it estimated, the filter took it in gait, and it counted
        assert np.isfinite(offline_fusion.left.mean_deg).sum() > 100
        assert offline_fusion.counters.accepted.get("left", 0) > 50
        two_sources = fuse_series(aepm_series(offline), thigh_raw, FusionSettings(), replace(calibrations, left=None))
        assert np.abs(fused.mean_deg - two_sources.fused.mean_deg).max() > 1.0
    settings = PipelineSettings(preset="legs4", left_knee_bias=bias)
    pipeline = DevicePipeline(settings, model, ThighEstimator(thigh), calibrations=calibrations)
    estimates = [e for segment, batch in _batches(suit, 7) for e in pipeline.push(segment, batch)]
    first_offline_s = suit.motion_start_s + 24 / MODEL_RATE_HZ
    live = {round(e.t * MODEL_RATE_HZ): e for e in estimates}
    compared = 0
    for k, mean_deg in enumerate(offline.mean_deg):
        index = round(first_offline_s * MODEL_RATE_HZ) + k
        if index in live:
            if bias is None or k >= 100:
                assert live[index].aepm.mean_deg == pytest.approx(float(mean_deg), abs=1e-4)
            assert live[index].thigh.mean_deg == pytest.approx(float(thigh_raw.mean_deg[k]), abs=1e-4)
            # The live filter starts before the motion does; 3 s on, that is forgotten. With the
            # left stride, the stream's source starts before the track's too: 0.4 s more.
            if k >= (170 if left_stride else 150):
                assert live[index].angle_deg == pytest.approx(float(fused.mean_deg[k]), abs=1e-4)
                assert live[index].var_deg2 == pytest.approx(float(fused.var_deg2[k]), rel=1e-4)
            compared += 1
    assert compared >= len(offline.mean_deg) - 2  # the stream's last frames may end with it
    if not left_stride:  # (AEPM's paths are the same there; the shares below are this walk's)
        # Both of AEPM's paths gave those numbers: most windows were finished from their last frame
        # on a prefix made beforehand; where a batch completes several frames, the later ones are whole.
        assert compared / 2 < pipeline.frames_from_prefix < compared
        # A window model's prefixes are all computed between frames; a span model's frame gives the
        # next one's, so prefixes are made only after a frame finished whole (here 45 against 73).
        made, used = pipeline.prefixes_made, pipeline.frames_from_prefix
        assert made < 0.7 * used if temporal_span else made >= used
    assert all(e.status in ("ok", "degraded") and np.isfinite(e.angle_deg) for e in estimates)


def test_out_of_order_batches_are_refused(data_root):
    pipeline = DevicePipeline(PipelineSettings(preset="legs4"), _model("legs4"))
    batch = ImuBatch(v=1, t=[1.0, 1.01], gyr=[(0, 0, 0)] * 2, acc=[(0, 0, 9.81)] * 2, mag=None)
    assert pipeline.push("pelvis", batch) == []
    with pytest.raises(ValueError, match="out_of_order"):
        pipeline.push("pelvis", batch)
    assert pipeline.push("r_shank", batch) == []  # not a sensor of the preset: ignored


def test_estimates_at_the_imu_rate_add_predictions_between_the_frames(data_root):
    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    model = _model("legs4")
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=1)
    thigh = ThighEstimator(load_thigh(default_thigh_weights()))
    calibrations = load_calibrations(default_calibrations("full"))
    runs = {}
    for rate_hz in (50.0, 100.0):
        pipeline = DevicePipeline(PipelineSettings(preset="legs4", output_rate_hz=rate_hz), model, thigh,
                                  calibrations=calibrations)  # fmt: skip
        runs[rate_hz] = [e for segment, batch in _batches(suit, 7)[:4000] for e in pipeline.push(segment, batch)]
    frames, imu = runs[50.0], runs[100.0]
    np.testing.assert_allclose(np.diff([e.t for e in imu]), 0.01, atol=1e-9)
    on_frames, between = imu[::2], imu[1::2]
    assert [e.t for e in on_frames] == [e.t for e in frames]  # the model frames, and the same numbers
    np.testing.assert_allclose([e.angle_deg for e in on_frames], [e.angle_deg for e in frames], atol=1e-6)
    np.testing.assert_allclose([e.var_deg2 for e in on_frames], [e.var_deg2 for e in frames], rtol=1e-6)
    for before, prediction in zip(on_frames, between, strict=False):
        assert prediction.aepm is None and prediction.thigh is None  # no measurement: the filter's prediction
        assert prediction.status == before.status and prediction.var_deg2 >= before.var_deg2
        assert abs(prediction.angle_deg - before.angle_deg) < 10.0
    with pytest.raises(ValueError, match="multiple of 50"):
        DevicePipeline(PipelineSettings(preset="legs4", output_rate_hz=75.0), model)


class _CountingEstimator:
    """The real serving path of a model, counting the windows each of its passes takes."""

    def __init__(self, estimator) -> None:
        self.estimator, self.streams, self.shape = estimator, estimator.streams, estimator.shape
        self.whole_windows = self.prefixes_made = self.frame_steps = 0

    def batch(self, windows):
        self.whole_windows += len(windows)
        return self.estimator.batch(windows)

    def prefixes(self, prefixes):
        self.prefixes_made += len(prefixes)
        return self.estimator.prefixes(prefixes)

    def stream_frames(self, frames, prefixes):
        self.frame_steps += len(frames)
        return self.estimator.stream_frames(frames, prefixes)


def test_a_backlog_of_two_devices_goes_a_frame_at_a_time_with_the_whole_windows_numbers(data_root):
    """After a stall, one pass holds many frames of each device: a span model's stream makes one
    prefix per device and steps each frame from the one before, which equals the whole window's
    samples (the costly path the backlog took before, which let it fall further behind)."""
    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    model = _model("legs4", 7)
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    pipelines = [DevicePipeline(PipelineSettings(preset="legs4"), model) for _ in range(2)]
    counted = _CountingEstimator(pipelines[0].estimator)
    backlog, devices = [], []
    for device, pipeline in enumerate(pipelines):
        suit = synthesize(recording, PRESETS["legs4"].segments, noise=NOISE_PROFILES["mems"], seed=device)
        frames = [f for segment, batch in _batches(suit, 7)[:3000] for f in pipeline.advance(segment, batch, 0.0)]
        backlog += frames
        devices += [device] * len(frames)
    with_window = [k for k, f in enumerate(backlog) if f.window is not None]
    assert len(with_window) > 200
    samples, following = aepm_samples(counted, backlog, devices)
    assert sorted(samples) == with_window and sorted(following) == with_window
    assert counted.prefixes_made == 2 and counted.frame_steps == len(with_window) and counted.whole_windows == 0
    whole = pipelines[0].estimator.batch(np.stack([backlog[k].window for k in with_window]))
    np.testing.assert_allclose(np.stack([samples[k] for k in with_window]), whole, atol=1e-4)
    # the two devices' walks differ (their noise): a chain never took the other device's prefix
    first = [next(k for k in with_window if devices[k] == d) for d in (0, 1)]
    assert not np.allclose(backlog[first[0]].window, backlog[first[1]].window)
