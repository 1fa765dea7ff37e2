"""AEPM: the fast model against the plain reference, the losses, exact resume, evaluation."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from aepm.ensemble import AEPMEnsemble, save_ensemble
from aepm.evaluate import TrackEstimate, estimate_track, from_frame, score
from aepm.model import AEPM, AEPMConfig, reparameterise
from aepm.next_frame import NextFrameStep
from aepm.reference import reference_forward
from aepm.serving import EnsembleEstimator, WindowEstimator, serving_estimator
from aepm.train import (
    ALL_DATASETS,
    TrainSettings,
    _comparable,
    _with_defaults,
    loss_weights,
    train,
    validation_errors_deg,
    window_loss,
)
from aepm.weights import load_model
from aepm.windows import TokenTrack, WindowSampler


@pytest.mark.parametrize(("causal", "span", "n_frames"), [(False, 0, 25), (True, 0, 25), (True, 7, 25), (True, 7, 40)])
@pytest.mark.parametrize("n_heads", [8, 2])
def test_fast_model_equals_reference(causal, span, n_frames, n_heads):
    torch.manual_seed(1)
    model = AEPM(AEPMConfig(n_heads=n_heads, causal=causal, temporal_span=span)).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
    windows = torch.randn(3, n_frames, 16, 3)  # a span model reads a sequence of any length
    mean, logvar, samples = model(windows)
    for i in range(3):
        ref_mean, ref_logvar, ref_samples = reference_forward(model, windows[i])
        torch.testing.assert_close(mean[i], ref_mean, atol=1e-5, rtol=0)
        torch.testing.assert_close(logvar[i], ref_logvar, atol=1e-5, rtol=0)
        torch.testing.assert_close(samples[i], ref_samples, atol=1e-5, rtol=0)


def _random_causal_model(seed: int, fused: bool, span: int = 0) -> AEPM:
    """Weights far from their initial values, so that no part of the network is close to neutral."""
    torch.manual_seed(seed)
    model = AEPM(AEPMConfig(causal=True, n_heads=2, fused_attention=fused, temporal_span=span)).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
    return model


@pytest.mark.parametrize("span", [0, 7])
@pytest.mark.parametrize("fused", [True, False])
def test_last_frame_path_equals_the_whole_window(fused, span):
    """The streaming path computes the last frame alone; it must give the same samples."""
    model = _random_causal_model(3, fused, span)
    with torch.no_grad():
        windows = torch.randn(4, 25, 16, 3)
        whole = model.estimates(windows)[:, :, -1:]
        torch.testing.assert_close(model.last_frame_estimates(windows), whole, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="causal"):
        AEPM(AEPMConfig(causal=False)).last_frame_estimates(windows)


@pytest.mark.parametrize("span", [0, 7])
@pytest.mark.parametrize("fused", [True, False])
def test_a_prefix_then_its_last_frame_equal_the_whole_window(fused, span):
    """A stream computes a window's first frames before its last one comes, then finishes it from
    that frame alone: the same samples as the whole window's."""
    model = _random_causal_model(5, fused, span)
    with torch.no_grad():
        windows = torch.randn(3, 25, 16, 3)
        cache = model.encode_prefix(windows[:, :-1])
        assert len(cache) == 2 * model.config.depth and cache[0].shape == (3 * 16, 2, 24, 16)
        split = model.next_frame_estimates(windows[:, -1], cache)
        torch.testing.assert_close(split, model.last_frame_estimates(windows), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="causal"):
        AEPM(AEPMConfig(causal=False)).next_frame_estimates(windows[:, -1], cache)


@pytest.mark.parametrize(
    ("span", "n_heads", "kept", "point", "width"),
    [(0, 2, 24, False, 32), (7, 2, 6, False, 32), (7, 8, 6, False, 32), (7, 2, 24, False, 32), (7, 2, 6, True, 32),
     (7, 2, 6, True, 48)],
)  # fmt: skip
def test_the_compiled_next_frame_step_equals_the_models(span, n_heads, kept, point, width):
    """``aepm.next_frame``, the service's step per frame, from raw tokens and the prefix's cache
    (of ``kept`` frames: a span model's may reach past its span): the samples of
    ``next_frame_estimates`` and the keys and values it appends, to 1e-5; a point model's samples
    centred on its mean as well (``point``); a wider model's too (``width``)."""
    torch.manual_seed(6)
    model = AEPM(
        AEPMConfig(causal=True, n_heads=n_heads, temporal_span=span, point_estimate=point, embed_dim=width)
    ).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
        model.input_mean.normal_()  # buffers: the normalisation is the step's too
        model.input_std.uniform_(0.5, 2.0)
        raw = torch.randn(3, 25, 16, 3)
        x = model.normalise(raw)
        cache = [c[:, :, -kept:] for c in model.encode_prefix(x[:, :-1])]
        extended = model.encode_next_frame(x[:, -1], cache)[1]
        expected = model.denormalise(model.next_frame_estimates(x[:, -1], cache))[:, :, 0, 2]  # (B, N, C)
    keys, values = (np.stack([c.numpy() for c in cache[first::2]]) for first in (0, 1))  # (L, B·T, H, n, D/H)
    samples, new_keys, new_values = NextFrameStep(model)(raw[:, -1].numpy(), keys, values)
    np.testing.assert_allclose(samples, expected.numpy(), atol=1e-5, rtol=0)
    np.testing.assert_allclose(new_keys, np.stack([e[:, :, -1].numpy() for e in extended[0::2]]), atol=1e-5, rtol=0)
    np.testing.assert_allclose(new_values, np.stack([e[:, :, -1].numpy() for e in extended[1::2]]), atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="causal"):
        NextFrameStep(AEPM(AEPMConfig()))


def test_a_span_model_gives_every_window_of_a_sequence_in_one_pass():
    """Depth·(span-1)+1 = 25: each frame of a sequence is estimated from its own 25-frame window,
    exactly as that window alone gives its last frame, and from nothing earlier."""
    model = _random_causal_model(6, True, 7)
    assert model.config.receptive_frames == 25
    with torch.no_grad():
        sequence = torch.randn(1, 60, 16, 3)
        along = model.estimates(sequence)  # (1, N, 60, T, C)
        windows = sequence[0].unfold(0, 25, 1).permute(0, 3, 1, 2)  # (36, 25, T, C): frames 24..59 last
        alone = model.last_frame_estimates(windows)[:, :, 0]  # (36, N, T, C)
        torch.testing.assert_close(along[0, :, 24:].transpose(0, 1), alone, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="sees past the window"):
        AEPMConfig(causal=True, temporal_span=8)
    with pytest.raises(ValueError, match="causal"):
        AEPMConfig(causal=False, temporal_span=7)


@pytest.mark.parametrize("best_of_n", [False, True])
def test_a_sequence_trains_as_its_windows_last_frames(best_of_n):
    """The loss of a 30-frame sequence is the mean loss of its 6 windows' last frames."""
    settings = TrainSettings(temporal_span=7, sequence_frames=30, early_frame_weight=0.0)
    model = _random_causal_model(8, True, 7)
    sequence = torch.randn(1, 30, 16, 3)
    along = window_loss(model, sequence, loss_weights(model.config, settings), best_of_n, per_frame=True)
    last_frame_only = torch.zeros(25, 16, 1)
    last_frame_only[-1] = loss_weights(model.config, settings)[-1] * 6  # one window's weights sum to one
    windows = sequence[0].unfold(0, 25, 1).permute(0, 3, 1, 2)  # (6, 25, T, C)
    alone = window_loss(model, windows, last_frame_only, best_of_n)
    torch.testing.assert_close(along, alone, atol=1e-6, rtol=1e-5)


def test_a_span_model_streams_one_frame_at_a_time():
    """The first window from its prefix, then each frame from the last one's cache: the samples of
    the window that ends at each frame."""
    model = _random_causal_model(10, True, 7)
    with torch.no_grad():
        sequence = torch.randn(2, 40, 16, 3)
        cache = [c[:, :, -6:] for c in model.encode_prefix(sequence[:, :24])]
        for frame in range(24, 40):
            samples, cache = model.stream_estimates(sequence[:, frame], cache)
            assert all(c.shape == (2 * 16, 2, 6, 16) for c in cache)
            window = model.last_frame_estimates(sequence[:, frame - 24 : frame + 1])
            torch.testing.assert_close(samples, window, atol=1e-5, rtol=0)
    with pytest.raises(ValueError, match="span"):
        _random_causal_model(10, True).stream_estimates(sequence[:, 24], cache)


def test_causal_estimates_ignore_later_frames():
    torch.manual_seed(2)
    model = AEPM(AEPMConfig(causal=True, n_heads=2)).eval()
    windows = torch.randn(2, 25, 16, 3)
    changed = windows.clone()
    changed[:, 20:] += 1.0
    with torch.no_grad():
        torch.manual_seed(0)
        before = model.estimates(windows)
        after = model.estimates(changed)
    torch.testing.assert_close(before[:, :, :20], after[:, :, :20])
    assert not torch.allclose(before[:, :, 20:], after[:, :, 20:])


def test_reparameterised_samples_have_the_predicted_spread():
    mean = torch.zeros(4, 25, 16, 3)
    logvar = torch.full((4, 25, 16, 1), np.log(0.25))  # σ = 0.5
    samples = torch.randn(4, 10, 25, 16, 3) * 7.0
    estimates = reparameterise(mean, logvar, samples)
    spread = estimates.std(dim=1).mean(dim=(1, 2, 3))
    torch.testing.assert_close(spread, torch.full((4,), 0.5), atol=1e-5, rtol=0)


def test_a_point_models_samples_average_to_its_mean_with_its_spread():
    mean = torch.randn(4, 25, 16, 3)
    logvar = torch.full((4, 25, 16, 1), np.log(0.25))  # σ = 0.5
    samples = torch.randn(4, 10, 25, 16, 3) * 7.0 + 3.0  # off-centre raw samples
    estimates = reparameterise(mean, logvar, samples, per_frame=True, centred=True)
    torch.testing.assert_close(estimates.mean(dim=1), mean, atol=1e-5, rtol=0)
    torch.testing.assert_close(estimates.std(dim=1), torch.full((4, 25, 16, 3), 0.5), atol=1e-5, rtol=0)
    assert not torch.allclose(reparameterise(mean, logvar, samples, per_frame=True).mean(dim=1), mean, atol=0.1)


def _synthetic_h36m(root: Path) -> None:
    """Two training subjects' worth of small Human3.6M files: the right knee follows the left."""
    rng = np.random.default_rng(0)
    for subject in ("S1", "S11"):
        folder = root / "h36m" / subject
        folder.mkdir(parents=True)
        for take in (1, 2):
            n = 160
            phase = np.linspace(0, 12 * np.pi, n) + rng.uniform(0, np.pi)
            values = rng.normal(0.0, 0.02, (n, 33, 3))
            values[:, 8, 0] = -0.6 * (1 + np.sin(phase))  # left knee (row 2 + joint 7)
            values[:, 3, 1:] = 0.0
            values[:, 3, 0] = -0.6 * (1 + np.sin(phase + np.pi))  # right knee, half a cycle later
            rows = [",".join(f"{v:.6f}" for v in frame.ravel()) for frame in values]
            (folder / f"walking_{take}.txt").write_text("\n".join(rows) + "\n")


POINT = {"point_estimate": True}


@pytest.mark.parametrize(
    ("ema_decay", "sequences"),
    [
        (0.0, {}),
        (0.9, {}),
        (0.0, {"temporal_span": 7, "sequence_frames": 40, "batch_size": 4}),
        (0.0, {"temporal_span": 8, "window_frames": 29, "sequence_frames": 40, "batch_size": 4} | POINT),
        (0.0, {"temporal_span": 7, "sequence_frames": 40, "batch_size": 4, "flexion_balance": 0.5} | POINT),
        (0.0, {"temporal_span": 7, "sequence_frames": 40, "batch_size": 4, "embed_dim": 48} | POINT),
        (0.0, {"temporal_span": 7, "sequence_frames": 40, "batch_size": 4, "person_balance": 0.5} | POINT),
        (0.0, {"perturb_inputs": True, "perturb_scale": 4.0}),  # the augmentation's draws resume too
    ],
)
def test_training_resumes_exactly_and_learns(tmp_path, ema_decay, sequences):
    _synthetic_h36m(tmp_path / "data")
    common = dict(
        data_root=str(tmp_path / "data"), windows_per_epoch=256, batch_size=64, max_epochs=3,
        stage_two_epoch=2, validation_windows=64, threads=1, ema_decay=ema_decay,
    ) | sequences  # fmt: skip
    straight = train(TrainSettings(run_dir=str(tmp_path / "straight"), **common))
    interrupted = TrainSettings(run_dir=str(tmp_path / "resumed"), **common)
    train(interrupted, epochs_this_session=1)
    resumed = train(interrupted)
    assert straight["epoch"] == resumed["epoch"] == 3
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)["model"]
    for name in a:
        torch.testing.assert_close(a[name], b[name], atol=0, rtol=0)
    log = [json.loads(line) for line in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert len(log) == 3 and log[1]["train_loss"] < log[0]["train_loss"]  # stage one learns
    for epoch in log:  # one folder here: its own RMSE is the pooled one
        assert epoch["validation_rmse_by_dataset_deg"] == {"h36m": pytest.approx(epoch["validation_rmse_deg"])}
    model = load_model(tmp_path / "straight" / "best.pt")
    assert model.config.knee_index == 2 and model.config.causal
    assert straight["best_epoch"] == 2  # the one best-of-N epoch, whatever stage one's validation gave
    assert model.config.temporal_span == sequences.get("temporal_span", 0)
    assert model.config.n_frames == sequences.get("window_frames", 25)
    assert model.config.point_estimate == sequences.get("point_estimate", False)
    assert model.config.embed_dim == sequences.get("embed_dim", 32)
    saved = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)
    assert ("averaged" in saved) == bool(ema_decay)
    if ema_decay:  # the moving average resumes exactly too, and it is what is validated and kept
        straight_average = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)["averaged"]
        for name, value in saved["averaged"].items():
            torch.testing.assert_close(value, straight_average[name], atol=0, rtol=0)
        assert saved["state"]["best_epoch"] == 2  # it learns: the last epoch's average is kept
        kept = torch.load(tmp_path / "resumed" / "best.pt", weights_only=True)["model"]
        torch.testing.assert_close(kept["embed.weight"], saved["averaged"]["module.embed.weight"], atol=0, rtol=0)
        assert not torch.equal(kept["embed.weight"], saved["model"]["embed.weight"])


def test_a_budget_stops_before_the_epoch_that_would_pass_it_and_for_good(tmp_path):
    """The issue's 3 h rule: a run stops at the end of the epoch after which the next, guessed at
    the last one's length, would pass the budget in ``wall_s`` summed over sessions, and stays
    stopped when run again."""
    _synthetic_h36m(tmp_path / "data")
    common = dict(
        data_root=str(tmp_path / "data"), windows_per_epoch=256, batch_size=64, max_epochs=3,
        stage_two_epoch=2, validation_windows=64, threads=1,
    )  # fmt: skip

    def after_one_epoch(name: str) -> Path:
        run_dir = tmp_path / name
        train(TrainSettings(run_dir=str(run_dir), **common), epochs_this_session=1)
        # as if epoch 0 had taken 30 s and the run 100 s so far: the next would end near 130 s
        checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
        checkpoint["state"] |= {"wall_s": 100.0, "last_epoch_s": 30.0}
        torch.save(checkpoint, run_dir / "checkpoint.pt")
        return run_dir

    tight = after_one_epoch("tight")  # 2 min: 100 + 30 s would pass it
    stopped = train(TrainSettings(run_dir=str(tight), budget_minutes=2.0, **common))
    assert stopped["epoch"] == 1 and stopped["stopped_by_budget"] and stopped["budget_minutes"] == 2.0
    again = train(TrainSettings(run_dir=str(tight), budget_minutes=2.0, **common))
    assert again["epoch"] == 1 and len((tight / "metrics.jsonl").read_text().splitlines()) == 1
    roomy = after_one_epoch("roomy")  # 3 min: epochs of this size fit
    finished = train(TrainSettings(run_dir=str(roomy), budget_minutes=3.0, **common))
    assert finished["epoch"] == 3 and "stopped_by_budget" not in finished
    assert 100.0 < finished["wall_s"] < 180.0
    # the checkpoint keeps the budget the run trained under, for its card (scripts/ship_weights.py)
    assert torch.load(roomy / "checkpoint.pt", weights_only=True)["state"]["budget_minutes"] == 3.0


def test_a_span_model_is_evaluated_along_the_track_as_window_by_window():
    model = _random_causal_model(9, True, 7)
    tokens = torch.randn(300, 16, 3) * 0.3  # 276 windows: the last chunk of frames is short
    track = TokenTrack("random", "walking", tokens.numpy(), np.zeros(300))
    along = estimate_track(model, track, "paper")
    with torch.no_grad():
        windows = tokens.unfold(0, 25, 1).permute(0, 3, 1, 2)  # (276, 25, T, C)
        knee = model.denormalise(model.last_frame_estimates(model.normalise(windows)))[:, :, 0, 2]  # (276, N, C)
    mean_deg = -np.degrees(knee.mean(dim=1)[:, 0].numpy())  # the paper preset's flexion
    assert along.mean_deg.shape == (276,)
    np.testing.assert_allclose(along.mean_deg, mean_deg, atol=1e-3)


def test_validation_reads_a_causal_models_last_frame_as_the_whole_windows_estimate():
    model = _random_causal_model(3, True, 7)
    rng = np.random.default_rng(0)
    tracks = [TokenTrack(f"t{i}", "walking", (rng.normal(size=(90, 16, 3)) * 0.3).astype(np.float32), np.zeros(90))
              for i in range(2)]  # fmt: skip
    sampler = WindowSampler(tracks, 25)
    starts = sampler.starts[::7]  # 20 windows over both tracks
    with torch.no_grad():  # first: validation hands the model back in training mode
        windows = torch.from_numpy(sampler.gather(starts))
        knee = model.denormalise(model.estimates(model.normalise(windows)))[:, :, -1, 2].mean(dim=1)  # (W, C)
    errors = validation_errors_deg(model, sampler, starts, "paper")
    assert model.training
    truth = -np.degrees(windows[:, -1, 2, 0].numpy())
    np.testing.assert_allclose(errors, -np.degrees(knee[:, 0].numpy()) - truth, atol=1e-3)
    assert np.std(errors) > 1.0  # not a constant: the windows differ


def test_evaluation_scores_a_perfect_and_a_wrong_estimate():
    model = AEPM(AEPMConfig(n_heads=2)).eval()
    tokens = np.zeros((60, 16, 3), np.float32)
    tokens[:, 2, 0] = -np.radians(np.linspace(0, 60, 60))
    track = TokenTrack("synthetic", "walking", tokens, np.linspace(0, 60, 60))
    estimate = estimate_track(model, track, "paper")
    assert estimate.truth_deg.shape == (36,) and estimate.samples_deg.shape == (10, 36)
    np.testing.assert_allclose(estimate.truth_deg, np.linspace(0, 60, 60)[24:], atol=1e-4)
    scores = score(estimate)
    expected = np.sqrt(np.mean((estimate.mean_deg - estimate.truth_deg) ** 2))
    assert scores.mean_rmse_deg == pytest.approx(expected)
    assert 0 <= scores.coverage_1sigma <= scores.coverage_2sigma <= 1


def test_the_paper_codes_measure_averages_each_frames_rms_over_the_three_euler_angles():
    # Two frames, Euler errors (3, 4, 0) and (0, 0, 0) deg: frame RMS 5/sqrt(3) and 0, so the mean
    # over frames is 5/(2 sqrt(3)), where the RMSE over frames and angles is 5/sqrt(6).
    truth = np.zeros((2, 3))
    estimate = TrackEstimate(
        truth_deg=np.zeros(2), samples_deg=np.zeros((10, 2)), mean_deg=np.zeros(2), std_deg=np.ones(2),
        truth_euler_deg=truth, mean_euler_deg=np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]]),
    )  # fmt: skip
    scores = score(estimate)
    assert scores.euler3_frame_rms_deg == pytest.approx(5 / (2 * np.sqrt(3)))
    assert scores.euler3_rmse_deg == pytest.approx(5 / np.sqrt(6))


def test_scoring_from_a_later_frame_drops_the_estimates_before_it():
    # A 25-frame model's estimates begin at frame 24: from frame 56 on, its first 32 go.
    truth = np.arange(40.0)
    estimate = TrackEstimate(
        truth_deg=truth, samples_deg=np.stack([truth, truth + 2.0]), mean_deg=truth + 1.0, std_deg=np.ones(40),
        truth_euler_deg=np.zeros((40, 3)), mean_euler_deg=None,
    )  # fmt: skip
    later = from_frame(estimate, 56, 25)
    assert later.truth_deg[0] == 32.0 and later.samples_deg.shape == (2, 8) and later.mean_euler_deg is None
    assert from_frame(estimate, 0, 25).truth_deg.shape == (40,)  # before the first estimate: all of them
    with pytest.raises(ValueError, match="frame 64"):
        from_frame(estimate, 64, 25)


def test_flexion_of_knee_tokens_equals_scipys_grood_suntay_angle():
    from scipy.spatial.transform import Rotation

    from aepm.windows import flexion_from_knee_token

    tokens = Rotation.random(300, random_state=5).as_rotvec().reshape(30, 10, 3)  # (windows, samples, 3)
    tokens[0, :3] = [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [2.0, 0.1, -0.2]]
    reference = Rotation.from_rotvec(tokens.reshape(-1, 3)).as_euler("XZY", degrees=True)[:, 0].reshape(30, 10)
    np.testing.assert_allclose(flexion_from_knee_token(tokens, "full"), reference, atol=1e-9)
    np.testing.assert_allclose(flexion_from_knee_token(tokens.astype(np.float32), "full"), reference, atol=1e-4)


def test_canonical_preset_tracks(data_root):
    from aepm.windows import flexion_from_knee_token, track_from_file
    from imu_pose.datasets import describe

    file = describe(data_root / "cmu_bvh/07_01.bvh.gz")
    for preset, tokens in (("full", 13), ("sparse8", 9), ("legs4", 5)):
        track = track_from_file(file, preset)
        assert track.tokens.shape == (int((316 - 8) / 120 * 50) + 1, tokens, 3)  # 317 frames less the lead-in
        flexion = flexion_from_knee_token(track.tokens[:, tokens - 1].astype(float), preset)
        np.testing.assert_allclose(flexion, track.knee_flexion_deg, atol=1e-3)


def test_evaluate_and_attention_commands_write_their_outputs(tmp_path):
    import json

    from service.cli import main

    _synthetic_h36m(tmp_path / "data")
    train(
        TrainSettings(
            data_root=str(tmp_path / "data"),
            run_dir=str(tmp_path / "run"),
            windows_per_epoch=128,
            batch_size=64,
            max_epochs=1,
            validation_windows=32,
            threads=1,
        )
    )
    weights = tmp_path / "run" / "best.pt"
    files = [str(tmp_path / "data/h36m/S1/walking_1.txt"), str(tmp_path / "data/h36m/S11/walking_2.txt")]
    report = tmp_path / "out" / "report.json"
    assert main(["evaluate", *files, "--format", "h36m", "--weights", str(weights), "--report", str(report)]) == 0
    content = json.loads(report.read_text())
    assert content["protocol"] == "last-frame" and content["weights"]["sha256"]
    assert set(content["overall"]) >= {"mean_rmse_deg", "best_rmse_deg", "euler3_rmse_deg", "coverage_1sigma", "nll"}
    assert content["categories"]["walking"]["n_frames"] == 2 * (160 - 24)
    table = report.with_suffix(".md").read_text()
    assert "| walking |" in table
    walking = content["categories"]["walking"]
    # beside the paper's figure for walking, 3.45 deg, only in the paper code's measure
    frame_rms = walking["euler3_frame_rms_deg"]
    assert (
        f"Our euler3 frame RMS (the paper code's measure) over the 1 categories the paper reports: "
        f"ours {frame_rms:.2f}, paper 3.45" in table
    )
    assert "Our mean RMSE (flexion) over" not in table
    assert len(list((tmp_path / "out" / "report").glob("*.png"))) == 2
    out = tmp_path / "attention"
    assert main(["attention", files[0], "--format", "h36m", "--weights", str(weights), "--out", str(out)]) == 0
    layers = json.loads((out / "walking_1_attention.json").read_text())["layers"]
    assert len(layers) == 4 and abs(sum(layers[0].values()) - 1.0) < 1e-5


def test_serving_path_equals_the_evaluation_path():
    torch.manual_seed(4)
    model = AEPM(AEPMConfig(causal=True, n_heads=2)).eval()
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.normal_(0.0, 0.3)
    tokens = np.random.default_rng(0).normal(size=(40, 16, 3)).astype(np.float32)
    track = TokenTrack("random", "random", tokens, np.zeros(40))
    evaluated = estimate_track(model, track, "full")
    serve = WindowEstimator(model)
    for end in (25, 33, 40):
        samples = serve(tokens[end - 25 : end])  # (N, 3)
        flexion = Rotation.from_rotvec(samples).as_euler("XZY", degrees=True)[:, 0]
        np.testing.assert_allclose(flexion, evaluated.samples_deg[:, end - 25], atol=1e-3)
    windows = np.stack([tokens[end - 25 : end] for end in (25, 33, 40)])
    together = serve.batch(windows)  # (3, N, 3): the windows of three devices in one pass
    np.testing.assert_allclose(together, np.stack([serve(w) for w in windows]), atol=1e-5)
    prefixes = serve.prefixes(windows[:, :-1])  # the streaming split, three devices at once
    np.testing.assert_allclose(serve.next_frames(windows[:, -1], prefixes), together, atol=1e-5)
    reordered = serve.next_frames(windows[[2, 0], -1], [prefixes[2], prefixes[0]])  # any devices, any order
    np.testing.assert_allclose(reordered, together[[2, 0]], atol=1e-5)
    with pytest.raises(ValueError, match="a window is"):
        serve(tokens[:24])
    with pytest.raises(ValueError, match="prefix is"):
        serve.prefixes(windows)
    with pytest.raises(ValueError, match="one frame"):
        serve.next_frames(windows[:, -1], prefixes[:2])


def test_a_span_model_serves_a_stream_one_frame_at_a_time():
    """The first window's prefix, then each frame from the frame before's: the samples of each
    window, as ``batch`` gives them, for two streams at once."""
    serve = WindowEstimator(_random_causal_model(11, True, 7))
    tokens = np.random.default_rng(1).normal(size=(2, 45, 16, 3)).astype(np.float32)
    prefixes = serve.prefixes(tokens[:, :24])
    assert serve.streams and prefixes[0].keys.shape == (4, 16, 2, 6, 16)  # the span's latest frames only
    for end in range(25, 46):
        samples, prefixes = serve.stream_frames(tokens[:, end - 1], prefixes)
        np.testing.assert_allclose(samples, serve.batch(tokens[:, end - 25 : end]), atol=1e-5)
    np.testing.assert_allclose(serve.next_frames(tokens[:, 24], serve.prefixes(tokens[:, :24])),
                               serve.batch(tokens[:, :25]), atol=1e-5)  # fmt: skip
    with pytest.raises(ValueError, match="span model"):
        WindowEstimator(_random_causal_model(11, True)).stream_frames(tokens[:, 24], prefixes)


def test_an_ensemble_pools_its_members_samples_in_evaluation_and_serving(tmp_path):
    members = [_random_causal_model(seed, True, 7) for seed in (21, 22)]
    paths = []
    for k, member in enumerate(members):
        paths.append(tmp_path / f"member{k}.pt")
        torch.save({"config": member.config.as_dict(), "model": member.state_dict()}, paths[-1])
    save_ensemble(paths, tmp_path / "ensemble.pt")
    ensemble = load_model(tmp_path / "ensemble.pt")
    assert isinstance(ensemble, AEPMEnsemble) and ensemble.config == members[0].config
    tokens = np.random.default_rng(2).normal(size=(60, 16, 3)).astype(np.float32) * 0.3
    track = TokenTrack("random", "random", tokens, np.zeros(60))
    pooled = estimate_track(ensemble, track, "full")
    apart = [estimate_track(m, track, "full") for m in members]
    np.testing.assert_allclose(pooled.samples_deg, np.concatenate([e.samples_deg for e in apart]), atol=1e-4)
    assert pooled.samples_deg.shape[0] == 20  # K·N
    serve = serving_estimator(ensemble)
    assert isinstance(serve, EnsembleEstimator) and serve.streams
    streams = np.stack([tokens, tokens[::-1].copy()])  # two devices
    prefixes = serve.prefixes(streams[:, :24])
    for end in range(25, 40):
        samples, prefixes = serve.stream_frames(streams[:, end - 1], prefixes)
        np.testing.assert_allclose(samples, serve.batch(streams[:, end - 25 : end]), atol=1e-5)
        flexion = Rotation.from_rotvec(samples[0]).as_euler("XZY", degrees=True)[:, 0]
        np.testing.assert_allclose(flexion, pooled.samples_deg[:, end - 25], atol=1e-3)
    with pytest.raises(ValueError, match="share one config"):
        save_ensemble([paths[0], _saved(tmp_path, _random_causal_model(23, True))], tmp_path / "mixed.pt")


def _saved(folder: Path, model: AEPM) -> Path:
    path = folder / "other.pt"
    torch.save({"config": model.config.as_dict(), "model": model.state_dict()}, path)
    return path


def test_a_run_made_before_the_datasets_setting_resumes_with_datasets_shipped():
    """A checkpoint's settings from before ``datasets`` existed name no folders: the four shipped."""
    before = {k: v for k, v in _comparable(TrainSettings(preset="full")).items() if k != "datasets"}
    assert _with_defaults(before) == _comparable(TrainSettings(preset="full", datasets=ALL_DATASETS))
    assert _with_defaults(before) != _comparable(TrainSettings(preset="full", datasets=("h36m",)))


def test_the_validation_windows_are_told_apart_by_their_recordings_folder():
    """The per-dataset validation figure: each window is traced to the recording it is cut from,
    and each folder's RMSE is of its windows alone."""
    from aepm.train import rmse_by_dataset_deg
    from aepm.windows import TokenTrack, WindowSampler

    def track(source: str, n_frames: int) -> TokenTrack:
        return TokenTrack(source, "walk", np.zeros((n_frames, 4, 3), np.float32), np.zeros(n_frames))

    tracks = [track("/d/h36m/S8/walking_1.txt", 30), track("/d/bandai2/x.bvh", 10), track("/d/cmu_bvh/02_01.bvh", 40)]
    sampler = WindowSampler(tracks, 25)  # the 10-frame take has no window
    assert sampler.sources == ["/d/h36m/S8/walking_1.txt", "/d/cmu_bvh/02_01.bvh"]
    starts = sampler.starts[[0, 5, 6, 21]]  # the h36m take's first and last windows, the cmu take's
    assert sampler.sources_of(starts) == [tracks[0].source] * 2 + [tracks[2].source] * 2
    figures = rmse_by_dataset_deg(np.array([3.0, 4.0, 1.0, 1.0]), ["h36m", "h36m", "cmu_bvh", "cmu_bvh"])
    assert figures == {"cmu_bvh": 1.0, "h36m": pytest.approx(np.sqrt(12.5))}
