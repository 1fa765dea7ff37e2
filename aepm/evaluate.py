"""The paper's evaluation protocol and the report of DESIGN.md.

Last-frame protocol: a window slides one frame at a time over each recording and only its newest
frame is scored, so no estimate uses a future frame. Per frame the N reparameterised samples give
the mean estimate (their average), the best sample, and the spread (their standard deviation),
from which the ±1σ/±2σ coverage and the Gaussian NLL of the truth follow.
"""

from dataclasses import asdict, dataclass

import numpy as np
import torch

from aepm.ensemble import AEPMEnsemble, members_of
from aepm.model import AEPM
from aepm.windows import TokenTrack, flexion_from_knee_token, knee_euler_from_token

# A floor on the spread so that a collapsed set of samples cannot give an infinite NLL (deg).
MIN_STD_DEG = 0.1


@dataclass(frozen=True)
class TrackEstimate:
    """Last-frame estimates for one recording: frames ``n_frames - 1`` onwards of the track."""

    truth_deg: np.ndarray  # (F',)
    samples_deg: np.ndarray  # (N, F')
    mean_deg: np.ndarray  # (F',)
    std_deg: np.ndarray  # (F',)
    truth_euler_deg: np.ndarray  # (F', 3)
    mean_euler_deg: np.ndarray | None  # (F', 3); None for an estimator of flexion alone


@dataclass(frozen=True)
class Scores:
    n_frames: int
    mean_rmse_deg: float
    best_rmse_deg: float
    euler3_rmse_deg: float | None
    # The "RMSE" of the paper's published code (its train.py): per frame the root mean square of
    # the three Euler errors, then the mean over frames (not the root of the mean square over
    # them), which we believe its tables report (README, "The AEPM model").
    euler3_frame_rms_deg: float | None
    coverage_1sigma: float
    coverage_2sigma: float
    nll: float
    mean_z2: float  # 1 for an honest Gaussian variance

    def as_dict(self) -> dict:
        return asdict(self)


def _windows_last_frames(model: AEPM, tokens: torch.Tensor, batch_size: int) -> torch.Tensor:
    """(F, T, C) raw tokens -> (F', N, C) raw knee-token samples of every window's last frame."""
    n_frames, knee = model.config.n_frames, model.config.knee_index
    starts = torch.arange(len(tokens) - n_frames + 1)
    knees = []
    for i in range(0, len(starts), batch_size):
        windows = tokens[starts[i : i + batch_size, None] + torch.arange(n_frames)]  # (B, F, T, C)
        x = model.normalise(windows)
        last = model.last_frame_estimates(x)[:, :, 0] if model.config.causal else model.estimates(x)[:, :, -1]
        knees.append(model.denormalise(last)[:, :, knee])  # (B, N, C)
    return torch.cat(knees)


def _along_sequence(model: AEPM, tokens: torch.Tensor, chunk_frames: int = 128, batch_size: int = 32) -> torch.Tensor:
    """As ``_windows_last_frames`` for a span model, whose frames are each computed once: the track
    in chunks of ``chunk_frames`` frames, each after the window's first frames before it as context."""
    context = model.config.n_frames - 1
    firsts = torch.arange(context, len(tokens), chunk_frames)  # the first frame each chunk scores
    frames = (firsts[:, None] - context + torch.arange(context + chunk_frames)).clamp(max=len(tokens) - 1)
    knees = []
    for i in range(0, len(firsts), batch_size):
        # (B, context + chunk, T, C); the last chunk's end repeats the last frame, and causal
        # attention keeps those repeats out of the frames before them
        samples = model.estimates(model.normalise(tokens[frames[i : i + batch_size]]))[:, :, context:]
        knee = model.denormalise(samples)[..., model.config.knee_index, :]  # (B, N, chunk, C)
        knees.append(knee.transpose(1, 2).reshape(-1, knee.shape[1], knee.shape[3]))  # (B·chunk, N, C)
    return torch.cat(knees)[: len(tokens) - context]


@torch.no_grad()
def estimate_track(model: AEPM | AEPMEnsemble, track: TokenTrack, preset: str, batch_size: int = 1024) -> TrackEstimate:
    """Last-frame estimates of one track; an ensemble's members' samples pooled (K·N)."""
    n_frames, knee = model.config.n_frames, model.config.knee_index
    tokens = torch.from_numpy(track.tokens)  # (F, T, C)
    along = bool(model.config.temporal_span)  # a frame sees no further back than its window
    knees = torch.cat(
        [
            _along_sequence(m, tokens) if along else _windows_last_frames(m, tokens, batch_size)
            for m in members_of(model)
        ],
        dim=1,
    )  # (F', K·N, C)
    knee_samples = knees.numpy().transpose(1, 0, 2)  # (N, F', C)
    truth_tokens = track.tokens[n_frames - 1 :, knee]
    samples = flexion_from_knee_token(knee_samples, preset)
    mean_token = knee_samples.mean(axis=0)
    return TrackEstimate(
        truth_deg=flexion_from_knee_token(truth_tokens, preset),
        samples_deg=samples,
        mean_deg=flexion_from_knee_token(mean_token, preset),
        std_deg=np.maximum(samples.std(axis=0), MIN_STD_DEG),
        truth_euler_deg=knee_euler_from_token(truth_tokens, preset),
        mean_euler_deg=knee_euler_from_token(mean_token, preset),
    )


def from_frame(estimate: TrackEstimate, first_frame: int, n_frames: int) -> TrackEstimate:
    """The estimate scored from the track's frame ``first_frame`` on (0-based), its first being
    frame ``n_frames - 1``: models of different windows compared on the frames they share."""
    skip = max(first_frame - (n_frames - 1), 0)
    if skip >= len(estimate.truth_deg):
        raise ValueError(f"frame {first_frame} is past the recording's last estimate")
    euler = estimate.mean_euler_deg
    return TrackEstimate(
        truth_deg=estimate.truth_deg[skip:], samples_deg=estimate.samples_deg[:, skip:],
        mean_deg=estimate.mean_deg[skip:], std_deg=estimate.std_deg[skip:],
        truth_euler_deg=estimate.truth_euler_deg[skip:], mean_euler_deg=None if euler is None else euler[skip:],
    )  # fmt: skip


def score(estimate: TrackEstimate) -> Scores:
    error = estimate.mean_deg - estimate.truth_deg
    best = np.min(np.abs(estimate.samples_deg - estimate.truth_deg), axis=0)
    z = np.abs(error) / estimate.std_deg
    nll = 0.5 * np.log(2 * np.pi * estimate.std_deg**2) + 0.5 * z**2
    euler = estimate.mean_euler_deg
    euler_error = None if euler is None else euler - estimate.truth_euler_deg  # (F', 3)
    return Scores(
        n_frames=len(error),
        mean_rmse_deg=float(np.sqrt(np.mean(error**2))),
        best_rmse_deg=float(np.sqrt(np.mean(best**2))),
        euler3_rmse_deg=None if euler_error is None else float(np.sqrt(np.mean(euler_error**2))),
        euler3_frame_rms_deg=None if euler_error is None else float(np.mean(np.sqrt(np.mean(euler_error**2, axis=1)))),
        coverage_1sigma=float(np.mean(z <= 1.0)),
        coverage_2sigma=float(np.mean(z <= 2.0)),
        nll=float(np.mean(nll)),
        mean_z2=float(np.mean(z**2)),
    )


def average(scores: list[dict]) -> dict:
    """Unweighted average of score dicts (frames are summed)."""
    keys = [k for k in scores[0] if k != "n_frames"]
    averaged = {k: None if scores[0][k] is None else float(np.mean([s[k] for s in scores])) for k in keys}
    return {"n_frames": int(sum(s["n_frames"] for s in scores)), **averaged}
