"""The serving path: windows of raw tokens in, the samples of their last frame's knee out.

At this model size most of a one-window call is Python and operator overhead, so the path is
traced and frozen with TorchScript, and computes the last frame alone
(``AEPM.last_frame_estimates``; a causal model is required). Tested equal to the evaluation path.
TorchScript is deprecated as of torch 2.13, but on this CPU it is still the fastest way to run
one window (median 2.6 ms against 3.7 ms eager and 4.5 ms for ``torch.export``; ``torch.compile``
is no faster and takes half a minute to start), so its warning is silenced here. A traced graph
holds its batch size: graphs for 1, 2, 4, ... windows are traced up front (about a second each,
which must not happen while serving), and a batch runs as a sum of those.
"""

import warnings

import numpy as np
import torch
from torch import nn

from aepm.model import AEPM


class _LastFrameKnee(nn.Module):
    def __init__(self, model: AEPM) -> None:
        super().__init__()
        self.model = model

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        """(B, F, T, C) raw tokens -> (B, N, C) raw knee-token samples of the last frame."""
        samples = self.model.last_frame_estimates(self.model.normalise(windows))  # (B, N, 1, T, C)
        return self.model.denormalise(samples)[:, :, 0, self.model.config.knee_index]


class WindowEstimator:
    """Call it with one (F, T, C) window of raw tokens, oldest frame first, or ``batch`` with several."""

    def __init__(self, model: AEPM, max_windows: int = 1) -> None:
        """``max_windows``: the most windows one pass should take (the devices served)."""
        config = model.config
        module = _LastFrameKnee(model.eval())
        self.shape = (config.n_frames, config.n_tokens, config.in_channels)
        self._traced: dict[int, torch.jit.ScriptModule] = {}
        size = 1
        while size <= max(max_windows, 1):
            example = torch.zeros(size, *self.shape)
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                self._traced[size] = torch.jit.freeze(torch.jit.trace(module, (example,)).eval())
            size *= 2

    def __call__(self, window: np.ndarray) -> np.ndarray:
        """(N, C) knee-token samples (rotation vectors, or the paper preset's exp-map)."""
        return self.batch(window[None])[0]

    def batch(self, windows: np.ndarray) -> np.ndarray:
        """(B, F, T, C) windows -> (B, N, C) knee-token samples, in one forward pass."""
        if windows.shape[1:] != self.shape:
            raise ValueError(f"a window is {self.shape} tokens, not {windows.shape[1:]}")
        inputs = torch.from_numpy(np.ascontiguousarray(windows, dtype=np.float32))
        parts, start = [], 0
        with torch.no_grad():
            for size in sorted(self._traced, reverse=True):  # the largest graphs first
                while len(windows) - start >= size:
                    parts.append(self._traced[size](inputs[start : start + size]).numpy())
                    start += size
        return np.concatenate(parts)
