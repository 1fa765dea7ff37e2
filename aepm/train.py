"""Two-stage AEPM training with checkpoints, exact resume, early stopping and a metrics log.

Stage one fits all N reparameterised samples to the truth (MSE over all samples); stage two
fits only the best of the N per window (best-of-N), which lets the samples spread and the
variance mean something. Both losses cover every token ("loss on all joints"), computed in the
model's normalised units; the masked knee and the last frame of the window (the one the
last-frame protocol scores) weigh more, since the visible tokens are copied almost for free.
"""

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from aepm.flexion_balance import FlexionBalance
from aepm.mirror import mirror_windows
from aepm.model import AEPM, AEPMConfig
from aepm.person_balance import person_of_source, person_shares, window_probabilities
from aepm.perturbation import TokenPerturbation
from aepm.splits import split_files
from aepm.windows import (
    TokenTrack,
    WindowSampler,
    flexion_from_knee_token,
    knee_index,
    n_tokens,
    token_statistics,
    track_from_file,
)
from imu_pose.datasets import DATASETS, describe

# The paper preset reads Human3.6M only. ALL_DATASETS are the folders the shipped models were
# trained on, and what an empty ``datasets`` setting means, so that runs, model cards and variance
# fits made before the new folders (cmu_amc, hdm05, bandai2) resume and read as they did; the
# command line's ``--datasets`` default for the sensor presets is every folder (DATASETS).
PRESET_DATASETS = {"paper": ("h36m",)}
ALL_DATASETS = ("h36m", "cmu_expmap", "cmu_bvh", "bandai1")
# What the command line trains on without --datasets: every folder but hdm05, whose AMC files carry
# knee values of 20-35 deg at standing and past 180 in deep squats (the files' own values, not the
# reader's: docs/data.md, tests/test_amc_reader.py); --datasets all takes it too.
DEFAULT_DATASETS = tuple(d for d in DATASETS if d != "hdm05")


def parse_datasets(text: str) -> tuple[str, ...]:
    """``--datasets``: "all" (every folder of the shared data), "shipped" (ALL_DATASETS) or
    comma-separated folder names; ValueError naming the unknown ones."""
    if text == "all":
        return DATASETS
    if text == "shipped":
        return ALL_DATASETS
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    unknown = [name for name in names if name not in DATASETS]
    if unknown or not names:
        raise ValueError(
            f"unknown dataset(s) {', '.join(unknown) or text!r}; choose from all, shipped, {', '.join(DATASETS)}"
        )
    return names


@dataclass(frozen=True)
class TrainSettings:
    preset: str = "paper"
    data_root: str = "../shared/data"
    run_dir: str = "runs/paper"
    seed: int = 0
    batch_size: int = 128
    lr: float = 1e-3
    warmup_epochs: int = 1
    grad_clip: float = 1.0  # gradient-norm clip: pre-norm transformers spike without it
    weight_decay: float = 0.01
    max_epochs: int = 24
    windows_per_epoch: int = 32768
    stage_two_epoch: int = 12  # first epoch of best-of-N
    # epochs without a better validation RMSE before stopping; once stage two has begun, only its
    # epochs count as best (best.pt is always a best-of-N model), and stage two always runs
    patience: int = 8
    knee_weight: float = 8.0
    last_frame_weight: float = 4.0
    n_heads: int = 2
    # Width of every token's features (AEPMConfig.embed_dim): the paper's 32; wider costs training
    # time per step (48: about 1.6x on one thread) and weights (about 0.8 MB a model against 0.4).
    embed_dim: int = 32
    causal: bool = True
    drop_path: float = 0.0  # the paper's 0.2 slows learning in a run this short
    threads: int = 2
    max_minutes: float = 0.0  # stop cleanly (resumable) after this wall time; 0: no limit
    # The training budget (docs/training.md): stop for good at the end of the epoch after
    # which the next, guessed at the last one's length, would pass this much training wall time
    # (``wall_s``, summed over sessions); ``best.pt`` stays as it stands. 0: no budget.
    budget_minutes: float = 0.0
    validation_windows: int = 8192
    perturb_inputs: bool = False  # IMU-like errors on the inputs (aepm/perturbation.py); the targets stay clean
    # Each window's error is the profile's times a factor drawn from [0, perturb_scale]
    # (TokenPerturbation.max_scale): 2 covers clean angles and sensors twice as bad as `mems`.
    perturb_scale: float = 2.0
    mirror_probability: float = 0.0  # share of windows mirrored left for right (aepm/mirror.py)
    hold_out_calibration: bool = False  # leave the calibration split's subjects out of training
    hold_out_fold: bool = False  # a fold model: the calibration and the fold split's subjects out
    # -1: none; K: person fold K's people never train (aepm/splits.toml person_folds), for choosing
    # recipes on people the model never saw (aepm/fold_score.py)
    leave_out_fold: int = -1
    # Frames of a window (its context): 25 is the paper's 0.5 s at 50 Hz. A span model sees exactly
    # one window: depth·(temporal_span - 1) + 1 frames (span 15: 57 frames, 1.1 s, a gait cycle).
    window_frames: int = 25
    # A point model (AEPMConfig.point_estimate): μ trained for accuracy, σ² by likelihood
    # (point_loss), instead of the two sample stages.
    point_estimate: bool = False
    # Validation RMSE swings by 2-3 deg from epoch to epoch at lr 1e-3: an exponential moving average
    # of the weights (decay per step; 0: none) is what is validated, kept and shipped.
    ema_decay: float = 0.0
    datasets: tuple[str, ...] = field(default_factory=tuple)  # default: PRESET_DATASETS
    temporal_span: int = 0  # AEPMConfig.temporal_span: 0 is the paper's window attention
    # 0: train on windows. L (a span model only): on sequences of L frames, every frame from the
    # 25th on the last frame of its own window, so one pass trains L - 24 windows of the protocol;
    # ``batch_size`` then counts sequences and ``windows_per_epoch`` those windows.
    sequence_frames: int = 0
    # A sequence's first 24 frames see less than a window, as a window's first frames do; their
    # weight against ``last_frame_weight`` for each frame that sees a whole window.
    early_frame_weight: float = 1.0
    # 0: every frame's error weighs alike. p > 0: each frame's error weighs (smoothed density of its
    # true flexion over the training frames) ** -p, the mean frame one (aepm/flexion_balance.py).
    flexion_balance: float = 0.0
    # 0: every window alike. p > 0: a window is drawn with probability ∝ (its person's windows) ** -p,
    # so that one person with much data does not fill the epochs (aepm/person_balance.py).
    person_balance: float = 0.0

    def model_config(self) -> AEPMConfig:
        return AEPMConfig(
            n_frames=self.window_frames, n_tokens=n_tokens(self.preset), knee_index=knee_index(self.preset),
            embed_dim=self.embed_dim, n_heads=self.n_heads, causal=self.causal, point_estimate=self.point_estimate,
            drop_path=self.drop_path, temporal_span=self.temporal_span,
        )  # fmt: skip


def load_tracks(settings: TrainSettings, split: str) -> list[TokenTrack]:
    datasets = settings.datasets or PRESET_DATASETS.get(settings.preset, ALL_DATASETS)
    files = split_files(
        settings.data_root, split, tuple(datasets),
        hold_out=settings.hold_out_calibration, hold_out_fold=settings.hold_out_fold,
        leave_out_fold=None if settings.leave_out_fold < 0 else settings.leave_out_fold,
    )  # fmt: skip
    if not files:
        raise ValueError(f"no {split} files for {settings.preset} under {settings.data_root}")
    return [track_from_file(f, settings.preset) for f in files]


def _window_draw(sampler: WindowSampler, power: float) -> np.ndarray:
    """(windows,) each training window's probability of a draw under the person balance; the
    people's shares go to the log, as the run's record of whom it learnt from."""
    people = [person_of_source(source) for source in sampler.sources]
    probabilities = window_probabilities(people, sampler.windows_per_source, power)
    shares = person_shares(people, sampler.windows_per_source, probabilities)
    print("person balance: " + ", ".join(f"{p} {100 * s:.1f} %" for p, s in shares.items()), file=sys.stderr)
    return probabilities


def _dataset_of(source: str) -> str:
    file = describe(source)
    return file.dataset if file else "other"


def loss_weights(config: AEPMConfig, settings: TrainSettings) -> torch.Tensor:
    """(F, T, 1) weights summing to one, the knee token emphasised, and the frames that see a whole
    window: a window's last, or a sequence's frames from the 25th on."""
    token = torch.ones(config.n_tokens)
    token[config.knee_index] = settings.knee_weight
    if settings.sequence_frames:
        whole = torch.arange(settings.sequence_frames) >= config.n_frames - 1
        frame = torch.where(whole, settings.last_frame_weight, settings.early_frame_weight)
    else:
        frame = torch.ones(config.n_frames)
        frame[-1] = settings.last_frame_weight
    weights = frame[:, None, None] * token[None, :, None]
    return weights / weights.sum() / config.in_channels


def _normalised_target(model: AEPM, windows: torch.Tensor) -> torch.Tensor:
    """(B, F, T, C) raw windows -> the truth in the model's normalised units, the knee unmasked."""
    knee = model.config.knee_index
    target = model.normalise(windows.clone())
    target[..., knee, :] = (windows[..., knee, :] - model.input_mean[knee]) / model.input_std[knee]
    return target


def window_loss(
    model: AEPM,
    windows: torch.Tensor,
    weights: torch.Tensor,
    best_of_n: bool,
    inputs: torch.Tensor | None = None,
    per_frame: bool = False,
    balance: torch.Tensor | None = None,
) -> torch.Tensor:
    """Stage one or two loss of a batch of raw windows (B, F, T, C), read from ``inputs`` (the
    windows perturbed) where given. ``per_frame``: each frame is a window's last (a span model's
    sequence), and best-of-N picks the best sample per frame, not per window. ``balance`` (B, F):
    each frame's weight by its true flexion (aepm/flexion_balance.py)."""
    if model.config.point_estimate:
        return point_loss(model, windows, weights, inputs, balance)
    target = _normalised_target(model, windows)
    estimates = model.estimates(model.normalise(windows if inputs is None else inputs))  # (B, N, F, T, C)
    errors = ((estimates - target[:, None]) ** 2 * weights).sum(dim=(3, 4))  # (B, N, F)
    if balance is not None:
        errors = errors * balance[:, None, :]
    if not per_frame:
        errors = errors.sum(dim=2, keepdim=True)  # (B, N, 1): the window is one estimate
    if best_of_n:
        return errors.min(dim=1).values.sum(dim=1).mean()
    return errors.sum(dim=2).mean()


# The likelihood term's weight against the squared error: it trains the variance, and through the
# shared encoder should not pull the mean.
POINT_NLL_WEIGHT = 0.1


def point_loss(
    model: AEPM,
    windows: torch.Tensor,
    weights: torch.Tensor,
    inputs: torch.Tensor | None = None,
    balance: torch.Tensor | None = None,
) -> torch.Tensor:
    """A point model's loss: the weighted squared error of μ over every token (the published
    estimate is μ) plus the Gaussian negative log-likelihood of the knee's error under σ², the
    error held fixed, so that σ learns the error's size without moving μ. ``balance`` (B, F)
    weighs the squared error only: σ still learns the error of every frame as it comes."""
    target = _normalised_target(model, windows)
    mean, logvar, _ = model(model.normalise(windows if inputs is None else inputs))  # (B, F, T, C), (B, F, T, 1)
    squared = (mean - target) ** 2
    weighted = squared * weights if balance is None else squared * weights * balance[:, :, None, None]
    accuracy = weighted.sum(dim=(1, 2, 3)).mean()
    knee = model.config.knee_index
    frame_weights = weights[:, knee, 0] / weights[:, knee, 0].sum()  # (F,)
    knee_logvar = logvar[..., knee, 0]  # (B, F), one variance for the token's C channels
    knee_squared = squared[..., knee, :].detach().sum(dim=-1)  # (B, F)
    nll = 0.5 * (squared.shape[-1] * knee_logvar + knee_squared * torch.exp(-knee_logvar))
    return accuracy + POINT_NLL_WEIGHT * (nll * frame_weights).sum(dim=1).mean()


@torch.no_grad()
def validation_errors_deg(model: AEPM, sampler: WindowSampler, starts: np.ndarray, preset: str) -> np.ndarray:
    """(W,) right-knee flexion error of the mean estimate on each window's last frame. A causal
    model's last frame comes from the streaming path (``last_frame_estimates``, the same estimate
    at less than half the cost: validation was about 30 % of a shipped run's wall time)."""
    model.eval()
    errors = []
    for i in range(0, len(starts), 512):
        windows = torch.from_numpy(sampler.gather(starts[i : i + 512]))
        normalised = model.normalise(windows)
        # (B, N, F or 1, T, C): every frame's samples, or the last frame's alone
        samples = model.last_frame_estimates(normalised) if model.config.causal else model.estimates(normalised)
        estimates = model.denormalise(samples)
        knee = estimates[:, :, -1, model.config.knee_index].mean(dim=1).numpy()  # (B, 3)
        truth = windows[:, -1, model.config.knee_index].numpy()
        errors.append(flexion_from_knee_token(knee, preset) - flexion_from_knee_token(truth, preset))
    model.train()
    return np.concatenate(errors)


def rmse_by_dataset_deg(errors_deg: np.ndarray, datasets: list[str]) -> dict[str, float]:
    """The RMSE of each dataset's windows. The validation figure pools windows, so the folder with
    the most frames (Bandai dataset-2's held-out actor) sets most of it; this says how the others
    fare, for a choice of the epoch on them (docs/results/levers.md)."""
    labels = np.array(datasets)
    return {d: float(np.sqrt(np.mean(errors_deg[labels == d] ** 2))) for d in sorted(set(datasets))}


class _Progress:
    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.started, self.shown = total, label, time.perf_counter(), 0.0
        self.live = sys.stderr.isatty()

    def update(self, done: int, loss: float) -> None:
        now = time.perf_counter()
        if done < self.total and now - self.shown < (0.5 if self.live else 30.0):
            return
        self.shown = now
        rate = done / max(now - self.started, 1e-9)
        bar = "#" * int(20 * done / self.total)
        line = f"{self.label} [{bar:<20}] {done}/{self.total} loss {loss:.4f} {rate:.0f} win/s"
        print(("\r" + line) if self.live else line, end="" if self.live else "\n", file=sys.stderr, flush=True)
        if self.live and done >= self.total:
            print(file=sys.stderr)


def _save_atomic(state: dict, path: Path) -> None:
    temporary = path.with_suffix(".tmp")
    torch.save(state, temporary)
    os.replace(temporary, path)


def train(settings: TrainSettings, epochs_this_session: int | None = None) -> dict:
    """Train (or resume) in ``settings.run_dir``; returns the final metrics.

    ``epochs_this_session`` stops after that many epochs, as an interruption would (resumable).
    """
    torch.set_num_threads(settings.threads)
    run_dir = Path(settings.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_path = run_dir / "checkpoint.pt"
    started = time.perf_counter()

    config = settings.model_config()
    if settings.sequence_frames and (not config.temporal_span or settings.sequence_frames < config.n_frames):
        raise ValueError("training on sequences needs a span model and sequences at least a window long")
    train_tracks = load_tracks(settings, "train")
    validation_tracks = load_tracks(settings, "validation")
    windows_per_sample = settings.sequence_frames - config.n_frames + 1 if settings.sequence_frames else 1
    sampler = WindowSampler(train_tracks, settings.sequence_frames or config.n_frames)
    validation = WindowSampler(validation_tracks, config.n_frames)
    validation_starts = validation.epoch(settings.seed + 10_000, settings.validation_windows, len(validation))[0]
    dataset_of = {source: _dataset_of(source) for source in validation.sources}  # each recording once
    validation_datasets = [dataset_of[source] for source in validation.sources_of(validation_starts)]

    torch.manual_seed(settings.seed)
    model = AEPM(config)
    mean, std = token_statistics(train_tracks)
    model.input_mean.copy_(torch.from_numpy(mean))
    model.input_std.copy_(torch.from_numpy(std))
    optimizer = torch.optim.AdamW(model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    averaged = (
        AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(settings.ema_decay), use_buffers=True)
        if settings.ema_decay else None
    )  # fmt: skip
    weights = loss_weights(config, settings)
    balance = (
        FlexionBalance.fit(np.concatenate([t.knee_flexion_deg for t in train_tracks]), settings.flexion_balance)
        if settings.flexion_balance else None
    )  # fmt: skip
    perturbation = TokenPerturbation(max_scale=settings.perturb_scale)
    draw = _window_draw(sampler, settings.person_balance) if settings.person_balance else None
    state = {"epoch": 0, "best_rmse_deg": math.inf, "best_epoch": -1, "wall_s": 0.0}
    if checkpoint_path.exists():
        saved = torch.load(checkpoint_path, weights_only=True)
        if _with_defaults(saved["settings"]) != _comparable(settings):
            before, now = _with_defaults(saved["settings"]), _comparable(settings)
            changed = ", ".join(sorted(k for k in now if before.get(k) != now[k]))
            raise ValueError(
                f"{checkpoint_path} was made with other settings ({changed}); use another --run-dir or --fresh"
                + ("; runs made before the new folders read --datasets shipped" if "datasets" in changed else "")
            )
        model.load_state_dict(saved["model"])
        optimizer.load_state_dict(saved["optimizer"])
        if averaged is not None:
            averaged.load_state_dict(saved["averaged"])
        torch.set_rng_state(saved["torch_rng"])
        state = saved["state"]
        print(f"resuming {run_dir} at epoch {state['epoch']}", file=sys.stderr)

    # the budget is a stopping rule, not a setting a resume compares: the state (checkpoint and
    # summary) keeps the one this session ran under, for the run's card
    state["budget_minutes"] = settings.budget_minutes
    metrics_path = run_dir / "metrics.jsonl"
    session_start, first_epoch = time.perf_counter(), state["epoch"]
    while state["epoch"] < settings.max_epochs:
        epoch = state["epoch"]
        if epochs_this_session is not None and epoch - first_epoch >= epochs_this_session:
            break
        # no early stop before a best-of-N epoch is kept (while one is to come): see below
        stage_two_ahead = state["best_epoch"] < settings.stage_two_epoch < settings.max_epochs
        if epoch - state["best_epoch"] > settings.patience and state["best_epoch"] >= 0 and not stage_two_ahead:
            break
        if settings.budget_minutes and state["wall_s"] + state.get("last_epoch_s", 0.0) > 60 * settings.budget_minutes:
            print(f"stopping for good: the next epoch would pass the {settings.budget_minutes:g} min budget",
                  file=sys.stderr)  # fmt: skip
            state["stopped_by_budget"] = True
            break
        if settings.max_minutes and (time.perf_counter() - session_start) / 60 > settings.max_minutes:
            print(f"stopping after {settings.max_minutes} min; run again to resume", file=sys.stderr)
            break
        best_of_n = epoch >= settings.stage_two_epoch
        lr = settings.lr * 0.5 * (1 + math.cos(math.pi * epoch / settings.max_epochs))
        n_samples = -(-settings.windows_per_epoch // windows_per_sample)  # windows or sequences
        batches = sampler.epoch(settings.seed * 1_000_003 + epoch, n_samples, settings.batch_size, draw)
        stage_label = f"epoch {epoch} stage {2 if best_of_n else 1}"
        progress = _Progress(sum(len(b) for b in batches) * windows_per_sample, stage_label)
        epoch_start, done, losses = time.perf_counter(), 0, []
        augmentation_rng = np.random.default_rng(settings.seed * 1_000_003 + epoch + 500_000)
        model.train()
        for step, starts in enumerate(batches):
            warmup = min(1.0, (epoch + step / len(batches)) / settings.warmup_epochs) if settings.warmup_epochs else 1.0
            for group in optimizer.param_groups:
                group["lr"] = lr * warmup
            windows = sampler.gather(starts)
            if settings.mirror_probability:
                flip = augmentation_rng.random(len(windows)) < settings.mirror_probability
                windows[flip] = mirror_windows(windows[flip], settings.preset)
            inputs = (
                torch.from_numpy(perturbation.apply(windows, config.knee_index, augmentation_rng))
                if settings.perturb_inputs else None
            )  # fmt: skip
            per_frame = bool(settings.sequence_frames)
            # read from the (possibly mirrored) windows' own knee: a mirrored window's truth is the left knee
            frame_balance = None
            if balance is not None:
                flexion_deg = flexion_from_knee_token(windows[:, :, config.knee_index], settings.preset)  # (B, F)
                frame_balance = torch.from_numpy(balance(flexion_deg))
            loss = window_loss(model, torch.from_numpy(windows), weights, best_of_n, inputs, per_frame, frame_balance)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if settings.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), settings.grad_clip)
            optimizer.step()
            if averaged is not None:
                averaged.update_parameters(model)
            losses.append(loss.item())
            done += len(starts) * windows_per_sample
            progress.update(done, float(np.mean(losses[-50:])))
        train_s = time.perf_counter() - epoch_start
        kept = model if averaged is None else averaged.module  # the weights validated and shipped
        errors_deg = validation_errors_deg(kept, validation, validation_starts, settings.preset)
        rmse = float(np.sqrt(np.mean(errors_deg**2)))
        # What ships must be a best-of-N model, whose samples spread (stage one's collapse onto
        # the mean: no variance); from stage two on, a stage-one best no longer counts.
        stage_one_best = best_of_n and state["best_epoch"] < settings.stage_two_epoch
        if rmse < state["best_rmse_deg"] or stage_one_best:
            state["best_rmse_deg"], state["best_epoch"] = rmse, epoch
            _save_atomic({"config": config.as_dict(), "model": kept.state_dict()}, run_dir / "best.pt")
        state["epoch"] = epoch + 1
        state["last_epoch_s"] = time.perf_counter() - epoch_start
        state["wall_s"] += state["last_epoch_s"]
        record = {
            "epoch": epoch, "stage": 2 if best_of_n else 1, "lr": lr, "train_loss": float(np.mean(losses)),
            "validation_rmse_deg": rmse, "best_rmse_deg": state["best_rmse_deg"],
            "validation_rmse_by_dataset_deg": rmse_by_dataset_deg(errors_deg, validation_datasets),
            "windows_per_s": done / train_s, "wall_s": state["wall_s"],
        }  # fmt: skip
        with metrics_path.open("a") as log:
            log.write(json.dumps(record) + "\n")
        print(
            f"epoch {epoch}: loss {record['train_loss']:.4f}, validation RMSE {rmse:.2f} deg "
            f"(best {state['best_rmse_deg']:.2f} at {state['best_epoch']}), {record['windows_per_s']:.0f} win/s",
            file=sys.stderr,
        )
        _save_atomic(
            {
                "settings": _comparable(settings), "model": model.state_dict(),
                "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(), "state": state,
                **({} if averaged is None else {"averaged": averaged.state_dict()}),
            },
            checkpoint_path,
        )  # fmt: skip
    # The settings too: a finished run keeps its summary in place of the checkpoint, and its card
    # (scripts/ship_weights.py) reads how it was made from here.
    summary = {**state, "run_dir": str(run_dir), "this_session_s": time.perf_counter() - started,
               "settings": _comparable(settings)}  # fmt: skip
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _with_defaults(saved: dict) -> dict:
    """A checkpoint's settings, with those added since it was made at their defaults (which
    reproduce what the code did before them)."""
    return _effective_datasets({**_resumable(TrainSettings()), **saved, "run_dir": ""})


def _comparable(settings: TrainSettings) -> dict:
    """The settings that must not change across a resume (the time limits and the folders may)."""
    return _effective_datasets(_resumable(settings))


def _resumable(settings: TrainSettings) -> dict:
    return asdict(replace(settings, max_minutes=0.0, budget_minutes=0.0, data_root="", run_dir="", threads=0))


def _effective_datasets(settings: dict) -> dict:
    """The folders a run reads, named: an empty setting (every run made before ``datasets``
    existed) and ``--datasets shipped`` are the same folders, and resume alike."""
    datasets = settings.get("datasets") or PRESET_DATASETS.get(settings["preset"], ALL_DATASETS)
    return {**settings, "datasets": list(datasets)}
