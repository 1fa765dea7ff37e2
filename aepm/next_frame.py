"""A causal model's next-frame step compiled (numba): the live service's one model call per frame.

With its prefix's keys and values cached, finishing a window from its last frame is sixteen
tokens through four spatial and four single-query temporal blocks and the three decoders: about
1.4 M multiply-adds (a point model's last temporal block and decoders run for the knee token
alone: 25 % less time for the shipped `full`). ONNX Runtime runs that as some 320 operators, a
microsecond or two of dispatch each, and after the pause between two frames (caches gone cold)
2-3 times slower than back to back; here it is one compiled pass, its matrix products in BLAS,
the rest in loops over the few dozen numbers each step touches.

``AEPM.next_frame_estimates`` and ``AEPM.stream_estimates`` stay the reference: ``NextFrameStep``
equals them to 1e-5 (``tests/test_aepm.py``). Shapes: B windows, T tokens, C channels, D
embedding, H heads of D/H, n cached frames, L layers, N samples.
"""

import math

import numba
import numpy as np
from torch import nn

from aepm.kernels import FASTMATH, gelu, layer_norm, linear
from aepm.kernels import float32_array as _array
from aepm.model import AEPM

BLOCK_EPS = 1e-6  # the transformer blocks' and the encoder's layer norms (aepm.model)
DECODER_EPS = 1e-5  # the decoders' layer norms: nn.LayerNorm's default


@numba.njit(cache=True, fastmath=FASTMATH)
def _mlp(x: np.ndarray, block: tuple, layer: int) -> np.ndarray:
    _, _, _, _, _, _, norm2_w, norm2_b, fc1_t, fc1_b, fc2_t, fc2_b = block
    y = layer_norm(x, norm2_w[layer], norm2_b[layer], BLOCK_EPS)
    return x + linear(gelu(linear(y, fc1_t[layer], fc1_b[layer])), fc2_t[layer], fc2_b[layer])


@numba.njit(cache=True, fastmath=FASTMATH)
def _spatial_block(h: np.ndarray, n_windows: int, n_heads: int, block: tuple, layer: int) -> np.ndarray:
    """(B·T, D) -> (B·T, D): each window's tokens attend to each other (no mask)."""
    norm1_w, norm1_b, qkv_t, qkv_b, proj_t, proj_b = block[:6]
    rows, d = h.shape
    n_tokens, head_dim = rows // n_windows, d // n_heads
    scale = head_dim**-0.5
    qkv = linear(layer_norm(h, norm1_w[layer], norm1_b[layer], BLOCK_EPS), qkv_t[layer], qkv_b[layer])  # (B·T, 3D)
    attended = np.zeros((rows, d), dtype=h.dtype)
    scores = np.empty(n_tokens)
    for b in range(n_windows):
        first = b * n_tokens
        for head in range(n_heads):
            q0, k0, v0 = head * head_dim, d + head * head_dim, 2 * d + head * head_dim
            for i in range(n_tokens):
                for j in range(n_tokens):
                    s = 0.0
                    for c in range(head_dim):
                        s += qkv[first + i, q0 + c] * qkv[first + j, k0 + c]
                    scores[j] = s * scale
                top = scores.max()
                total = 0.0
                for j in range(n_tokens):
                    scores[j] = math.exp(scores[j] - top)
                    total += scores[j]
                for j in range(n_tokens):
                    p = scores[j] / total
                    for c in range(head_dim):
                        attended[first + i, q0 + c] += p * qkv[first + j, v0 + c]
    h = h + linear(attended, proj_t[layer], proj_b[layer])
    return _mlp(h, block, layer)


@numba.njit(cache=True, fastmath=FASTMATH)
def _temporal_block(
    h: np.ndarray,
    keys: np.ndarray,
    values: np.ndarray,
    bias: np.ndarray,
    new_keys: np.ndarray,
    new_values: np.ndarray,
    block: tuple,
    layer: int,
    queried: np.ndarray,
) -> np.ndarray:
    """(B·T, D) each token's newest frame -> (Q, D), the ``queried`` rows' (Q indices of B·T) one
    query each over its sequence's cached keys and values (B·T, H, n, D/H) and its own; writes
    every row's own into ``new_keys``/``new_values`` (B·T, H, D/H), the next frame's cache.
    ``bias`` (H, span): a span model's score bias per frame offset, (H, 0) none."""
    norm1_w, norm1_b, qkv_t, qkv_b, proj_t, proj_b = block[:6]
    rows, d = h.shape
    n_heads, n_cached, head_dim = keys.shape[1], keys.shape[2], keys.shape[3]
    span = bias.shape[1]
    scale = head_dim**-0.5
    qkv = linear(layer_norm(h, norm1_w[layer], norm1_b[layer], BLOCK_EPS), qkv_t[layer], qkv_b[layer])  # (B·T, 3D)
    for r in range(rows):
        for head in range(n_heads):
            k0, v0 = d + head * head_dim, 2 * d + head * head_dim
            for c in range(head_dim):
                new_keys[r, head, c] = qkv[r, k0 + c]
                new_values[r, head, c] = qkv[r, v0 + c]
    attended = np.zeros((len(queried), d), dtype=h.dtype)
    kept = np.empty((len(queried), d), dtype=h.dtype)  # the queried rows' residual stream
    scores = np.empty(n_cached + 1)
    first = max(0, n_cached + 1 - span) if span else 0  # a span model's keys beyond its span: unseen
    for q in range(len(queried)):
        r = queried[q]
        kept[q] = h[r]
        for head in range(n_heads):
            q0 = head * head_dim
            for j in range(first, n_cached + 1):  # the keys oldest first, this frame's last
                s = 0.0
                for c in range(head_dim):
                    key = keys[r, head, j, c] if j < n_cached else new_keys[r, head, c]
                    s += qkv[r, q0 + c] * key
                scores[j] = s * scale + (bias[head, n_cached - j] if span else 0.0)  # bias by frame offset
            top = scores[first:].max()
            total = 0.0
            for j in range(first, n_cached + 1):
                scores[j] = math.exp(scores[j] - top)
                total += scores[j]
            for j in range(first, n_cached + 1):
                p = scores[j] / total
                for c in range(head_dim):
                    value = values[r, head, j, c] if j < n_cached else new_values[r, head, c]
                    attended[q, q0 + c] += p * value
    kept = kept + linear(attended, proj_t[layer], proj_b[layer])
    return _mlp(kept, block, layer)


@numba.njit(cache=True, fastmath=FASTMATH)
def _decode(x: np.ndarray, decoder: tuple) -> np.ndarray:
    """``aepm.model._decoder`` of two hidden widths: (rows, in) -> (rows, out)."""
    n0w, n0b, w0, b0, n1w, n1b, w1, b1, n2w, n2b, w2, b2 = decoder
    x = gelu(linear(layer_norm(x, n0w, n0b, DECODER_EPS), w0, b0))
    x = gelu(linear(layer_norm(x, n1w, n1b, DECODER_EPS), w1, b1))
    return linear(layer_norm(x, n2w, n2b, DECODER_EPS), w2, b2)


@numba.njit(cache=True, fastmath=FASTMATH)
def _next_frame(
    frames: np.ndarray,
    keys: np.ndarray,
    values: np.ndarray,
    stem: tuple,
    spatial: tuple,
    temporal: tuple,
    decoders: tuple,
    knee_index: int,
    n_samples: int,
    centred: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, T, C) raw tokens, the cache (L, B·T, H, n, D/H) -> the knee's raw samples (B, N, C),
    this frame's keys and values (L, B·T, H, D/H). ``centred``: a point model's samples, each
    channel's standardised over the samples (``aepm.model.reparameterise``).

    A point model's output reads the knee token alone, so its last temporal block queries the
    knee's rows only and the decoders run on them (every token's keys and values still go to the
    cache): a quarter of the step's multiply-adds. A sampling model's spread averages over every
    token, so it decodes them all."""
    input_mean, input_std, embed_t, embed_b, spatial_pos, temporal_pos, span_bias, encoder_norms = stem
    n_windows, n_tokens, channels = frames.shape
    n_layers, rows, n_heads, n_cached, head_dim = keys.shape
    x = np.empty((rows, channels), dtype=np.float32)  # normalised, the knee masked: (B·T, C)
    for b in range(n_windows):
        for t in range(n_tokens):
            for c in range(channels):
                masked = t == knee_index
                x[b * n_tokens + t, c] = 0.0 if masked else (frames[b, t, c] - input_mean[t, c]) / input_std[t, c]
    h = linear(x, embed_t, embed_b)  # (B·T, D)
    for r in range(rows):
        h[r] += spatial_pos[r % n_tokens]
    new_keys = np.empty((n_layers, rows, n_heads, head_dim), dtype=np.float32)
    new_values = np.empty_like(new_keys)
    every_row = np.arange(rows)
    knee_rows = np.arange(n_windows) * n_tokens + knee_index
    spatial_norm_w, spatial_norm_b, temporal_norm_w, temporal_norm_b = encoder_norms
    for layer in range(n_layers):
        h = _spatial_block(h, n_windows, n_heads, spatial, layer)
        h = layer_norm(h, spatial_norm_w, spatial_norm_b, BLOCK_EPS)
        if layer == 0 and temporal_pos.shape[0]:  # the window model's position of its last frame
            h = h + temporal_pos[n_cached]
        queried = knee_rows if centred and layer == n_layers - 1 else every_row
        h = _temporal_block(h, keys[layer], values[layer], span_bias[layer], new_keys[layer], new_values[layer],
                            temporal, layer, queried)  # fmt: skip
        h = layer_norm(h, temporal_norm_w, temporal_norm_b, BLOCK_EPS)  # (B·T, D), a point model's (B, D)
    mean_decoder, logvar_decoder, sample_decoder = decoders
    mean = _decode(h, mean_decoder)  # (rows of h, C)
    logvar = _decode(h, logvar_decoder)  # (rows of h, 1)
    raw = _decode(np.concatenate((h, mean, logvar), axis=1), sample_decoder)  # (rows of h, N·C)
    out = np.empty((n_windows, n_samples, channels), dtype=np.float32)
    for b in range(n_windows):
        spread = 0.0  # a sampling model's std(S) over the samples, averaged over the frame's tokens and channels
        if not centred:
            for t in range(n_tokens):
                for c in range(channels):
                    row, total = b * n_tokens + t, 0.0
                    for i in range(n_samples):
                        total += raw[row, i * channels + c]
                    average, square = total / n_samples, 0.0
                    for i in range(n_samples):
                        square += (raw[row, i * channels + c] - average) ** 2
                    spread += math.sqrt(square / (n_samples - 1))  # torch.std: Bessel's correction
        spread = max(spread / (n_tokens * channels), 1e-6)
        knee = b if centred else b * n_tokens + knee_index
        sigma = math.exp(0.5 * logvar[knee, 0])
        for c in range(channels):
            centre, scale = 0.0, spread
            if centred:  # x̂ᵢ = μ + σ (Sᵢ - S̄) / std(S), this token's and channel's samples
                for i in range(n_samples):
                    centre += raw[knee, i * channels + c]
                centre, square = centre / n_samples, 0.0
                for i in range(n_samples):
                    square += (raw[knee, i * channels + c] - centre) ** 2
                scale = max(math.sqrt(square / (n_samples - 1)), 1e-6)
            for i in range(n_samples):
                sample = mean[knee, c] + sigma * (raw[knee, i * channels + c] - centre) / scale
                out[b, i, c] = sample * input_std[knee_index, c] + input_mean[knee_index, c]
    return out, new_keys, new_values


# A block's tensors in the order the kernels unpack them.
_BLOCK_TENSORS = ("norm1.weight", "norm1.bias", "attn.qkv.weight", "attn.qkv.bias", "attn.proj.weight",
                  "attn.proj.bias", "norm2.weight", "norm2.bias", "mlp.fc1.weight", "mlp.fc1.bias",
                  "mlp.fc2.weight", "mlp.fc2.bias")  # fmt: skip


def _blocks(blocks: nn.ModuleList) -> tuple[np.ndarray, ...]:
    """The layers' weights stacked per tensor, each (L, ...), linear weights transposed (in, out)."""
    stacked = []
    for name in _BLOCK_TENSORS:
        tensors = [block.get_parameter(name) for block in blocks]
        stacked.append(np.stack([_array(t.T if t.ndim == 2 else t) for t in tensors]))
    return tuple(stacked)


def _decoder(decoder: nn.Sequential) -> tuple[np.ndarray, ...]:
    norms = [m for m in decoder if isinstance(m, nn.LayerNorm)]
    linears = [m for m in decoder if isinstance(m, nn.Linear)]
    if len(norms) != 3 or len(linears) != 3:
        raise ValueError("the compiled step decodes with two hidden layers, as aepm.model builds them")
    return tuple(a for n, lin in zip(norms, linears, strict=True)
                 for a in (_array(n.weight), _array(n.bias), _array(lin.weight.T), _array(lin.bias)))  # fmt: skip


class NextFrameStep:
    """A causal model's ``next_frame_estimates`` (and a span model's ``stream_estimates``) on raw
    tokens, as the serving path feeds them: call it with the windows' last frames (B, T, C) and
    their cache, keys and values each (L, B·T, H, n, D/H); it returns the knee token's raw
    samples (B, N, C) and this frame's keys and values, each (L, B·T, H, D/H)."""

    def __init__(self, model: AEPM) -> None:
        config = model.config
        if not config.causal:
            raise ValueError("a next-frame step needs a causal model")
        depth = config.depth
        no_bias = np.zeros((depth, config.n_heads, 0), dtype=np.float32)
        span_bias = (np.stack([_array(b.attn.position_bias) for b in model.temporal_blocks])
                     if config.temporal_span else no_bias)  # fmt: skip
        temporal_pos = (_array(model.temporal_pos[0]) if model.temporal_pos is not None
                        else np.zeros((0, config.embed_dim), dtype=np.float32))  # fmt: skip
        norms = (_array(model.spatial_norm.weight), _array(model.spatial_norm.bias),
                 _array(model.temporal_norm.weight), _array(model.temporal_norm.bias))  # fmt: skip
        embed = (_array(model.embed.weight.T), _array(model.embed.bias), _array(model.spatial_pos[0]))
        self._stem = (_array(model.input_mean), _array(model.input_std), *embed, temporal_pos, span_bias, norms)
        self._spatial, self._temporal = _blocks(model.spatial_blocks), _blocks(model.temporal_blocks)
        self._decoders = (_decoder(model.mean_decoder), _decoder(model.logvar_decoder), _decoder(model.sample_decoder))
        self._knee_index, self._n_samples = config.knee_index, config.n_samples
        self._centred = config.point_estimate

    def __call__(self, frames: np.ndarray, keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, ...]:
        return _next_frame(np.ascontiguousarray(frames, dtype=np.float32), np.ascontiguousarray(keys),
                           np.ascontiguousarray(values), self._stem, self._spatial, self._temporal, self._decoders,
                           self._knee_index, self._n_samples, self._centred)  # fmt: skip
