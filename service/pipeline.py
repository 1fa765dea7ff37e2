"""One device's estimation pipeline, message by message: IMU batches in, knee estimates out.

IMU batches -> ``StreamingFrontEnd`` (filters, calibration on the protocol) -> joint tokens per
model frame -> the last 25 frames -> AEPM's serving path -> (thigh-only estimator) -> Kalman
fusion. Model frames lie on the 50 Hz grid counted from the protocol's start; a frame is made once
every sensor's samples have passed it, so the numbers do not depend on how samples are batched or
interleaved, and equal those of offline evaluation (``kneestream evaluate --input imu``).
"""

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from aepm.evaluate import MIN_STD_DEG
from aepm.model import AEPM
from aepm.serving import WindowEstimator
from aepm.windows import MODEL_RATE_HZ, flexion_from_knee_token
from fusion.kalman import FusionSettings, KneeFusion
from fusion.thigh import ThighRegressor, thigh_features
from imu_pose.canonical import SegmentOrientations
from imu_pose.front_end import StreamingFrontEnd
from imu_pose.presets import PRESETS, joint_tokens
from service.messages import ImuBatch, KneeEstimate, SourceEstimate


@dataclass(frozen=True)
class PipelineSettings:
    preset: str = "full"
    imu_rate_hz: float = 100.0
    protocol_start_s: float = 0.0  # sensor time at which the calibration protocol begins
    use_mag: bool = True


class DevicePipeline:
    def __init__(
        self,
        settings: PipelineSettings,
        model: AEPM,
        thigh: ThighRegressor | None = None,
        estimator: WindowEstimator | None = None,
    ) -> None:
        """``estimator``: the model's serving path, when one is already built (tracing takes a second)."""
        self.settings = settings
        self.preset = PRESETS[settings.preset]
        if model.config.n_tokens != self.preset.n_tokens:
            raise ValueError(f"the model reads {model.config.n_tokens} tokens, preset {settings.preset} has "
                             f"{self.preset.n_tokens}")  # fmt: skip
        self.front = StreamingFrontEnd(
            self.preset.segments, settings.imu_rate_hz, protocol_start_s=settings.protocol_start_s,
            use_mag=settings.use_mag,
        )  # fmt: skip
        self.estimator = estimator or WindowEstimator(model)
        self.thigh = thigh
        self.fusion = KneeFusion(FusionSettings(sources=("aepm", "thigh") if thigh else ("aepm",)))
        self.window: deque[np.ndarray] = deque(maxlen=model.config.n_frames)
        self.thigh_window: deque[np.ndarray] = deque(maxlen=thigh.config.n_frames if thigh else 1)
        self.next_frame = 0  # index on the model-rate grid
        self.last_t_s = dict.fromkeys(self.preset.segments, -math.inf)

    def frame_time_s(self, index: int) -> float:
        return self.settings.protocol_start_s + index / MODEL_RATE_HZ

    def push(self, segment: str, batch: ImuBatch) -> list[KneeEstimate]:
        """One sensor's batch; returns the estimates of the frames it completes. A segment the
        preset does not use is ignored; a batch older than its sensor's newest sample is refused."""
        received_s = time.perf_counter()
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
        if self.next_frame == 0:  # the first frame after the protocol's moves
            self.next_frame = math.ceil((self.front.facing_grid_s[-1] - self.settings.protocol_start_s) * MODEL_RATE_HZ)
        newest = min(self.last_t_s.values())
        estimates = []
        while self.frame_time_s(self.next_frame) <= newest:
            estimates.extend(self._frame(self.next_frame, received_s))
            self.next_frame += 1
        return estimates

    def _frame(self, index: int, received_s: float) -> list[KneeEstimate]:
        t_s = self.frame_time_s(index)
        times = np.array([self.frame_time_s(index - 1), t_s])  # the frame before gives the rates
        front = self.front.orientations(times)
        self.front.forget_before(times[0])
        shank = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (2, 1, 4))  # the prosthesis: masked, any value
        orientations = SegmentOrientations(
            MODEL_RATE_HZ, (*front.segments, "r_shank"), np.concatenate([front.quats, shank], axis=1)
        )
        self.window.append(joint_tokens(orientations, self.preset)[-1].astype(np.float32))
        aepm = thigh = None
        if len(self.window) == self.window.maxlen:
            samples = self.estimator(np.stack(self.window))  # (N, 3) knee-token samples
            flexion = flexion_from_knee_token(samples, self.settings.preset)
            mean = float(flexion_from_knee_token(samples.mean(axis=0, keepdims=True), self.settings.preset)[0])
            aepm = SourceEstimate(mean_deg=mean, var_deg2=max(float(flexion.std()), MIN_STD_DEG) ** 2)
            self.fusion.update("aepm", t_s, aepm.mean_deg, aepm.var_deg2)
        if self.thigh is not None:
            self.thigh_window.append(thigh_features(orientations.rotation("r_thigh"), MODEL_RATE_HZ)[-1])
            if len(self.thigh_window) == self.thigh_window.maxlen:
                mean_deg, var_deg2 = self.thigh.estimate_window(np.stack(self.thigh_window))
                thigh = SourceEstimate(mean_deg=mean_deg, var_deg2=var_deg2)
                self.fusion.update("thigh", t_s, mean_deg, var_deg2)
        if aepm is None and thigh is None:
            return []
        fused = self.fusion.estimate(t_s)
        return [
            KneeEstimate(
                t=t_s, angle_deg=fused.angle_deg, var_deg2=fused.var_deg2, aepm=aepm, thigh=thigh,
                status=fused.status, latency_ms=(time.perf_counter() - received_s) * 1e3,
            )
        ]  # fmt: skip
