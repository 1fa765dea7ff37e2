"""Sensor faults on a synthetic suit, fed through a device pipeline without a network.

The degradation checks and the clinician figure need the pipeline's exact response to a sensor
going silent: here a suit's batches go through :class:`DevicePipeline` in sensor-time order, as the
daemon's worker would receive them, except those of the silenced segments inside their spans.
"""

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from aepm.windows import MODEL_RATE_HZ
from fusion.kalman import FusionCounters
from fusion.offline import FusedSeries, KneeSeries
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS, knee_flexion_deg
from imu_pose.recording import Recording, load_recording
from imu_pose.resample import resample
from imu_pose.synthetic import SyntheticSuit, synthesize
from service.messages import ImuBatch, KneeEstimate
from service.pipeline import DevicePipeline


def walk_suit(
    path: Path, n_frames: int | None = None, seed: int = 0, protocol: str = "tpose-moves"
) -> tuple[Recording, SyntheticSuit]:
    """A known recording (its first ``n_frames`` mocap frames) and its synthetic ``full`` suit,
    ``mems`` noise, beginning with the calibration ``protocol``: what the fault scenarios, their
    tests and the benches replay."""
    file = describe(path)
    if file is None:
        raise ValueError(f"{path}: not a recording of the shared data")
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    if n_frames is not None:
        motion = recording.motion
        motion = replace(motion, local_quats=motion.local_quats[:n_frames],
                         translations_m=motion.translations_m[:n_frames], raw_expmap=None)  # fmt: skip
        recording = replace(recording, motion=motion)
    suit = synthesize(recording, PRESETS["full"].segments, noise=NOISE_PROFILES["mems"], seed=seed, protocol=protocol)
    return recording, suit


@dataclass(frozen=True)
class Silence:
    segments: tuple[str, ...]
    start_s: float  # motion time (from the recording's first frame)
    end_s: float


def suit_batches(suit: SyntheticSuit, samples_per_batch: int, silences: tuple[Silence, ...] = ()) -> list:
    """(segment, ImuBatch) in sensor-time order, without the samples of the silenced spans."""
    batches = []
    for segment, stream in suit.streams.items():
        keep = np.ones(len(stream.t_s), bool)
        for silence in silences:
            if segment in silence.segments:
                motion_s = stream.t_s - suit.motion_start_s
                keep &= ~((motion_s >= silence.start_s) & (motion_s < silence.end_s))
        t_s, gyr, acc, mag = stream.t_s[keep], stream.gyr_rad_s[keep], stream.acc_m_s2[keep], stream.mag_ut[keep]
        # a sensor that stops sends what it has: batches end at a silence
        runs = np.split(np.arange(len(t_s)), np.flatnonzero(np.diff(np.flatnonzero(keep)) > 1) + 1)
        for run in runs:
            for k in range(0, len(run), samples_per_batch):
                part = run[k : k + samples_per_batch]
                batch = ImuBatch(v=1, t=t_s[part].tolist(), gyr=gyr[part].tolist(), acc=acc[part].tolist(),
                                 mag=mag[part].tolist())  # fmt: skip
                batches.append((segment, batch))
    return sorted(batches, key=lambda b: b[1].t[-1])


def run_scenario(
    pipeline: DevicePipeline, suit: SyntheticSuit, silences: tuple[Silence, ...] = (), samples_per_batch: int = 5
) -> list[KneeEstimate]:
    batches = suit_batches(suit, samples_per_batch, silences)
    return [estimate for segment, batch in batches for estimate in pipeline.push(segment, batch)]


def truth_at(recording: Recording, suit: SyntheticSuit, t_s: np.ndarray) -> np.ndarray:
    """The recording's knee flexion (deg) at sensor times ``t_s`` (model frames); NaN outside it."""
    truth = knee_flexion_deg(segment_orientations(resample(recording.motion, MODEL_RATE_HZ), recording.rig))
    index = np.round((np.asarray(t_s) - suit.motion_start_s) * MODEL_RATE_HZ).astype(int)
    inside = (index >= 0) & (index < len(truth))
    return np.where(inside, truth[np.clip(index, 0, len(truth) - 1)], np.nan)


def fused_series(estimates: list[KneeEstimate], counters: FusionCounters) -> FusedSeries:
    """The published estimates as series (NaN where a source gave none), for scoring and figures."""

    def source(name: str) -> KneeSeries:
        values = [getattr(e, name) for e in estimates]
        return KneeSeries(np.array([v.mean_deg if v else np.nan for v in values]),
                          np.array([v.var_deg2 if v else np.nan for v in values]))  # fmt: skip

    fused = KneeSeries(np.array([e.angle_deg for e in estimates]), np.array([e.var_deg2 for e in estimates]))
    return FusedSeries(source("aepm"), source("thigh"), fused, np.array([e.status for e in estimates]), counters)
