"""The serving path: one window of raw tokens in, the samples of its last frame's knee out.

At this model size most of a one-window call is Python and operator overhead, so the path is
traced and frozen with TorchScript, and computes the last frame alone
(``AEPM.last_frame_estimates``; a causal model is required). Tested equal to the evaluation path.
TorchScript is deprecated as of torch 2.13, but on this CPU it is still the fastest way to run
one window (median 2.6 ms against 3.7 ms eager and 4.5 ms for ``torch.export``; ``torch.compile``
is no faster and takes half a minute to start), so its warning is silenced here.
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

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """(1, F, T, C) raw tokens -> (N, C) raw knee-token samples of the last frame."""
        samples = self.model.last_frame_estimates(self.model.normalise(window))  # (1, N, 1, T, C)
        return self.model.denormalise(samples)[0, :, 0, self.model.config.knee_index]


class WindowEstimator:
    """Call it with one (F, T, C) window of raw tokens, oldest frame first."""

    def __init__(self, model: AEPM) -> None:
        config = model.config
        example = torch.zeros(1, config.n_frames, config.n_tokens, config.in_channels)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            self._traced = torch.jit.freeze(torch.jit.trace(_LastFrameKnee(model.eval()), (example,)).eval())
        self.shape = (config.n_frames, config.n_tokens, config.in_channels)

    def __call__(self, window: np.ndarray) -> np.ndarray:
        """(N, C) knee-token samples (rotation vectors, or the paper preset's exp-map)."""
        if window.shape != self.shape:
            raise ValueError(f"a window is {self.shape} tokens, not {window.shape}")
        with torch.no_grad():
            return self._traced(torch.from_numpy(np.ascontiguousarray(window, dtype=np.float32))[None]).numpy()
