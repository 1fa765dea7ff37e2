"""A plain, step-by-step forward pass of AEPM, written as the paper describes it.

It reads the parameters of an :class:`aepm.model.AEPM` and computes every operation explicitly
(attention as softmax(QKᵀ/√d)·V, LayerNorm and GELU from their formulas, frames and tokens looped
over), so that the fast model can be tested against it. Too slow to serve; eval mode only.
"""

import math

import torch

from aepm.model import AEPM, Block


def _layer_norm(x: torch.Tensor, norm: torch.nn.LayerNorm) -> torch.Tensor:
    mean = x.mean(dim=-1, keepdim=True)
    var = ((x - mean) ** 2).mean(dim=-1, keepdim=True)
    return (x - mean) / torch.sqrt(var + norm.eps) * norm.weight + norm.bias


def _gelu(x: torch.Tensor) -> torch.Tensor:
    return 0.5 * x * (1.0 + torch.erf(x / math.sqrt(2.0)))


def _linear(x: torch.Tensor, layer: torch.nn.Linear) -> torch.Tensor:
    return x @ layer.weight.T + layer.bias


def _attention(x: torch.Tensor, block: Block) -> torch.Tensor:
    """One sequence (L, D) through multi-head self-attention."""
    length, dim = x.shape
    heads = block.attn.n_heads
    head_dim = dim // heads
    q, k, v = _linear(x, block.attn.qkv).split(dim, dim=-1)
    outputs = []
    for head in range(heads):
        part = slice(head * head_dim, (head + 1) * head_dim)
        scores = q[:, part] @ k[:, part].T / math.sqrt(head_dim)  # (L, L)
        if block.attn.causal:  # a frame sees itself and the frames before it
            scores = scores.masked_fill(torch.ones(length, length).triu(1).bool(), float("-inf"))
        span = block.attn.span
        for query in range(length if span else 0):  # only the span's latest frames, biased by how far back
            for key in range(length):
                back = query - key
                inside = 0 <= back < span
                scores[query, key] = scores[query, key] + block.attn.position_bias[head, back] if inside else -math.inf
        weights = torch.softmax(scores, dim=-1)
        outputs.append(weights @ v[:, part])
    return _linear(torch.cat(outputs, dim=-1), block.attn.proj)


def _block(x: torch.Tensor, block: Block) -> torch.Tensor:
    x = x + _attention(_layer_norm(x, block.norm1), block)
    hidden = _gelu(_linear(_layer_norm(x, block.norm2), block.mlp.fc1))
    return x + _linear(hidden, block.mlp.fc2)


def _decode(x: torch.Tensor, decoder: torch.nn.Sequential) -> torch.Tensor:
    for layer in decoder:
        if isinstance(layer, torch.nn.LayerNorm):
            x = _layer_norm(x, layer)
        elif isinstance(layer, torch.nn.Linear):
            x = _linear(x, layer)
        else:
            x = _gelu(x)
    return x


@torch.no_grad()
def reference_forward(model: AEPM, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One normalised, masked window (F, T, C) -> mean (F, T, C), log-variance (F, T, 1),
    raw samples (N, F, T, C), as :meth:`AEPM.forward` gives for a batch of one (a span model's
    "window" may be a sequence of any length)."""
    n_frames, n_tokens, _ = window.shape
    h = _linear(window, model.embed) + model.spatial_pos[0]  # (F, T, D)
    for layer in range(model.config.depth):
        spatial, temporal = model.spatial_blocks[layer], model.temporal_blocks[layer]
        h = torch.stack([_layer_norm(_block(h[f], spatial), model.spatial_norm) for f in range(n_frames)])
        if layer == 0 and model.temporal_pos is not None:
            h = h + model.temporal_pos[0][:, None]
        h = torch.stack([_layer_norm(_block(h[:, t], temporal), model.temporal_norm) for t in range(n_tokens)], dim=1)
    mean = _decode(h, model.mean_decoder)
    logvar = _decode(h, model.logvar_decoder)
    raw = _decode(torch.cat([h, mean, logvar], dim=-1), model.sample_decoder)  # (F, T, N·C)
    samples = raw.reshape(n_frames, n_tokens, model.config.n_samples, -1).permute(2, 0, 1, 3)
    return mean, logvar, samples
