"""A recorded suit through the live daemon's per-device pipeline, offline, and scored against a truth.

The messages are those ``kneestream replay --suit`` publishes (``service.suit_replay``), read as
the daemon reads them (``ImuBatch``) and pushed in the same order into the same
``DevicePipeline``, its calibration protocol starting at the first sample on the sample grid as
the daemon's does: the estimates equal the live ones (``tests/test_suit.py``). A refused
calibration starts the protocol again with the next message, as the daemon does.

Scoring (``kneestream evaluate --suit``): every published estimate of the chosen estimator
(``fused``: the published angle; ``aepm``/``thigh``: that source's own) at a frame the truth
covers (interpolated linearly, not across a gap of more than two of its samples); frames before
the first estimate (calibrating, then filling the model's window) are left out and counted, and
so are estimates without the estimator's value or without a truth.
"""

from dataclasses import dataclass, field

import numpy as np

from aepm.evaluate import TrackEstimate, score
from aepm.left_knee_bias import LeftKneeBias
from aepm.model import AEPM
from aepm.serving import WindowEstimator
from aepm.windows import MODEL_RATE_HZ
from fusion.thigh import ThighEstimator
from fusion.variance import SourceCalibrations
from imu_pose.calibration import CalibrationError
from imu_pose.readers.suit_recording import SuitRecording
from service.messages import ImuBatch, KneeEstimate
from service.pipeline import DevicePipeline, PipelineSettings
from service.replay import ReplayMessage
from service.suit_replay import suit_messages

STATUSES = ("ok", "degraded", "no_input")


@dataclass
class SuitRun:
    estimates: list[KneeEstimate] = field(default_factory=list)
    refusals: list[str] = field(default_factory=list)  # calibrations refused, with the reason
    pipeline: DevicePipeline | None = None  # the last one (its front end holds the calibration)


def run_suit(recording: SuitRecording, preset: str, model: AEPM, thigh: ThighEstimator | None,
             calibrations: SourceCalibrations | None, samples_per_message: int = 1,
             left_knee_bias: LeftKneeBias | None = None) -> SuitRun:  # fmt: skip
    """Every estimate the daemon would publish for the recording replayed (calibrating heartbeats aside)."""
    messages = [m for m in suit_messages("offline", recording, samples_per_message) if "/imu/" in m.key]
    return run_messages(messages, recording.rate_hz, recording.suit.calibration, recording.has_mag, preset, model,
                        thigh, calibrations, left_knee_bias)  # fmt: skip


def run_messages(messages: list[ReplayMessage], rate_hz: float, protocol: str, use_mag: bool, preset: str,
                 model: AEPM, thigh: ThighEstimator | None, calibrations: SourceCalibrations | None,
                 left_knee_bias: LeftKneeBias | None = None) -> SuitRun:  # fmt: skip
    run = SuitRun()
    estimator = WindowEstimator(model)  # built once (a second): a refused calibration's next pipeline reuses it
    for message in messages:
        batch = ImuBatch.model_validate_json(message.payload)
        segment = message.key.rsplit("/", 1)[1]
        if run.pipeline is None:  # the protocol's clock: the first sample on the sample grid
            start_s = round(batch.t[0] * rate_hz) / rate_hz
            settings = PipelineSettings(preset, rate_hz, start_s, protocol, use_mag, left_knee_bias=left_knee_bias)
            run.pipeline = DevicePipeline(settings, model, thigh, estimator, calibrations)
        try:
            run.estimates += run.pipeline.push(segment, batch)
        except CalibrationError as error:
            run.refusals.append(f"{batch.t[-1]:.2f} s: {error}")
            run.pipeline = None
    return run


def truth_at(t_s: np.ndarray, truth_t_s: np.ndarray, truth_deg: np.ndarray) -> np.ndarray:
    """The truth interpolated at ``t_s``; NaN outside it and inside its gaps (over two of its steps)."""
    values = np.interp(t_s, truth_t_s, truth_deg)
    after = np.clip(np.searchsorted(truth_t_s, t_s), 1, len(truth_t_s) - 1)
    step = np.median(np.diff(truth_t_s)) if len(truth_t_s) > 1 else 0.0
    outside = (t_s < truth_t_s[0]) | (t_s > truth_t_s[-1]) | (truth_t_s[after] - truth_t_s[after - 1] > 2.0 * step)
    return np.where(outside, np.nan, values)


def scored(run: SuitRun, estimator: str, truth: tuple[np.ndarray, np.ndarray]) -> tuple[dict, dict]:
    """(the report's scores, the frames' accounting) of ``estimator`` against ``truth``."""
    estimates = run.estimates
    means, variances = [], []
    for e in estimates:
        source = {"fused": e, "aepm": e.aepm, "thigh": e.thigh}[estimator]
        if source is None or e.status == "no_input":
            means.append(np.nan), variances.append(np.nan)
        else:
            means.append(source.angle_deg if estimator == "fused" else source.mean_deg)  # type: ignore[union-attr]
            variances.append(source.var_deg2)
    t_s = np.array([e.t for e in estimates])
    reference = truth_at(t_s, *truth) if len(t_s) else np.zeros(0)
    usable = np.isfinite(means) & np.isfinite(reference)
    status_share = {s: float(np.mean([e.status == s for e in estimates])) if estimates else 0.0 for s in STATUSES}
    frames = {  # model frames from the recording's start (its time 0) to the first estimate
        "before_first_estimate": round(float(t_s[0]) * MODEL_RATE_HZ) if len(t_s) else 0,
        "published": len(estimates),
        "without_estimate": int(np.sum(~np.isfinite(means))),
        "without_truth": int(np.sum(np.isfinite(means) & ~np.isfinite(reference))),
        "scored": int(usable.sum()),
        "status_share": status_share,
    }
    if not usable.any():
        raise ValueError("no estimate of the recording falls on its truth: is the truth on the recording's clock?")
    mean, std = np.asarray(means)[usable], np.sqrt(np.asarray(variances)[usable])
    estimate = TrackEstimate(reference[usable], mean[None], mean, std, np.zeros((int(usable.sum()), 3)), None)
    return score(estimate).as_dict(), frames
