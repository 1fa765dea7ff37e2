"""One device's estimation pipeline, message by message: IMU batches in, knee estimates out.

IMU batches -> ``StreamingFrontEnd`` (filters, calibration on the protocol) -> joint tokens per
model frame -> the last 25 frames -> AEPM's serving path, and the right thigh's last 25 frames ->
the thigh-only estimator -> the calibrated Kalman fusion. Model frames lie on the 50 Hz grid
counted from the protocol's start; a frame is made once every sensor's samples have passed it (or
come within ``imu_pose.front_end.FRAME_SNAP_PERIODS`` of it: a sample a few microseconds early need
not wait for the next), so the numbers do not depend on how samples are batched or interleaved,
and equal those of offline evaluation (``kneestream evaluate --input imu``).

A sensor that falls ``sensor_timeout_s`` behind the newest is silent: frames go on without it.
AEPM needs every sensor of its preset at both a frame and the frame before (for the rates), and
then 25 such frames in a row; the thigh estimator needs the right thigh alike. A source that
cannot run gives no estimate, and the fusion says ``degraded`` or ``no_input``. After a silence of
every sensor (a network outage, say), frames more than ``max_catch_up_s`` old are skipped rather
than published late.

The daemon serves several devices with one forward pass: :meth:`DevicePipeline.advance` returns the
frames a batch completes, with AEPM's window; the daemon runs the model on the windows of every
device together (:func:`aepm_samples`) and hands each frame its samples in
:meth:`DevicePipeline.finish`. Between frames it computes what AEPM can of the next windows
(their first 24 frames, :func:`prefixes_wanted`), so that a frame, once its last sample is in,
waits for AEPM's work on that frame alone; a span model's frame gives the next one's prefix
itself, so past a stream's first window nothing is computed between frames.
:meth:`DevicePipeline.push` does all this for one device.
"""

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from aepm.ensemble import AEPMEnsemble
from aepm.evaluate import MIN_STD_DEG
from aepm.left_knee_bias import LeftKneeBias, StreamingSymmetry, left_knee_token_index
from aepm.model import AEPM
from aepm.serving import AnyPrefix, KneeEstimator, serving_estimator
from aepm.windows import MODEL_RATE_HZ, flexion_from_knee_token
from fusion.calibrated import CalibratedFusion
from fusion.calibrated import SourceEstimate as RawEstimate
from fusion.gait import GaitSettings, ThighGaitDetector
from fusion.kalman import FusionSettings
from fusion.thigh import ThighEstimator, frame_thigh_features
from fusion.variance import SourceCalibrations
from imu_pose import live_frame
from imu_pose.calibration import Calibration
from imu_pose.front_end import StreamingFrontEnd
from imu_pose.presets import PRESETS
from service.messages import ImuBatch, KneeEstimate, SourceEstimate


@dataclass(frozen=True)
class PipelineSettings:
    preset: str = "full"
    imu_rate_hz: float = 100.0
    protocol_start_s: float = 0.0  # sensor time at which the calibration protocol begins
    calibration_protocol: str = "tpose-moves"  # or "stand-walk" (imu_pose.stand_walk_protocol)
    use_mag: bool = True
    sensor_timeout_s: float = 0.2  # sensor time behind the newest sample after which a sensor is silent
    max_catch_up_s: float = 0.5  # frames older than this behind the sensors are skipped, not published
    # Estimates at the model rate, or at a multiple of it (the IMU rate): between model frames the
    # fusion's prediction, which the next frame's update starts from all the same.
    output_rate_hz: float = MODEL_RATE_HZ
    # AEPM's mean corrected by the wearer's measured left knee (aepm/left_knee_bias.py; a lever of
    # the accuracy issue, off unless asked for): only ``symmetry`` streams.
    left_knee_bias: LeftKneeBias | None = None


@dataclass(frozen=True)
class PendingFrame:
    """A model frame whose inputs are complete, waiting for AEPM's samples and the thigh estimate."""

    t_s: float
    window: np.ndarray | None  # (F, T, C) AEPM's input; None when a sensor of the preset is silent
    thigh_window: np.ndarray | None  # (W, 3) the thigh estimator's; None without it or its sensor
    received_s: float  # arrival (perf_counter) of the message that completed the frame
    prefix: AnyPrefix | None = None  # AEPM's work on the window's first frames, done before it came
    index: int = -1  # on the model-rate grid; -1 for a prediction between model frames
    thigh_in_gait: bool = False  # whether the thigh moves as in gait (fusion.gait)
    left_knee_deg: float | None = None  # the measured left knee, for the left-stride source where used


class DevicePipeline:
    def __init__(
        self,
        settings: PipelineSettings,
        model: AEPM | AEPMEnsemble,
        thigh: ThighEstimator | None = None,
        estimator: KneeEstimator | None = None,
        calibrations: SourceCalibrations | None = None,
        calibration: Calibration | None = None,
    ) -> None:
        """``estimator``: the model's serving path, when one is already built (tracing takes a second);
        ``calibrations``: the variance recalibrations (default: none, each source's own variance);
        ``calibration``: the sensors' calibration when known from before (then no protocol)."""
        self.settings = settings
        self.outputs_per_frame = round(settings.output_rate_hz / MODEL_RATE_HZ)
        if self.outputs_per_frame < 1 or abs(self.outputs_per_frame * MODEL_RATE_HZ - settings.output_rate_hz) > 1e-9:
            raise ValueError(
                f"the output rate must be a multiple of {MODEL_RATE_HZ:g} Hz, not {settings.output_rate_hz:g}"
            )
        self.preset = PRESETS[settings.preset]
        if model.config.n_tokens != self.preset.n_tokens:
            raise ValueError(f"the model reads {model.config.n_tokens} tokens, preset {settings.preset} has "
                             f"{self.preset.n_tokens}")  # fmt: skip
        self.front = StreamingFrontEnd(
            self.preset.segments, settings.imu_rate_hz, protocol_start_s=settings.protocol_start_s,
            use_mag=settings.use_mag, calibration=calibration, protocol=settings.calibration_protocol,
        )  # fmt: skip
        self.estimator = estimator or serving_estimator(model)
        bias = settings.left_knee_bias
        self.symmetry = StreamingSymmetry(settings.preset, bias) if bias is not None else None
        self.thigh = thigh
        sources = ("aepm", "thigh") if thigh else ("aepm",)
        self.fusion = CalibratedFusion(FusionSettings(sources=sources), calibrations)
        # the measured left knee's token, where the calibration uses the left-stride source
        self._left_knee = left_knee_token_index(settings.preset) if self.fusion.left_stride is not None else -1
        self.window: deque[np.ndarray] = deque(maxlen=model.config.n_frames)
        self.thigh_window: deque[np.ndarray] = deque(maxlen=thigh.config.n_frames if thigh else 1)
        self.thigh_gait = ThighGaitDetector(GaitSettings(), MODEL_RATE_HZ)
        self.next_frame = 0  # index on the model-rate grid
        self._window_end = -1  # the index of the window's newest frame
        self._prefix: tuple[int, AnyPrefix] | None = None  # for the frame of that index
        self.frames_from_prefix = 0  # frames whose AEPM window was finished from its last frame
        self.prefixes_made = 0  # prefixes computed between frames (a span model's frames give their own)
        self.last_t_s = dict.fromkeys(self.preset.segments, -math.inf)
        self.publishing = False  # from the first estimate on, every frame is published
        self.frames_skipped = 0
        self._predictions: deque[float] = deque()  # times between the last frame and the next

    def frame_time_s(self, index: int) -> float:
        return self.settings.protocol_start_s + index / MODEL_RATE_HZ

    def push(self, segment: str, batch: ImuBatch, received_s: float | None = None) -> list[KneeEstimate]:
        """One sensor's batch; returns the estimates of the frames it completes."""
        frames = self.advance(segment, batch, time.perf_counter() if received_s is None else received_s)
        samples, following = aepm_samples(self.estimator, frames)
        estimates = []
        for k, frame in enumerate(frames):
            thigh = None if frame.thigh_window is None else self.thigh.estimate_window(frame.thigh_window)  # type: ignore[union-attr]
            raw_thigh = None if thigh is None else RawEstimate(*thigh)
            estimates.append(self.finish(frame, samples.get(k), raw_thigh, following.get(k)))
        for pipeline, prefix in prefixes_wanted(self.estimator, [self]):
            pipeline.set_prefix(prefix)
        return [e for e in estimates if e is not None]

    def advance(self, segment: str, batch: ImuBatch, received_s: float) -> list[PendingFrame]:
        """One sensor's batch into the front end; returns the frames it completes. A segment the
        preset does not use is ignored; a batch older than its sensor's newest sample is refused."""
        if segment not in self.last_t_s:
            return []
        if batch.t[0] <= self.last_t_s[segment]:
            raise ValueError(
                f"out_of_order: {segment} batch starts at {batch.t[0]} s, not after {self.last_t_s[segment]} s"
            )
        self.last_t_s[segment] = batch.t[-1]
        mag = None if batch.mag is None else np.asarray(batch.mag, dtype=np.float64)
        self.front.push(segment, np.asarray(batch.t), np.asarray(batch.gyr, dtype=np.float64),
                        np.asarray(batch.acc, dtype=np.float64), mag)  # fmt: skip
        if self.front.calibration is None:
            return []
        if self.next_frame == 0:  # the first frame after the protocol's moves (or the cold start)
            self.next_frame = math.ceil((self.front.ready_s - self.settings.protocol_start_s) * MODEL_RATE_HZ)
        newest = max(self.last_t_s.values())
        sounding = min(t for t in self.last_t_s.values() if t >= newest - self.settings.sensor_timeout_s)
        oldest_wanted = math.ceil((sounding - self.settings.max_catch_up_s - self.settings.protocol_start_s)
                                  * MODEL_RATE_HZ)  # fmt: skip
        if oldest_wanted > self.next_frame:  # every sensor was silent: skip to the present
            self.frames_skipped += oldest_wanted - self.next_frame
            self.next_frame = oldest_wanted
            self._predictions.clear()
        frames = []
        while True:
            if self._predictions:
                if self._predictions[0] > sounding:
                    break
                frames.append(PendingFrame(self._predictions.popleft(), None, None, received_s))
            elif self.frame_time_s(self.next_frame) - self.front.frame_snap_s <= sounding:
                frames.append(self._frame(self.next_frame, received_s))
                t_s = self.frame_time_s(self.next_frame)
                step_s = 1.0 / self.settings.output_rate_hz
                self._predictions.extend(t_s + k * step_s for k in range(1, self.outputs_per_frame))
                self.next_frame += 1
            else:
                break
        return frames

    def _frame(self, index: int, received_s: float) -> PendingFrame:
        t_s = self.frame_time_s(index)
        before_s = self.frame_time_s(index - 1)  # the frame before gives the rates
        before, now = self.front.present(before_s), self.front.present(t_s)
        present = {s: before[s] and now[s] for s in now}
        tokens, orientations = self.front.frame_tokens(before_s, t_s, self.preset)
        self.front.forget_before(before_s)
        if all(present.values()):
            if self._window_end != index - 1:
                self.window.clear()  # frames were skipped: a window is of consecutive frames
            self.window.append(tokens.astype(np.float32))
            self._window_end = index
        else:
            self.window.clear()  # a window of stale frames is no window: 25 fresh ones again
        window = np.stack(self.window) if len(self.window) == self.window.maxlen else None
        prefix = None
        if self._prefix is not None:
            if window is not None and self._prefix[0] == index:
                prefix = self._prefix[1]
                self.frames_from_prefix += 1
            self._prefix = None
        thigh_window, thigh_in_gait = None, False
        if self.thigh is not None:
            if present["r_thigh"]:
                thigh_quats = orientations.quats[:, orientations.segments.index("r_thigh")]  # (2, 4)
                features = frame_thigh_features(thigh_quats, MODEL_RATE_HZ)  # (3,) [θ rad, θ rate, ψ]
                self.thigh_window.append(features)
                thigh_in_gait = self.thigh_gait.update(math.degrees(float(features[0])))
            else:
                self.thigh_window.clear()
                self.thigh_gait.reset()
            if len(self.thigh_window) == self.thigh_window.maxlen:
                thigh_window = np.stack(self.thigh_window)
        left_knee_deg = None
        if self._left_knee >= 0 and present.get("l_thigh") and present.get("l_shank"):
            # from the token as AEPM's window holds it (float32), as the offline track does
            left_token = tokens[self._left_knee].astype(np.float32)[None]
            left_knee_deg = float(flexion_from_knee_token(left_token, self.settings.preset)[0])
        return PendingFrame(t_s, window, thigh_window, received_s, prefix, index, thigh_in_gait, left_knee_deg)

    def prefix_wanted(self) -> np.ndarray | None:
        """(F-1, T, C) the first frames of the next frame's window, when they are known and their
        ``Prefix`` is not yet: the daemon computes it between frames, for :meth:`set_prefix`."""
        n_frames = self.window.maxlen or 0
        if self._window_end != self.next_frame - 1 or len(self.window) < n_frames - 1:
            return None
        if self._prefix is not None and self._prefix[0] == self.next_frame:
            return None
        return np.stack(list(self.window)[-(n_frames - 1) :])

    def set_prefix(self, prefix: AnyPrefix) -> None:
        """The ``Prefix`` of :meth:`prefix_wanted`'s frames, for the next frame."""
        self._prefix = (self.next_frame, prefix)
        self.prefixes_made += 1

    def hand_on(self, frame: PendingFrame, following: AnyPrefix | None) -> None:
        """Keep a span model's prefix of the next frame's window from ``frame``'s pass, also when
        the frame itself is not published (too late): the stream goes on a frame's step at a time."""
        if following is not None:
            self._prefix = (frame.index + 1, following)

    def finish(
        self,
        frame: PendingFrame,
        samples: np.ndarray | None,
        thigh: RawEstimate | None,
        following: AnyPrefix | None = None,
    ) -> KneeEstimate | None:
        """The frame's estimate from AEPM's (N, C) knee-token samples (None without a window) and the
        thigh estimator's (None without its window); None before the first frame with either.
        ``following``: a span model's prefix of the next frame's window, from this frame's pass."""
        self.hand_on(frame, following)
        aepm = None
        if samples is not None:
            # (N + 1, C): the samples and their mean token, whose flexion is the estimate's mean
            flexion = flexion_from_knee_token(np.vstack([samples, samples.mean(axis=0)]), self.settings.preset)
            mean_deg = float(flexion[-1])
            if self.symmetry is not None:
                if self.symmetry.bias.centre == "median":
                    mean_deg = float(np.median(flexion[:-1]))
                mean_deg = self.symmetry.update(mean_deg, frame.window[-1])  # type: ignore[index]
            aepm = RawEstimate(mean_deg, max(float(flexion[:-1].std()), MIN_STD_DEG) ** 2)
        if aepm is None and thigh is None and not self.publishing:
            return None
        self.publishing = True
        step = self.fusion.step(frame.t_s, aepm, thigh, frame.thigh_in_gait, frame.left_knee_deg)
        fused = step.fused
        return KneeEstimate(
            t=frame.t_s, angle_deg=fused.angle_deg, var_deg2=fused.var_deg2, aepm=_message(step.aepm),
            thigh=_message(step.thigh), status=fused.status,
            latency_ms=(time.perf_counter() - frame.received_s) * 1e3,
        )  # fmt: skip


def compile_live_kernels() -> None:
    """The front end's and the thigh features' compiled kernels, compiled (or loaded) before the
    first frame needs them (``imu_pose.live_frame``)."""
    live_frame.compile_kernels()
    frame_thigh_features(np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)), MODEL_RATE_HZ)


def _message(estimate: RawEstimate | None) -> SourceEstimate | None:
    return None if estimate is None else SourceEstimate(mean_deg=estimate.mean_deg, var_deg2=estimate.var_deg2)


def aepm_samples(
    estimator: KneeEstimator, frames: list[PendingFrame], streams: list[int] | None = None
) -> tuple[dict[int, np.ndarray], dict[int, AnyPrefix]]:
    """AEPM's (N, C) samples of every frame with a window, by position in ``frames`` (of any
    devices; ``streams``: each frame's device, all one device if None), with each frame's prefix of
    its next window (for :meth:`DevicePipeline.finish`).

    A window model finishes a frame from its last frame where its prefix was computed before it
    came, else from the whole window. A span model's frames all go one frame at a time: a frame
    without a prefix has it computed first, and a frame's pass gives the prefix of its device's
    next frame in the same list. So a backlog (several frames of a device in one pass, after a
    stall) costs a frame's step each, not a whole window each (34 against 2.6 ms for an ensemble of
    two 57-frame models on a slow day), and the service catches up instead of falling further behind."""
    samples: dict[int, np.ndarray] = {}
    following: dict[int, AnyPrefix] = {}
    with_window = [k for k, f in enumerate(frames) if f.window is not None]
    if not estimator.streams:
        nexts = [k for k in with_window if frames[k].prefix is not None]
        wholes = [k for k in with_window if frames[k].prefix is None]
        if nexts:
            last_frames = np.stack([frames[k].window[-1] for k in nexts])  # type: ignore[index]
            out = estimator.next_frames(last_frames, [frames[k].prefix for k in nexts])  # type: ignore[arg-type]
            samples.update(zip(nexts, out, strict=True))
        if wholes:
            samples.update(zip(wholes, estimator.batch(np.stack([frames[k].window for k in wholes])), strict=True))  # type: ignore[misc]
        return samples, following
    devices = streams if streams is not None else [0] * len(frames)
    successor: dict[int, int] = {}  # a frame -> its device's next frame in the list, their windows overlapping
    latest: dict[int, int] = {}
    for k in with_window:
        before = latest.get(devices[k])
        if before is not None and frames[before].index + 1 == frames[k].index:
            successor[before] = k
        latest[devices[k]] = k
    prefixes: dict[int, AnyPrefix] = {k: p for k in with_window if (p := frames[k].prefix) is not None}
    # the first frame of each chain without a prefix: its window's first frames, in one pass
    starts = [k for k in with_window if k not in prefixes and k not in successor.values()]
    if starts:
        made = estimator.prefixes(np.stack([frames[k].window[:-1] for k in starts]))  # type: ignore[index]
        prefixes.update(zip(starts, made, strict=True))
    ready = sorted(k for k in prefixes if k not in successor.values() or frames[k].prefix is not None)
    while ready:  # one step of every chain at a time, all devices in one pass
        last_frames = np.stack([frames[k].window[-1] for k in ready])  # type: ignore[index]
        out, after = estimator.stream_frames(last_frames, [prefixes[k] for k in ready])  # type: ignore[arg-type]
        samples.update(zip(ready, out, strict=True))
        following.update(zip(ready, after, strict=True))
        chained = [(successor[k], p) for k, p in zip(ready, after, strict=True) if k in successor]
        ready = [j for j, _ in chained if j not in samples]
        prefixes.update((j, p) for j, p in chained if j in ready)
    return samples, following


def prefixes_wanted(
    estimator: KneeEstimator, pipelines: list[DevicePipeline]
) -> list[tuple[DevicePipeline, AnyPrefix]]:
    """AEPM's work on the next frames' windows that needs no new sample, in one pass for every
    pipeline that wants it: done between frames, the next frame waits only for what its own
    samples add. The caller hands each pipeline its prefix (:meth:`DevicePipeline.set_prefix`)."""
    wanted = [(p, w) for p in pipelines if (w := p.prefix_wanted()) is not None]
    if not wanted:
        return []
    prefixes = estimator.prefixes(np.stack([w for _, w in wanted]))
    return [(pipeline, prefix) for (pipeline, _), prefix in zip(wanted, prefixes, strict=True)]
