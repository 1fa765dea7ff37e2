"""``kneestream evaluate --recording``: a recorded session's IMU input through the pipeline again.

The batches go through :class:`DevicePipeline` in the order they arrived, as the daemon's worker
took them; a new pipeline begins where the daemon began one (its ``started``/``resumed``
calibration events, at the protocol's start time they carry), and the batches that came while
the daemon waited for its sensors' clock (after a ``requested`` event) go to the next one. So,
with the same weights, the estimates are the live ones (tested to 1e-4 deg); with others, the
same session through a new model. Where the session has truth (a replay's ``truth/knee``) the
estimates are scored; where it has live estimates, they are compared.
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aepm.left_knee_bias import LeftKneeBias
from aepm.model import AEPM
from aepm.windows import MODEL_RATE_HZ
from fusion.thigh import ThighEstimator, ThighRegressor
from fusion.variance import SourceCalibrations
from imu_pose.calibration import CalibrationError
from service.messages import ImuBatch, KneeEstimate, parse_imu_batch
from service.pipeline import DevicePipeline, PipelineSettings
from service.recording.reader import Recording
from service.recording.schemas import CALIBRATION, ESTIMATE, IMU, STATUS, TRUTH

SCORED = ("ok", "degraded")  # the statuses whose angle means something


@dataclass
class RecordedSession:
    """What a re-run needs of a recording, in arrival order."""

    events: list[tuple[str, object]] = field(default_factory=list)  # ("imu", (segment, batch)) / ("calibration", dict)
    truth_deg: dict[int, float] = field(default_factory=dict)  # by model frame
    live: list[KneeEstimate] = field(default_factory=list)
    status: dict | None = None  # the first status answer: the daemon's preset, thigh, variances


def read_session(path: Path) -> RecordedSession:
    session = RecordedSession()
    for message in Recording(path).messages():
        if message.schema_name == IMU.schema_name:
            try:
                batch = parse_imu_batch(message.payload)
            except ValueError:  # rejected live too: never reached the pipeline
                continue
            session.events.append(("imu", (message.key.rsplit("/", 1)[1], batch)))
        elif message.schema_name == CALIBRATION.schema_name:
            session.events.append(("calibration", json.loads(message.payload)))
        elif message.schema_name == TRUTH.schema_name:
            truth = json.loads(message.payload)
            session.truth_deg[round(truth["t"] * MODEL_RATE_HZ)] = truth["angle_deg"]
        elif message.schema_name == ESTIMATE.schema_name:
            session.live.append(KneeEstimate.model_validate_json(message.payload))
        elif message.schema_name == STATUS.schema_name and session.status is None:
            session.status = json.loads(message.payload)
    return session


def rerun(session: RecordedSession, preset: str, model: AEPM, thigh: ThighRegressor | None,
          calibrations: SourceCalibrations | None, imu_rate_hz: float = 100.0, protocol: str = "tpose-moves",
          left_knee_bias: LeftKneeBias | None = None, use_mag: bool = True) -> list[KneeEstimate]:  # fmt: skip
    """The estimates of the recorded input, through a pipeline begun where the daemon began one,
    with the daemon's calibration protocol, magnetometer use and left-knee bias (its status says
    which)."""
    thigh_estimator = ThighEstimator(thigh) if thigh else None
    estimator = None  # the model's serving path, built once by the first pipeline

    def new_pipeline(start_s: float) -> DevicePipeline:
        nonlocal estimator
        settings = PipelineSettings(preset, imu_rate_hz, start_s, protocol, use_mag, left_knee_bias=left_knee_bias)
        pipeline = DevicePipeline(settings, model, thigh_estimator, estimator, calibrations)
        estimator = pipeline.estimator
        return pipeline

    estimates: list[KneeEstimate] = []
    pipeline: DevicePipeline | None = None
    waiting: list = []  # batches that came while no pipeline ran (the daemon held them for its clock)
    told = any(kind == "calibration" for kind, _ in session.events)

    def feed(segment: str, batch: ImuBatch) -> None:
        nonlocal pipeline
        try:
            estimates.extend(pipeline.push(segment, batch, 0.0))  # type: ignore[union-attr]
        except CalibrationError:
            pipeline = None  # the daemon starts the protocol again: its next "started" event
        except ValueError:
            pass  # refused live too (out of order): it never reached the filters

    for kind, item in session.events:
        if kind == "calibration":
            event = item["event"]  # type: ignore[index]
            if event == "requested":
                pipeline = None
            elif event in ("started", "resumed"):
                start_s = float(item["t"])  # type: ignore[index]
                pipeline = new_pipeline(start_s)
                half_period_s = 0.5 / imu_rate_hz
                for segment, batch in waiting:
                    if batch.t[0] >= start_s - half_period_s:
                        feed(segment, batch)
                waiting = []
            continue
        if pipeline is None:
            waiting.append(item)
        else:
            feed(*item)  # type: ignore[misc]
    if not told and waiting:  # a recording without the daemon's events: the protocol from the first sample
        first_s = min(batch.t[0] for _, batch in waiting)
        pipeline = new_pipeline(round(first_s * imu_rate_hz) / imu_rate_hz)
        for segment, batch in waiting:
            feed(segment, batch)
    return estimates


def score(estimates: list[KneeEstimate], truth_deg: dict[int, float]) -> dict:
    """RMSE and the ±1σ/±2σ coverage of the estimates with an angle, against the truth."""
    pairs = [(e, truth_deg[k]) for e in estimates if e.status in SCORED
             and (k := round(e.t * MODEL_RATE_HZ)) in truth_deg]  # fmt: skip
    if not pairs:
        return {"scored": 0}
    error = np.array([e.angle_deg - truth for e, truth in pairs])
    std = np.sqrt([e.var_deg2 for e, _ in pairs])
    return {
        "scored": len(pairs),
        "rmse_deg": float(np.sqrt(np.mean(error**2))),
        "coverage_1sigma": float(np.mean(np.abs(error) <= std)),
        "coverage_2sigma": float(np.mean(np.abs(error) <= 2 * std)),
    }


def against_live(estimates: list[KneeEstimate], live: list[KneeEstimate]) -> dict:
    """How far the re-run is from what the daemon published, frame by frame (its angled estimates)."""
    offline = {round(e.t * MODEL_RATE_HZ * 1000): e for e in estimates}
    differences = []
    missing = 0
    for estimate in live:
        if estimate.status not in SCORED:
            continue
        twin = offline.get(round(estimate.t * MODEL_RATE_HZ * 1000))
        if twin is None:
            missing += 1
            continue
        differences.append(abs(twin.angle_deg - estimate.angle_deg))
    return {
        "compared": len(differences),
        "live_without_rerun": missing,
        "max_abs_difference_deg": max(differences) if differences else math.nan,
    }
