"""Training and evaluation of the thigh-only estimator on the shared recordings.

Tracks come from mocap (the right thigh's canonical orientation at 50 Hz and the knee flexion);
each training window's thigh angles are offset by a random constant, as a thigh IMU's mounting
and calibration errors offset them (``angle_offset_deg``, one sigma per angle).
"""

import json
import pickle
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from aepm.splits import split_files
from aepm.train import ALL_DATASETS
from aepm.windows import MODEL_RATE_HZ
from fusion.thigh import ThighConfig, ThighRegressor, feature_windows, thigh_features
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import DatasetFile
from imu_pose.presets import knee_flexion_deg
from imu_pose.recording import load_recording
from imu_pose.resample import resample


@dataclass(frozen=True)
class ThighTrack:
    source: str
    category: str
    features: np.ndarray  # (F, 3)
    knee_flexion_deg: np.ndarray  # (F,)


def thigh_track(file: DatasetFile) -> ThighTrack:
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    orientations = segment_orientations(resample(recording.motion, MODEL_RATE_HZ), recording.rig)
    features = thigh_features(orientations.quats[:, orientations.segments.index("r_thigh")], MODEL_RATE_HZ)
    return ThighTrack(str(file.path), file.category, features, knee_flexion_deg(orientations).astype(np.float32))


@dataclass(frozen=True)
class ThighTrainSettings:
    data_root: str = "../shared/data"
    run_dir: str = "runs/thigh"
    seed: int = 0
    steps: int = 3000
    validate_every: int = 250
    batch_size: int = 512
    lr: float = 2e-3
    angle_offset_deg: float = 2.0
    datasets: tuple[str, ...] = ALL_DATASETS
    hold_out_calibration: bool = False  # leave the calibration split's subjects out of training
    hold_out_fold: bool = False  # a fold model: the calibration and the fold split's subjects out
    leave_out_fold: int | None = None  # a person fold's people out too (aepm/splits.toml person_folds)


def _windows(tracks: list[ThighTrack], n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    usable = [t for t in tracks if len(t.features) >= n_frames]
    windows = np.concatenate([feature_windows(t.features, n_frames) for t in usable])  # (ΣF', W, 3)
    knees = np.concatenate([t.knee_flexion_deg[n_frames - 1 :] for t in usable])
    return windows, knees


def estimate_thigh(model: ThighRegressor, track: ThighTrack) -> tuple[np.ndarray, np.ndarray]:
    """Mean and variance (deg, deg²) from the W-th frame on, as the AEPM last-frame protocol."""
    with torch.no_grad():
        mean, logvar = model(torch.from_numpy(feature_windows(track.features, model.config.n_frames).copy()))
    return mean.numpy(), np.exp(logvar.numpy())


def thigh_training_files(settings: ThighTrainSettings) -> tuple[list[DatasetFile], list[DatasetFile]]:
    """The files the estimator trains on and those that choose its step: a left-out person fold's
    people are in neither, as for AEPM's fold models."""
    train = split_files(
        settings.data_root, "train", settings.datasets,
        hold_out=settings.hold_out_calibration, hold_out_fold=settings.hold_out_fold,
        leave_out_fold=settings.leave_out_fold,
    )  # fmt: skip
    fold = settings.leave_out_fold
    return train, split_files(settings.data_root, "validation", settings.datasets, leave_out_fold=fold)


def train_thigh(settings: ThighTrainSettings) -> dict:
    """Fit on the train split, keep the step with the best validation RMSE; writes
    ``thigh.pt`` and ``thigh.json`` (settings and figures) to the run folder."""
    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    config = ThighConfig()
    started = time.perf_counter()
    train_files, validation_files = thigh_training_files(settings)
    train = [thigh_track(f) for f in train_files]
    validation = [thigh_track(f) for f in validation_files]
    windows, knees = _windows(train, config.n_frames)
    val_windows, val_knees = (torch.from_numpy(a) for a in _windows(validation, config.n_frames))
    model = ThighRegressor(config)
    flat = windows.reshape(-1, config.n_features)
    model.feature_mean.copy_(torch.from_numpy(flat.mean(axis=0)))
    model.feature_std.copy_(torch.from_numpy(np.maximum(flat.std(axis=0), 1e-3)))
    model.knee_mean_deg.fill_(float(knees.mean()))
    model.knee_std_deg.fill_(float(knees.std()))
    optimizer = torch.optim.AdamW(model.parameters(), lr=settings.lr, weight_decay=1e-4)
    offset_rad = np.radians(settings.angle_offset_deg)
    best = {"rmse_deg": np.inf}
    run_dir = Path(settings.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    for step in range(settings.steps):
        for group in optimizer.param_groups:
            group["lr"] = settings.lr * 0.5 * (1 + np.cos(np.pi * step / settings.steps))
        chosen = rng.integers(0, len(windows), settings.batch_size)
        batch = windows[chosen].copy()
        offsets = rng.normal(0.0, offset_rad, (settings.batch_size, 1, 2)).astype(np.float32)
        batch[:, :, [0, 2]] += offsets  # sagittal and frontal angle; the rate is unchanged
        mean, logvar = model(torch.from_numpy(batch))
        target = torch.from_numpy(knees[chosen])
        loss = 0.5 * (logvar + (mean - target) ** 2 / logvar.exp()).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if (step + 1) % settings.validate_every == 0 or step + 1 == settings.steps:
            with torch.no_grad():
                val_mean, _ = model(val_windows)
            rmse = float(torch.sqrt(torch.mean((val_mean - val_knees) ** 2)))
            print(f"step {step + 1}: loss {loss.item():.3f}, validation RMSE {rmse:.2f} deg", flush=True)
            if rmse < best["rmse_deg"]:
                best = {"rmse_deg": rmse, "step": step + 1}
                torch.save({"config": config.as_dict(), "model": model.state_dict()}, run_dir / "thigh.pt")
    # where the data lay on this machine is no setting of the run (and no path to keep in a card)
    recorded = {k: v for k, v in asdict(settings).items() if k != "data_root"}
    summary = {"settings": recorded, "best_validation": best, "wall_s": time.perf_counter() - started}
    (run_dir / "thigh.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def load_thigh(path: str | Path) -> ThighRegressor:
    """An eval-mode thigh estimator; ValueError (one line) for anything but such a weights file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such weights file")
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")  # tensors and plain data only
        model = ThighRegressor(ThighConfig(**saved["config"]))
        model.load_state_dict(saved["model"])
    except (RuntimeError, KeyError, TypeError, ValueError, pickle.UnpicklingError) as error:
        raise ValueError(f"{path}: not a thigh-estimator weights file ({str(error).splitlines()[0][:120]})") from None
    return model.eval()
