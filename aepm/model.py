"""AEPM: the Angle Estimation Probabilistic Model (Wang et al., "Beyond Gait", RA-L 2025).

A MixSTE encoder (alternating spatial and temporal transformer blocks) reads a window of joint
tokens with the right knee masked; three MLP decoders give, per frame and token, a mean, a
log-variance and N raw samples S, reparameterised as x̂ᵢ = μ + σ / std(S) · Sᵢ.
This is the fast implementation we train and serve with (fused scaled-dot-product attention);
``aepm/reference.py`` is the plain one it is tested against, with the same parameters. With a
temporal span (``AEPMConfig.temporal_span``) the temporal blocks attend to a few frames back with
relative positions: the window's last frame still sees the window, and nothing else, but every
frame of a longer sequence is then its own window's last, computed once.

Shapes: B windows, F frames, T tokens, D embedding, N samples.
"""

from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class AEPMConfig:
    n_frames: int = 25  # 0.5 s at 50 Hz
    n_tokens: int = 16
    knee_index: int = 2  # the masked token
    in_channels: int = 3
    embed_dim: int = 32
    depth: int = 4
    n_heads: int = 8
    mlp_ratio: float = 2.0
    n_samples: int = 10
    drop_path: float = 0.2  # stochastic depth at the last layer, linear from 0
    # The paper attends over the whole window; causal temporal attention makes every frame's
    # output an estimate from past frames only, so each frame of a window trains the protocol.
    causal: bool = False
    # 0: the paper's temporal attention over the window, with a learnable embedding per window
    # position. k: each temporal block attends to the k latest frames only (causal), with a
    # learnable bias per head and frame offset instead of absolute positions, so that a frame's
    # features no longer depend on where a window starts: one pass over a sequence gives every
    # window's last frame, and a stream computes each frame once. depth·(k-1)+1 = n_frames keeps
    # the last frame's receptive field exactly one window.
    temporal_span: int = 0
    # False computes attention step by step as the paper's code does (for benchmarks only).
    fused_attention: bool = True
    # True: the samples are centred on the mean decoder's μ (x̂ᵢ = μ + σ·(Sᵢ - S̄)/std(S) per token),
    # so that their average, the published estimate, is μ itself, trained for accuracy, and their
    # spread is σ, trained by likelihood (aepm/train.py point_loss). False: the paper's samples, whose average
    # is μ plus whatever offset the best-of-N loss gives them.
    point_estimate: bool = False

    def __post_init__(self) -> None:
        if self.temporal_span and not self.causal:
            raise ValueError("a temporal span needs causal temporal attention")
        if self.receptive_frames > self.n_frames:
            raise ValueError(f"a span of {self.temporal_span} frames over {self.depth} layers sees past the window")

    @property
    def receptive_frames(self) -> int:
        """How many frames, the newest included, one frame's estimate depends on."""
        return self.depth * (self.temporal_span - 1) + 1 if self.temporal_span else self.n_frames

    def as_dict(self) -> dict:
        return asdict(self)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class Attention(nn.Module):
    def __init__(self, dim: int, n_heads: int, causal: bool = False, fused: bool = True, span: int = 0) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.causal = causal
        self.fused = fused
        self.span = span
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        # With a span: the score bias per head of the key 0, 1, ... span-1 positions back.
        self.position_bias = nn.Parameter(torch.zeros(n_heads, span)) if span else None

    def span_mask(self, n_queries: int, n_keys: int) -> torch.Tensor:
        """(heads, n_queries, n_keys) additive score mask of a span, the queries being the last
        ``n_queries`` of the ``n_keys`` positions: the offset's bias inside the span, -inf outside."""
        offsets = torch.arange(n_keys - n_queries, n_keys)[:, None] - torch.arange(n_keys)[None, :]
        inside = (offsets >= 0) & (offsets < self.span)
        return self.position_bias[:, offsets.clamp(0, self.span - 1)].masked_fill(~inside, float("-inf"))

    def queries_keys_values(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(b, n, D) -> q, k, v, each (b, heads, n, D/heads)."""
        b, n, d = x.shape  # (sequences, length, D)
        qkv = self.qkv(x).view(b, n, 3, self.n_heads, d // self.n_heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)  # not qkv[i]: each index's gradient would be a zero-filled copy of all three
        return q, k, v

    def attend_last(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """The last position's query (b, heads, 1, D/heads) over every key and value (b, heads, n,
        D/heads) -> (b, 1, D); the last position sees every other, causal or not."""
        b, _, _, head_dim = q.shape
        scores = q @ k.transpose(-2, -1) * head_dim**-0.5  # (b, heads, 1, n)
        if self.span:
            scores = scores + self.span_mask(1, k.shape[2])
        return self.proj((scores.softmax(dim=-1) @ v).reshape(b, 1, -1))  # one query: no transpose needed

    def forward(self, x: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        """(b, n, D) -> (b, n, D), or (b, 1, D) for the last position's query alone."""
        q, k, v = self.queries_keys_values(x)  # (b, heads, n, D/heads)
        return self.attend_last(q[:, :, -1:], k, v) if last_only else self.attend(q, k, v)

    def attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """Every position's query over the keys and values, each (b, heads, n, D/heads) -> (b, n, D)."""
        b, heads, n, head_dim = q.shape
        mask = self.span_mask(n, n) if self.span else None  # (heads, n, n)
        if self.fused:
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=self.causal and mask is None)
        else:
            scores = q @ k.transpose(-2, -1) * head_dim**-0.5  # (b, heads, n, n)
            if mask is not None:
                scores = scores + mask
            elif self.causal:
                scores = scores.masked_fill(torch.ones(n, n, dtype=torch.bool).triu(1), float("-inf"))
            out = scores.softmax(dim=-1) @ v
        return self.proj(out.transpose(1, 2).reshape(b, n, heads * head_dim))


class Block(nn.Module):
    """Pre-norm transformer block: attention then MLP, each residual with stochastic depth."""

    def __init__(
        self,
        dim: int,
        n_heads: int,
        mlp_ratio: float,
        drop_path: float,
        causal: bool = False,
        fused: bool = True,
        span: int = 0,
    ) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, n_heads, causal, fused, span)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.drop_path = drop_path

    def _drop(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.drop_path == 0.0:
            return x
        keep = 1.0 - self.drop_path
        mask = x.new_empty(x.shape[0], 1, 1).bernoulli_(keep)
        return x * mask / keep

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self._drop(self.attn(self.norm1(x)))
        return x + self._drop(self.mlp(self.norm2(x)))

    def forward_last(self, x: torch.Tensor) -> torch.Tensor:
        """(b, n, D) -> (b, 1, D): the block's output at the last position only (inference)."""
        x = x[:, -1:] + self.attn(self.norm1(x), last_only=True)
        return x + self.mlp(self.norm2(x))

    def forward_keeping_keys_values(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(b, n, D) -> the block's output (b, n, D) and its attention's keys and values, each
        (b, heads, n, D/heads), computed once (inference: no stochastic depth)."""
        q, k, v = self.attn.queries_keys_values(self.norm1(x))
        x = x + self.attn.attend(q, k, v)
        return x + self.mlp(self.norm2(x)), k, v

    def forward_next(
        self, x: torch.Tensor, keys: torch.Tensor, values: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(b, 1, D) a position after those whose keys and values (b, heads, n, D/heads) are given
        -> (b, 1, D), as ``forward_last`` on the whole sequence, and the keys and values with this
        position's appended, (b, heads, n+1, D/heads) (inference)."""
        q, k, v = self.attn.queries_keys_values(self.norm1(x))
        keys, values = torch.cat([keys, k], dim=2), torch.cat([values, v], dim=2)
        x = x + self.attn.attend_last(q, keys, values)
        return x + self.mlp(self.norm2(x)), keys, values


def _decoder(dim_in: int, widths: tuple[int, ...], dim_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in widths:
        layers += [nn.LayerNorm(dim_in), nn.Linear(dim_in, width), nn.GELU()]
        dim_in = width
    layers += [nn.LayerNorm(dim_in), nn.Linear(dim_in, dim_out)]
    return nn.Sequential(*layers)


class AEPM(nn.Module):
    """Input tokens are normalised (``input_mean``/``input_std`` buffers, set from training data)."""

    def __init__(self, config: AEPMConfig) -> None:
        super().__init__()
        self.config = config
        d = config.embed_dim
        self.register_buffer("input_mean", torch.zeros(config.n_tokens, config.in_channels))
        self.register_buffer("input_std", torch.ones(config.n_tokens, config.in_channels))
        self.embed = nn.Linear(config.in_channels, d)
        self.spatial_pos = nn.Parameter(torch.zeros(1, config.n_tokens, d))
        # A span model's temporal positions are relative: its blocks' biases.
        self.temporal_pos = None if config.temporal_span else nn.Parameter(torch.zeros(1, config.n_frames, d))
        rates = torch.linspace(0, config.drop_path, config.depth).tolist()
        heads, ratio, fused, span = config.n_heads, config.mlp_ratio, config.fused_attention, config.temporal_span
        self.spatial_blocks = nn.ModuleList(Block(d, heads, ratio, r, False, fused) for r in rates)
        self.temporal_blocks = nn.ModuleList(Block(d, heads, ratio, r, config.causal, fused, span) for r in rates)
        self.spatial_norm = nn.LayerNorm(d, eps=1e-6)
        self.temporal_norm = nn.LayerNorm(d, eps=1e-6)
        c = config.in_channels
        self.mean_decoder = _decoder(d, (2 * d, d), c)
        self.logvar_decoder = _decoder(d, (2 * d, d), 1)
        self.sample_decoder = _decoder(d + c + 1, (2 * d, 4 * d), config.n_samples * c)

    def normalise(self, tokens: torch.Tensor) -> torch.Tensor:
        """Raw tokens (..., T, C) to the model's units, the knee masked to zero."""
        x = (tokens - self.input_mean) / self.input_std
        x[..., self.config.knee_index, :] = 0.0
        return x

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.input_std + self.input_mean

    def encode(self, x: torch.Tensor, spatial_hook: Callable[[int, torch.Tensor], None] | None = None) -> torch.Tensor:
        """(B, F, T, C) normalised tokens -> (B, F, T, D) features; ``spatial_hook(layer, h)`` sees
        each spatial block's input (B·F, T, D), for the attention analysis. F is the window, or for
        a span model any number of frames."""
        b, f, t, _ = x.shape
        h = self.embed(x).reshape(b * f, t, -1) + self.spatial_pos  # (B·F, T, D)
        for layer, (spatial, temporal) in enumerate(zip(self.spatial_blocks, self.temporal_blocks, strict=True)):
            if spatial_hook is not None:
                spatial_hook(layer, h)
            h = self.spatial_norm(spatial(h))
            h = h.reshape(b, f, t, -1).transpose(1, 2).reshape(b * t, f, -1)  # (B·T, F, D)
            if layer == 0 and self.temporal_pos is not None:
                h = h + self.temporal_pos
            h = self.temporal_norm(temporal(h))
            h = h.reshape(b, t, f, -1).transpose(1, 2).reshape(b * f, t, -1)  # (B·F, T, D)
        return h.reshape(b, f, t, -1)

    def encode_last_frame(self, x: torch.Tensor) -> torch.Tensor:
        """(B, F, T, C) normalised tokens -> (B, 1, T, D) features of the last frame, as
        ``encode(x)[:, -1:]``: the last temporal block computes the last frame's queries alone, and
        a span model's later layers only the frames the last one still reaches."""
        b, f, t, _ = x.shape
        h = self.embed(x).reshape(b * f, t, -1) + self.spatial_pos  # (B·F, T, D)
        for layer, (spatial, temporal) in enumerate(zip(self.spatial_blocks, self.temporal_blocks, strict=True)):
            if self.config.temporal_span and layer:
                # the last frame's output reads (span - 1) frames further back at each layer left
                # (the span's bias is by offset, so a shorter sequence gives those frames alike)
                reach = (self.config.depth - layer) * (self.config.temporal_span - 1) + 1
                if reach < f:
                    h = h.reshape(b, f, t, -1)[:, -reach:].reshape(b * reach, t, -1)  # (B·reach, T, D)
                    f = reach
            h = self.spatial_norm(spatial(h))
            h = h.reshape(b, f, t, -1).transpose(1, 2).reshape(b * t, f, -1)  # (B·T, F, D)
            if layer == 0 and self.temporal_pos is not None:
                h = h + self.temporal_pos
            if layer == self.config.depth - 1:
                break
            h = self.temporal_norm(temporal(h))
            h = h.reshape(b, t, f, -1).transpose(1, 2).reshape(b * f, t, -1)  # (B·F, T, D)
        return self.temporal_norm(temporal.forward_last(h)).reshape(b, 1, t, -1)  # (B, 1, T, D)

    def encode_prefix(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(B, F-1, T, C) normalised tokens, a window without its last frame -> per layer the
        temporal block's keys and values, [k₀, v₀, k₁, v₁, ...], each (B·T, heads, F-1, D/heads).

        With causal temporal attention nothing of these frames depends on the last one, so a
        stream computes this while it waits for the last frame, and ``encode_next_frame`` then
        finishes the window from that frame alone."""
        b, f, t, _ = x.shape
        h = self.embed(x).reshape(b * f, t, -1) + self.spatial_pos  # (B·(F-1), T, D)
        cache = []
        for layer, (spatial, temporal) in enumerate(zip(self.spatial_blocks, self.temporal_blocks, strict=True)):
            h = self.spatial_norm(spatial(h))
            h = h.reshape(b, f, t, -1).transpose(1, 2).reshape(b * t, f, -1)  # (B·T, F-1, D)
            if layer == 0 and self.temporal_pos is not None:
                h = h + self.temporal_pos[:, :f]
            if layer == self.config.depth - 1:  # its outputs serve the last frame only
                cache += temporal.attn.queries_keys_values(temporal.norm1(h))[1:]
                break
            h, k, v = temporal.forward_keeping_keys_values(h)
            cache += [k, v]
            h = self.temporal_norm(h).reshape(b, t, f, -1).transpose(1, 2).reshape(b * f, t, -1)  # (B·(F-1), T, D)
        return cache

    def encode_next_frame(self, x: torch.Tensor, cache: list[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """(B, T, C) normalised tokens of a window's last frame and ``encode_prefix``'s cache of the
        frames before -> (B, 1, T, D), as ``encode_last_frame`` of the whole window, and the cache
        with this frame's keys and values appended."""
        b, t, _ = x.shape
        h = self.embed(x) + self.spatial_pos  # (B, T, D): one frame
        extended = []
        for layer, (spatial, temporal) in enumerate(zip(self.spatial_blocks, self.temporal_blocks, strict=True)):
            h = self.spatial_norm(spatial(h)).reshape(b * t, 1, -1)  # (B·T, 1, D)
            if layer == 0 and self.temporal_pos is not None:
                h = h + self.temporal_pos[:, cache[0].shape[2] : cache[0].shape[2] + 1]
            h, keys, values = temporal.forward_next(h, cache[2 * layer], cache[2 * layer + 1])
            h = self.temporal_norm(h).reshape(b, t, -1)  # (B, T, D)
            extended += [keys, values]
        return h.reshape(b, 1, t, -1), extended

    def decode(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, F, T, D) features -> mean (B, F, T, C), log-variance (B, F, T, 1), raw samples
        (B, N, F, T, C)."""
        mean = self.mean_decoder(h)
        logvar = self.logvar_decoder(h)
        raw = self.sample_decoder(torch.cat([h, mean, logvar], dim=-1))  # (B, F, T, N·C)
        b, f, t, _ = raw.shape
        samples = raw.view(b, f, t, self.config.n_samples, -1).permute(0, 3, 1, 2, 4)
        return mean, logvar, samples

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, F, T, C) normalised, masked tokens -> mean (B, F, T, C), log-variance (B, F, T, 1),
        raw samples (B, N, F, T, C)."""
        return self.decode(self.encode(x))

    def _reparameterise(
        self, outputs: tuple[torch.Tensor, torch.Tensor, torch.Tensor], per_frame: bool = True
    ) -> torch.Tensor:
        return reparameterise(*outputs, per_frame=per_frame, centred=self.config.point_estimate)

    def estimates(self, x: torch.Tensor) -> torch.Tensor:
        """(B, F, T, C) normalised, masked tokens -> reparameterised samples (B, N, F, T, C)."""
        return self._reparameterise(self(x), per_frame=self.config.causal)

    def last_frame_estimates(self, x: torch.Tensor) -> torch.Tensor:
        """(B, F, T, C) normalised, masked tokens -> reparameterised samples (B, N, 1, T, C) of the
        last frame, as ``estimates(x)[:, :, -1:]`` for a causal model, at a fraction of the cost
        (the streaming path). A non-causal model's samples depend on every frame's spread."""
        if not self.config.causal:
            raise ValueError("last-frame estimates need a causal model")
        return self._reparameterise(self.decode(self.encode_last_frame(x)))

    def next_frame_estimates(self, x: torch.Tensor, cache: list[torch.Tensor]) -> torch.Tensor:
        """(B, T, C) normalised, masked tokens of a window's last frame and ``encode_prefix`` of the
        frames before -> reparameterised samples (B, N, 1, T, C), as ``last_frame_estimates``."""
        if not self.config.causal:
            raise ValueError("estimates from a window's prefix need a causal model")
        return self._reparameterise(self.decode(self.encode_next_frame(x, cache)[0]))

    def stream_estimates(self, x: torch.Tensor, cache: list[torch.Tensor]) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """A span model's stream, one frame at a time, each computed once: (B, T, C) normalised,
        masked tokens of the newest frame and per layer the keys and values of the span-1 frames
        before it (from the last call, or the end of ``encode_prefix``'s cache of the window before)
        -> reparameterised samples (B, N, 1, T, C), as ``last_frame_estimates`` of the window that
        ends at this frame, and the cache for the next frame, each (B·T, heads, span-1, D/heads)."""
        if not self.config.temporal_span:
            raise ValueError("a stream one frame at a time needs a span model")
        features, extended = self.encode_next_frame(x, cache)
        keep = self.config.temporal_span - 1
        return self._reparameterise(self.decode(features)), [c[:, :, -keep:] for c in extended]


def reparameterise(
    mean: torch.Tensor, logvar: torch.Tensor, samples: torch.Tensor, per_frame: bool = False, centred: bool = False
) -> torch.Tensor:
    """x̂ᵢ = μ + σ / std(S) · Sᵢ, (B, N, F, T, C), std(S) taken over the samples and averaged
    over the window (the paper) or, ``per_frame``, over each frame's tokens only, which keeps a
    causal model's frame estimates free of later frames. ``centred``: x̂ᵢ = μ + σ (Sᵢ - S̄) / std(S)
    per token, so that the samples average to μ with a spread of σ."""
    sigma = torch.exp(0.5 * logvar)[:, None]  # (B, 1, F, T, 1)
    if centred:  # each token's samples standardised: their average is μ and their spread σ exactly
        standard = (samples - samples.mean(dim=1, keepdim=True)) / samples.std(dim=1, keepdim=True).clamp_min(1e-6)
        return mean[:, None] + sigma * standard
    spread = samples.std(dim=1).mean(dim=(2, 3) if per_frame else (1, 2, 3)).clamp_min(1e-6)  # (B, F) | (B,)
    spread = spread[:, None, :, None, None] if per_frame else spread[:, None, None, None, None]
    return mean[:, None] + sigma * samples / spread
