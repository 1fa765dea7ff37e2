"""The serving path: windows of raw tokens in, the samples of their last frame's knee out.

At this model size most of a one-window call is operator overhead, so whole windows run in ONNX
Runtime (exported from the model once, at start-up, in a few seconds) and compute the last frame
alone (``AEPM.last_frame_estimates``; a causal model is required). On this 2-core CPU, one
thread, one window: 2.1 ms against 2.6 ms TorchScript (deprecated as of torch 2.13), 3.7 ms
eager and 4.5 ms ``torch.export``; ``torch.compile`` is no faster and takes half a minute to
start. A stream can do better still: with causal temporal attention nothing of a window's first
F-1 frames depends on its last, so :meth:`WindowEstimator.prefixes` computes them while the last
frame is awaited, and :meth:`WindowEstimator.next_frames` finishes the window from that frame
alone, in one compiled pass (``aepm.next_frame``: 0.2 ms against ONNX Runtime's 0.45). All three
are tested equal to the evaluation path; each takes any batch size.
"""

import io
import warnings

import numpy as np
import onnxruntime
import torch
from torch import nn

from aepm.ensemble import AEPMEnsemble
from aepm.model import AEPM
from aepm.next_frame import NextFrameStep


class _LastFrameKnee(nn.Module):
    def __init__(self, model: AEPM) -> None:
        super().__init__()
        self.model = model

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        """(B, F, T, C) raw tokens -> (B, N, C) raw knee-token samples of the last frame."""
        samples = self.model.last_frame_estimates(self.model.normalise(windows))  # (B, N, 1, T, C)
        return self.model.denormalise(samples)[:, :, 0, self.model.config.knee_index]


class _PrefixCache(nn.Module):
    def __init__(self, model: AEPM) -> None:
        super().__init__()
        self.model = model

    def forward(self, prefixes: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(B, F-1, T, C) raw tokens -> the temporal blocks' keys and values (``encode_prefix``)."""
        return tuple(self.model.encode_prefix(self.model.normalise(prefixes)))


def onnx_session(module: nn.Module, examples: tuple[torch.Tensor, ...], inputs: dict[str, str],
                 outputs: dict[str, str]) -> onnxruntime.InferenceSession:  # fmt: skip
    """``module`` exported to ONNX and loaded in ONNX Runtime on one thread. ``inputs`` and
    ``outputs`` name them, in order, each with the name of its first axis, of any size."""
    buffer = io.BytesIO()
    axes = {name: {0: axis} for name, axis in (inputs | outputs).items()}
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript-based exporter's deprecation notice
        torch.onnx.export(module.eval(), examples, buffer, input_names=list(inputs), output_names=list(outputs),
                          dynamic_axes=axes, dynamo=False, opset_version=17)  # fmt: skip
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1  # a few windows: threads only add waits
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    options.log_severity_level = 3
    return onnxruntime.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])


class Prefix:
    """What :meth:`WindowEstimator.prefixes` computed of one window's first F-1 frames (of a span
    model: of the span-1 latest, all its next frame needs)."""

    def __init__(self, keys: np.ndarray, values: np.ndarray) -> None:
        self.keys, self.values = keys, values  # per layer, token and head, each (L, T, heads, frames, D/heads)


class WindowEstimator:
    """Call it with one (F, T, C) window of raw tokens, oldest frame first, or ``batch`` with several."""

    def __init__(self, model: AEPM) -> None:
        config = model.config
        self.shape = (config.n_frames, config.n_tokens, config.in_channels)
        # A span model's frames are each computed once: a stream's next frame needs the cache of
        # the span-1 frames before it, which the frame before returns (``stream_frames``).
        self.streams = bool(config.temporal_span)
        self._kept_frames = config.temporal_span - 1 if self.streams else config.n_frames - 1
        window = torch.zeros(2, *self.shape)
        self._window = onnx_session(_LastFrameKnee(model), (window,), {"windows": "windows"}, {"samples": "windows"})
        # the cache's first axis is B·T, a sequence per window and token
        cache_names = {f"cache{i}": "sequences" for i in range(2 * model.config.depth)}
        self._prefix = onnx_session(_PrefixCache(model), (window[:, :-1],), {"prefixes": "windows"}, cache_names)
        self._next = NextFrameStep(model)
        # compiled now (or loaded from numba's cache), not on a stream's first frame
        heads, head_dim = config.n_heads, config.embed_dim // config.n_heads
        cache_shape = (config.depth, config.n_tokens, heads, self._kept_frames, head_dim)
        self._next(window[:1, -1].numpy(), np.zeros(cache_shape, np.float32), np.zeros(cache_shape, np.float32))

    def __call__(self, window: np.ndarray) -> np.ndarray:
        """(N, C) knee-token samples (rotation vectors, or the paper preset's exp-map)."""
        return self.batch(window[None])[0]

    def batch(self, windows: np.ndarray) -> np.ndarray:
        """(B, F, T, C) windows -> (B, N, C) knee-token samples, in one forward pass."""
        if windows.shape[1:] != self.shape:
            raise ValueError(f"a window is {self.shape} tokens, not {windows.shape[1:]}")
        return self._window.run(None, {"windows": np.ascontiguousarray(windows, dtype=np.float32)})[0]

    def prefixes(self, prefixes: np.ndarray) -> list[Prefix]:
        """(B, F-1, T, C) the first frames of the windows to come -> what ``next_frames`` needs of
        them: a stream computes it while it waits for the windows' last frames."""
        shape = (self.shape[0] - 1, *self.shape[1:])
        if prefixes.shape[1:] != shape:
            raise ValueError(f"a window's prefix is {shape} tokens, not {prefixes.shape[1:]}")
        cache = self._prefix.run(None, {"prefixes": np.ascontiguousarray(prefixes, dtype=np.float32)})
        keys, values = (np.stack(cache[first::2])[:, :, :, -self._kept_frames :] for first in (0, 1))
        return self._split(keys, values, len(prefixes))  # each (L, B·T, heads, frames, D/heads)

    def _split(self, keys: np.ndarray, values: np.ndarray, n_windows: int) -> list[Prefix]:
        n_tokens = self.shape[1]  # the B·T axis window-major; each window's made contiguous once, here
        rows = [slice(i * n_tokens, (i + 1) * n_tokens) for i in range(n_windows)]
        return [Prefix(np.ascontiguousarray(keys[:, r]), np.ascontiguousarray(values[:, r])) for r in rows]

    def next_frames(self, frames: np.ndarray, prefixes: list[Prefix]) -> np.ndarray:
        """(B, T, C) the windows' last frames and their ``prefixes`` -> (B, N, C) knee-token samples,
        as ``batch`` of the whole windows, at a fraction of its cost."""
        return self._run_next(frames, prefixes)[0]

    def stream_frames(self, frames: np.ndarray, prefixes: list[Prefix]) -> tuple[np.ndarray, list[Prefix]]:
        """A span model's ``next_frames``, and for each window the ``Prefix`` of the window one frame
        on, for its stream's next frame: nothing is computed twice."""
        if not self.streams:
            raise ValueError("streaming one frame at a time needs a span model")
        samples, keys, values, new_keys, new_values = self._run_next(frames, prefixes)
        # the span-1 latest frames: the oldest falls out, this one comes in
        keys = np.concatenate([keys, new_keys[:, :, :, None]], axis=3)[:, :, :, -self._kept_frames :]
        values = np.concatenate([values, new_values[:, :, :, None]], axis=3)[:, :, :, -self._kept_frames :]
        return samples, self._split(keys, values, len(frames))

    def _run_next(self, frames: np.ndarray, prefixes: list[Prefix]) -> tuple[np.ndarray, ...]:
        """-> the samples, the prefixes' keys and values together (L, B·T, heads, frames, D/heads), and
        the frames' own (L, B·T, heads, D/heads)."""
        if frames.shape[1:] != self.shape[1:] or len(frames) != len(prefixes):
            raise ValueError(f"one frame of {self.shape[1:]} tokens per prefix, not {frames.shape}")
        if len(prefixes) == 1:  # one device: nothing to gather
            keys, values = prefixes[0].keys, prefixes[0].values
        else:
            keys = np.concatenate([p.keys for p in prefixes], axis=1)
            values = np.concatenate([p.values for p in prefixes], axis=1)
        samples, new_keys, new_values = self._next(frames, keys, values)
        return samples, keys, values, new_keys, new_values


class EnsemblePrefix:
    """The members' ``Prefix`` of one window, in member order."""

    def __init__(self, members: list[Prefix]) -> None:
        self.members = members


class EnsembleEstimator:
    """``WindowEstimator``'s calls over an ensemble's members: each member's serving path, their
    (B, N, C) samples pooled to (B, K·N, C), as ``estimate_track`` pools them. Its cost is the
    members' together."""

    def __init__(self, ensemble: AEPMEnsemble) -> None:
        self.members = [WindowEstimator(m) for m in ensemble.members]
        self.shape, self.streams = self.members[0].shape, self.members[0].streams

    def __call__(self, window: np.ndarray) -> np.ndarray:
        return self.batch(window[None])[0]

    def batch(self, windows: np.ndarray) -> np.ndarray:
        return np.concatenate([m.batch(windows) for m in self.members], axis=1)

    def prefixes(self, prefixes: np.ndarray) -> list[EnsemblePrefix]:
        per_member = [m.prefixes(prefixes) for m in self.members]  # K lists of B
        return [EnsemblePrefix(list(window)) for window in zip(*per_member, strict=True)]

    def next_frames(self, frames: np.ndarray, prefixes: list[EnsemblePrefix]) -> np.ndarray:
        parts = [m.next_frames(frames, [p.members[k] for p in prefixes]) for k, m in enumerate(self.members)]
        return np.concatenate(parts, axis=1)

    def stream_frames(
        self, frames: np.ndarray, prefixes: list[EnsemblePrefix]
    ) -> tuple[np.ndarray, list[EnsemblePrefix]]:
        parts = [m.stream_frames(frames, [p.members[k] for p in prefixes]) for k, m in enumerate(self.members)]
        following = [EnsemblePrefix(list(window)) for window in zip(*(after for _, after in parts), strict=True)]
        return np.concatenate([samples for samples, _ in parts], axis=1), following


def serving_estimator(model: AEPM | AEPMEnsemble) -> WindowEstimator | EnsembleEstimator:
    """The serving path of a model, or of an ensemble's members together."""
    return EnsembleEstimator(model) if isinstance(model, AEPMEnsemble) else WindowEstimator(model)


# What the service holds of either kind, one model or an ensemble.
KneeEstimator = WindowEstimator | EnsembleEstimator
AnyPrefix = Prefix | EnsemblePrefix
