"""Model inputs from recordings: per-file token arrays and random batches of windows.

A recording becomes an array of tokens (F, T, 3) at the model rate plus the right-knee flexion in
degrees per frame. Windows of ``n_frames`` consecutive frames never cross a file boundary.
"""

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose import quaternions
from imu_pose.canonical import SegmentOrientations, segment_orientations
from imu_pose.datasets import DatasetFile
from imu_pose.front_end import run_front_end
from imu_pose.noise import NoiseProfile
from imu_pose.presets import PAPER_KNEE_INDEX, PRESETS, joint_tokens, knee_flexion_deg, paper_tokens
from imu_pose.recording import Recording, load_recording
from imu_pose.resample import resample
from imu_pose.synthetic import synthesize

MODEL_RATE_HZ = 50.0


@dataclass(frozen=True)
class TokenTrack:
    """One recording's tokens and knee truth at the model rate."""

    source: str
    category: str
    tokens: np.ndarray  # (F, T, 3) float32, knee unmasked
    knee_flexion_deg: np.ndarray  # (F,)
    # (F + 1, 4) xyzw: the right thigh's canonical orientation from one frame before the first (the
    # thigh-only estimator's input; its rate at the first frame needs the frame before). None for
    # the paper preset, whose exp-map tokens do not come from segment orientations.
    thigh_quats: np.ndarray | None = None


def knee_index(preset: str) -> int:
    return PAPER_KNEE_INDEX if preset == "paper" else PRESETS[preset].knee_index


def n_tokens(preset: str) -> int:
    return 16 if preset == "paper" else PRESETS[preset].n_tokens


def flexion_from_knee_token(knee: np.ndarray, preset: str) -> np.ndarray:
    """Knee flexion (deg) from knee tokens (..., 3): the negated first exp-map component of the
    Human3.6M file for ``paper``, else the Grood-Suntay X angle of the canonical rotation vector."""
    if preset == "paper":
        return -np.degrees(knee[..., 0])
    # R = Rx(flexion) Rz(b) Ry(c) gives R[1, 1] = cos(flexion) cos(b) and R[2, 1] = sin(flexion)
    # cos(b), with |b| < 90 deg: scipy's as_euler("XZY")[0] without building a Rotation (the
    # service's every frame; tested against scipy)
    x, y, z, w = np.moveaxis(quaternions.from_rotvec(np.asarray(knee, dtype=np.float64)), -1, 0)
    return np.degrees(np.arctan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + z * z)))


def knee_euler_from_token(knee: np.ndarray, preset: str) -> np.ndarray:
    """(..., 3) Grood-Suntay angles in degrees (flexion, ab/adduction, rotation) of knee tokens."""
    flat = knee.reshape(-1, 3).astype(np.float64)
    rotation = Rotation.from_rotvec(-flat if preset == "paper" else flat)
    return rotation.as_euler("XZY", degrees=True).reshape(*knee.shape[:-1], 3)


def _category(path: Path) -> str:
    """A recording's category from its name: the stem without its take number."""
    return re.sub(r"_\d+$", "", re.sub(r"\.(txt|bvh|amc)(\.(gz|xz))?$", "", path.name))


def _load(file: DatasetFile | Path, format: str | None, rig: str | None) -> tuple[Recording, str]:
    """A shared-data file with its own rig and rate, or a path with its format and rig; and its category."""
    if isinstance(file, DatasetFile):
        return load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz), file.category
    if format is None:
        raise ValueError("a plain path needs its format")
    return load_recording(file, format, rig), _category(Path(file))


def track_from_file(
    file: DatasetFile | Path, preset: str, format: str | None = None, rig: str | None = None
) -> TokenTrack:
    """Tokens of one recording (a shared-data file, or a path with its format and rig)."""
    recording, category = _load(file, format, rig)
    motion = recording.motion
    if preset == "paper":
        if motion.raw_expmap is None or motion.format != "h36m" or motion.rate_hz != MODEL_RATE_HZ:
            raise ValueError(f"{motion.source}: the paper preset reads 50 Hz Human3.6M exp-map files only")
        tokens = paper_tokens(motion.raw_expmap)
        flexion = flexion_from_knee_token(tokens[:, PAPER_KNEE_INDEX], "paper")
    else:
        orientations = segment_orientations(resample(motion, MODEL_RATE_HZ), recording.rig)
        tokens = joint_tokens(orientations, PRESETS[preset])
        flexion = knee_flexion_deg(orientations)
        thigh = orientations.rotation("r_thigh").as_quat()
        # Mocap has no frame before its first: repeating it makes the first thigh rate zero.
        return TokenTrack(motion.source, category, tokens.astype(np.float32), flexion, np.vstack([thigh[:1], thigh]))
    return TokenTrack(motion.source, category, tokens.astype(np.float32), flexion)


def track_from_imu(
    file: DatasetFile | Path,
    preset: str,
    noise: NoiseProfile,
    seed: int,
    format: str | None = None,
    rig: str | None = None,
    protocol: str = "tpose-moves",
) -> TokenTrack:
    """Tokens through the whole IMU front end: a synthetic suit made from the recording, VQF,
    calibration on its ``protocol``, joint angles; the knee truth stays the mocap's."""
    if preset == "paper":
        raise ValueError("the paper preset reads Human3.6M angles; IMU input needs full, sparse8 or legs4")
    recording, category = _load(file, format, rig)
    truth = segment_orientations(resample(recording.motion, MODEL_RATE_HZ), recording.rig)
    suit = synthesize(recording, PRESETS[preset].segments, noise=noise, seed=seed, protocol=protocol)
    # One frame before the first, so that the root's heading rate at the first frame is measured
    # as a live stream measures it (from the frame before), not set to zero.
    frame_times = suit.motion_start_s + np.arange(-1, truth.n_frames) / MODEL_RATE_HZ
    front = run_front_end(suit.streams, suit.rate_hz, frame_times, protocol=protocol).orientations
    # The right shank carries the prosthesis, not a sensor: its token is masked (any value does).
    shank = np.broadcast_to([0.0, 0.0, 0.0, 1.0], (len(frame_times), 1, 4))
    orientations = SegmentOrientations(
        MODEL_RATE_HZ, (*front.segments, "r_shank"), np.concatenate([front.quats, shank], axis=1)
    )
    tokens = joint_tokens(orientations, PRESETS[preset])[1:]
    # The knee token is the truth the evaluation scores against: the mocap's knee, not the IMU thigh's.
    tokens[:, PRESETS[preset].knee_index] = (truth.rotation("r_thigh").inv() * truth.rotation("r_shank")).as_rotvec()
    thigh = orientations.rotation("r_thigh").as_quat()  # (F + 1, 4): the frame before the first included
    return TokenTrack(recording.motion.source, category, tokens.astype(np.float32), knee_flexion_deg(truth), thigh)


class WindowSampler:
    """Random batches of windows drawn from several tracks, reproducible from a seed."""

    def __init__(self, tracks: list[TokenTrack], n_frames: int) -> None:
        usable = [t for t in tracks if len(t.tokens) >= n_frames]
        if not usable:
            raise ValueError(f"no recording has {n_frames} frames")
        self.n_frames = n_frames
        self.tokens = np.concatenate([t.tokens for t in usable])  # (ΣF, T, 3)
        self.sources = [t.source for t in usable]
        self.windows_per_source = [len(t.tokens) - n_frames + 1 for t in usable]
        starts, offset = [], 0
        for track in usable:
            starts.append(offset + np.arange(len(track.tokens) - n_frames + 1))
            offset += len(track.tokens)
        self.starts = np.concatenate(starts)  # first frame of every window
        self._track_ends = np.cumsum([len(t.tokens) for t in usable])

    def sources_of(self, starts: np.ndarray) -> list[str]:
        """The recording each window beginning at ``starts`` is cut from."""
        return [self.sources[i] for i in np.searchsorted(self._track_ends, starts, side="right")]

    def __len__(self) -> int:
        return len(self.starts)

    def epoch(
        self, seed: int, n_windows: int, batch_size: int, probabilities: np.ndarray | None = None
    ) -> list[np.ndarray]:
        """Window starts for one epoch, in batches: ``n_windows`` drawn without replacement, or with
        replacement by ``probabilities`` (one a window, in ``starts``' order; aepm/person_balance.py)."""
        rng = np.random.default_rng(seed)
        if probabilities is None:
            chosen = rng.permutation(len(self.starts))[: min(n_windows, len(self.starts))]
        else:
            chosen = rng.choice(len(self.starts), size=n_windows, p=probabilities)
        return [self.starts[chosen[i : i + batch_size]] for i in range(0, len(chosen), batch_size)]

    def gather(self, starts: np.ndarray) -> np.ndarray:
        """(B, F, T, 3) windows beginning at ``starts``."""
        return self.tokens[starts[:, None] + np.arange(self.n_frames)]


def token_statistics(tracks: list[TokenTrack], floor: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Per-token, per-channel mean and standard deviation (floored) of the training tokens."""
    stacked = np.concatenate([t.tokens for t in tracks]).astype(np.float64)
    return stacked.mean(axis=0), np.maximum(stacked.std(axis=0), floor)
