"""AEPM speed on this machine: the paper-faithful eager model against our fast path, side by side.

Training throughput (windows/s, batch 128, 2 threads) at the paper's model size: embedding 32,
4 layers, 10 samples, 25 frames, 16 tokens. "paper" is the paper's configuration run eagerly as
its code does (8 heads, attention computed step by step, decoders and loss on every frame); "fast"
is what `kneestream train` runs (fused attention, our head count, causal temporal attention).
"span" is the same model with a temporal span of 7 frames (``AEPMConfig.temporal_span``: local
causal attention, relative positions; the last frame still sees exactly the 25-frame window)
trained as `kneestream train --temporal-span 7 --sequence-frames 32 --batch-size 64` does: 64
sequences of 32 frames, each frame from the 25th on the last frame of its own window, so a step
trains 64 x 8 windows of the last-frame protocol (windows/s counts those).
Then one-window streaming inference latency on one thread: the paper's model run eagerly on the
whole window against our serving path (last frame only, in ONNX Runtime), whole and as a stream
splits it (the window's first frames between frames, in ONNX Runtime, then its last frame alone,
compiled: ``aepm.next_frame``), and a span model's stream, whose every frame gives the next one
its cache: nothing between frames.

    python bench/aepm_speed.py [--steps 20]
"""

import argparse
import statistics
import time
from collections.abc import Callable

import torch

from aepm.model import AEPM, AEPMConfig
from aepm.serving import WindowEstimator
from aepm.train import TrainSettings, loss_weights, window_loss

PAPER = AEPMConfig(n_heads=8, causal=False, fused_attention=False)
FAST = TrainSettings().model_config()
SPAN_SETTINGS = TrainSettings(temporal_span=7, sequence_frames=32, batch_size=64)
SPAN = SPAN_SETTINGS.model_config()
# The paper's own code on this machine (batch 128, 2 threads; DESIGN.md): it is not run here, as
# its code is not ours to copy, so its rate is the measured figure.
PAPER_CODE_WINDOWS_PER_S = 35.0


def training_windows_per_s(config: AEPMConfig, steps: int, settings: TrainSettings | None = None) -> float:
    """Windows of the last-frame protocol trained per second: ``settings`` with sequences, or
    batches of 128 windows."""
    settings = settings or TrainSettings()
    torch.manual_seed(0)
    model = AEPM(config).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    weights = loss_weights(config, settings)
    batch_size, frames = (settings.batch_size, settings.sequence_frames) if settings.sequence_frames else (128, 0)
    windows = torch.randn(batch_size, frames or config.n_frames, config.n_tokens, config.in_channels)
    windows_per_batch = batch_size * (frames - config.n_frames + 1 if frames else 1)
    timings = []
    for step in range(steps + 2):
        started = time.perf_counter()
        loss = window_loss(model, windows, weights, best_of_n=step % 2 == 1, per_frame=bool(frames))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if step >= 2:  # the first steps warm up allocators and kernels
            timings.append(time.perf_counter() - started)
    return windows_per_batch / statistics.median(timings)


def streaming_latency_ms(config: AEPMConfig, path: str, repeats: int = 300) -> float:
    """Median time for one window: ``paper``, the whole window's estimates eagerly as the paper's
    code does; ``window``, our serving path on the whole window (``WindowEstimator.batch``: the last
    frame alone, in ONNX Runtime); ``prefix`` and ``next``, the stream's split of that work
    (``WindowEstimator.prefixes``, done between frames, and ``next_frames``, what is left once the
    window's last frame is in: the wait a stream sees); ``stream``, a span model's frame
    (``stream_frames``), all the work a stream does per frame."""
    model = AEPM(config).eval()
    window = torch.randn(1, config.n_frames, config.n_tokens, config.in_channels)
    run: Callable[[], object]
    if path == "paper":

        def run() -> None:
            with torch.no_grad():
                model.estimates(model.normalise(window))
    else:
        estimator, array = WindowEstimator(model), window.numpy()
        prefixes = estimator.prefixes(array[:, :-1])
        run = {
            "window": lambda: estimator.batch(array),
            "prefix": lambda: estimator.prefixes(array[:, :-1]),
            "next": lambda: estimator.next_frames(array[:, -1], prefixes),
            "stream": lambda: estimator.stream_frames(array[:, -1], prefixes),
        }[path]
    timings = []
    for _ in range(repeats):
        started = time.perf_counter()
        run()
        timings.append(time.perf_counter() - started)
    return 1e3 * statistics.median(timings[20:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(2)
    paper_rate = training_windows_per_s(PAPER, args.steps)
    fast_rate = training_windows_per_s(FAST, args.steps)
    span_rate = training_windows_per_s(SPAN, args.steps, SPAN_SETTINGS)
    torch.set_num_threads(1)
    paper_ms = streaming_latency_ms(PAPER, "paper")
    fast_ms = {path: streaming_latency_ms(FAST, path) for path in ("window", "prefix", "next")}
    span_ms = streaming_latency_ms(SPAN, "stream")
    print(f"fast path: {FAST}")
    print(f"span: {SPAN}")
    print("                                      paper-faithful     fast   ratio   vs the paper's code (35/s)")
    for label, rate in (("training (windows/s, 2t)", fast_rate), ("training, span on sequences", span_rate)):
        code_ratio = rate / PAPER_CODE_WINDOWS_PER_S
        print(f"{label:37} {paper_rate:14.0f} {rate:8.0f} {rate / paper_rate:6.2f}x {code_ratio:6.1f}x")
    for path, label in (("window", "one window"), ("next", "stream: after the last frame"),
                        ("prefix", "stream: between frames")):  # fmt: skip
        print(f"{label + ' (ms, 1t)':37} {paper_ms:14.2f} {fast_ms[path]:8.2f} {paper_ms / fast_ms[path]:6.2f}x")
    print(f"{'span stream: a frame, all (ms, 1t)':37} {paper_ms:14.2f} {span_ms:8.2f} {paper_ms / span_ms:6.2f}x")


if __name__ == "__main__":
    main()
