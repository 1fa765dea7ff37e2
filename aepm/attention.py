"""Joint synergy (the paper's attention figure): where the masked knee looks in each spatial block.

For every window of a recording, the spatial attention weights of the right-knee query over all
tokens are taken per layer, averaged over heads, frames and windows.
"""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt
import numpy as np
import torch

from aepm.model import AEPM
from aepm.windows import TokenTrack
from imu_pose.presets import PRESETS

# Schematic positions for the figure, the body seen from behind (its left on the figure's left).
_SEGMENT_XY = {
    "root": (0.0, 1.0), "pelvis": (0.0, 1.0), "sternum": (0.0, 1.45), "head": (0.0, 1.75),
    "l_shoulder": (-0.18, 1.5), "r_shoulder": (0.18, 1.5), "l_upper_arm": (-0.3, 1.35),
    "r_upper_arm": (0.3, 1.35), "l_forearm": (-0.36, 1.1), "r_forearm": (0.36, 1.1),
    "l_thigh": (-0.12, 0.75), "r_thigh": (0.12, 0.75), "l_shank": (-0.13, 0.3), "r_shank": (0.13, 0.3),
}  # fmt: skip
_PAPER_TOKENS = (
    "root", "r_thigh", "r_shank", "l_thigh", "l_shank", "spine", "sternum", "neck", "head", "head end",
    "l_shoulder", "l_upper_arm", "l_forearm", "r_shoulder", "r_upper_arm", "r_forearm",
)  # fmt: skip
_EXTRA_XY = {"spine": (0.0, 1.2), "neck": (0.0, 1.58), "head end": (0.0, 1.88)}


def token_labels(preset: str) -> tuple[str, ...]:
    """A segment-like name per token: the child segment of each joint token."""
    if preset == "paper":
        return _PAPER_TOKENS
    return ("root", *(child for child, _ in PRESETS[preset].joints))


@torch.no_grad()
def knee_attention(model: AEPM, track: TokenTrack, stride: int = 5, batch_size: int = 256) -> np.ndarray:
    """(layers, T) mean spatial attention of the knee query, over heads, frames and windows."""
    n_frames, knee = model.config.n_frames, model.config.knee_index
    tokens = torch.from_numpy(track.tokens)
    starts = torch.arange(0, len(tokens) - n_frames + 1, stride)
    totals = np.zeros((model.config.depth, model.config.n_tokens))
    count = 0

    def record(layer: int, h: torch.Tensor) -> None:
        block = model.spatial_blocks[layer]
        qkv = block.attn.qkv(block.norm1(h))  # (B·F, T, 3D)
        d = h.shape[-1]
        heads = block.attn.n_heads
        q = qkv[:, knee, :d].reshape(-1, heads, d // heads)  # (B·F, heads, D/heads)
        k = qkv[:, :, d : 2 * d].reshape(h.shape[0], -1, heads, d // heads)  # (B·F, T, heads, D/heads)
        scores = torch.einsum("bhc,bthc->bht", q, k) * (d // heads) ** -0.5
        totals[layer] += scores.softmax(dim=-1).mean(dim=1).sum(dim=0).numpy()

    for i in range(0, len(starts), batch_size):
        windows = tokens[starts[i : i + batch_size, None] + torch.arange(n_frames)]
        model.encode(model.normalise(windows), spatial_hook=record)
        count += windows.shape[0] * n_frames
    return totals / count


def write_attention(weights: np.ndarray, preset: str, source: str, out_dir: Path) -> tuple[Path, Path]:
    """JSON of the weights per layer and token, and a PNG of them over a schematic skeleton."""
    out_dir.mkdir(parents=True, exist_ok=True)
    labels = token_labels(preset)
    stem = Path(source).name.split(".")[0]
    json_path = out_dir / f"{stem}_attention.json"
    json_path.write_text(
        json.dumps(
            {
                "source": source,
                "preset": preset,
                "query": "right knee",
                "tokens": list(labels),
                "layers": [dict(zip(labels, map(float, row), strict=True)) for row in weights],
            },
            indent=2,
        )
    )
    figure, axes = plt.subplots(1, len(weights), figsize=(3 * len(weights), 4.2))
    xy = np.array([(_SEGMENT_XY | _EXTRA_XY)[label] for label in labels])
    for layer, (axis, row) in enumerate(zip(np.atleast_1d(axes), weights, strict=True)):
        for a, b in (("pelvis", "sternum"), ("sternum", "head"), ("l_thigh", "l_shank"), ("r_thigh", "r_shank"),
                     ("pelvis", "l_thigh"), ("pelvis", "r_thigh"), ("sternum", "l_shoulder"),
                     ("sternum", "r_shoulder"), ("l_shoulder", "l_upper_arm"), ("r_shoulder", "r_upper_arm"),
                     ("l_upper_arm", "l_forearm"), ("r_upper_arm", "r_forearm")):  # fmt: skip
            axis.plot(*zip(_SEGMENT_XY[a], _SEGMENT_XY[b], strict=True), color="0.8", lw=2, zorder=1)
        axis.scatter(xy[:, 0], xy[:, 1], s=2500 * row + 10, c=row, cmap="viridis", zorder=2, edgecolors="k")
        axis.set_title(f"layer {layer + 1}", fontsize=9)
        axis.set_aspect("equal")
        axis.axis("off")
    figure.suptitle(f"spatial attention of the masked right knee: {Path(source).name}", fontsize=9)
    png_path = out_dir / f"{stem}_attention.png"
    figure.savefig(png_path, dpi=90)
    plt.close(figure)
    return json_path, png_path
