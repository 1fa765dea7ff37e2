"""What the accuracy levers cost the serving path: one span-model frame per device, by model shape.

For each shape (the shipped `full-stream`: span 7 over a 25-frame window; a gait cycle of context:
span 15 over 57 frames; a point model; ensembles of two and three span-7 seeds; two point gait-cycle
models, and the same two 48 features wide, the shipped `full`) a model with
random weights (the cost does not depend on them) streams frames for 1 and 8 devices through
``aepm.serving``; prints the median and 99th percentile per call. The left knee's symmetry
correction (aepm/left_knee_bias.py) adds one update per frame and device after the model's pass.
Run it with nothing else on the machine for absolute figures; the shapes are measured in one run,
so their ratios hold either way.

    python bench/lever_cost.py [--frames 2000]
"""

import argparse
import time

import numpy as np
import torch

from aepm.ensemble import AEPMEnsemble
from aepm.left_knee_bias import LeftKneeBias, StreamingSymmetry
from aepm.model import AEPM, AEPMConfig
from aepm.serving import serving_estimator
from imu_pose.presets import PRESETS

FULL = PRESETS["full"]
POINT_GAIT_CYCLE = {"temporal_span": 15, "n_frames": 57, "point_estimate": True}
SHAPES: dict[str, tuple[dict, int]] = {
    "full-stream (span 7, 25 frames)": ({"temporal_span": 7}, 1),
    "gait cycle (span 15, 57 frames)": ({"temporal_span": 15, "n_frames": 57}, 1),
    "point model (span 7)": ({"temporal_span": 7, "point_estimate": True}, 1),
    "ensemble of 2 (span 7)": ({"temporal_span": 7}, 2),
    "ensemble of 3 (span 7)": ({"temporal_span": 7}, 3),
    "ensemble of 2 point gait-cycle models (32 features a token)": (POINT_GAIT_CYCLE, 2),
    "shipped full: the same, 48 features a token (combined)": (POINT_GAIT_CYCLE | {"embed_dim": 48}, 2),
}


def _model(options: dict, members: int) -> AEPM | AEPMEnsemble:
    config = AEPMConfig(n_tokens=FULL.n_tokens, knee_index=FULL.knee_index, n_heads=2, causal=True, **options)
    models = []
    for seed in range(members):
        torch.manual_seed(seed)
        models.append(AEPM(config).eval())
    return models[0] if members == 1 else AEPMEnsemble(models)


def stream_cost_ms(options: dict, members: int, devices: int, frames: int) -> tuple[float, float]:
    model = _model(options, members)
    serve = serving_estimator(model)
    n_frames = model.config.n_frames
    tokens = np.random.default_rng(0).normal(0, 0.3, (devices, n_frames + frames, FULL.n_tokens, 3)).astype(np.float32)
    prefixes = serve.prefixes(tokens[:, : n_frames - 1])
    times = []
    for end in range(n_frames, n_frames + frames):
        start = time.perf_counter()
        _, prefixes = serve.stream_frames(tokens[:, end - 1], prefixes)
        times.append(time.perf_counter() - start)
    kept = np.array(times[frames // 5 :]) * 1e3  # the first fifth warms up
    return float(np.median(kept)), float(np.percentile(kept, 99))


def symmetry_cost_ms(devices: int, frames: int) -> tuple[float, float]:
    """The symmetry correction's updates of one frame of ``devices`` devices."""
    corrections = [StreamingSymmetry("full", LeftKneeBias("symmetry", 10.0)) for _ in range(devices)]
    tokens = np.random.default_rng(0).normal(0, 0.3, (frames, FULL.n_tokens, 3)).astype(np.float32)
    times = []
    for frame in tokens:
        start = time.perf_counter()
        for correction in corrections:
            correction.update(20.0, frame)
        times.append(time.perf_counter() - start)
    kept = np.array(times[frames // 5 :]) * 1e3
    return float(np.median(kept)), float(np.percentile(kept, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| shape | 1 device: median / p99 ms | 8 devices: median / p99 ms |\n|---|---:|---:|")
    for name, (options, members) in SHAPES.items():
        one = stream_cost_ms(options, members, 1, args.frames)
        eight = stream_cost_ms(options, members, 8, args.frames)
        print(f"| {name} | {one[0]:.3f} / {one[1]:.3f} | {eight[0]:.3f} / {eight[1]:.3f} |")
    one, eight = symmetry_cost_ms(1, args.frames), symmetry_cost_ms(8, args.frames)
    row = f"{one[0]:.3f} / {one[1]:.3f} | {eight[0]:.3f} / {eight[1]:.3f}"
    print(f"| + left-knee symmetry (the correction alone) | {row} |")


if __name__ == "__main__":
    main()
