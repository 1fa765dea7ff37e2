"""Compiled (numba) layers of the serving path's small networks, on (rows, width) float32 arrays.

At the sizes the service runs (a frame's sixteen tokens, one thigh window) a library's operator
costs more in dispatch than in arithmetic; these are called from compiled code (``aepm.next_frame``,
``fusion.thigh``) and tested through it against torch's layers.
"""

import math

import numba
import numpy as np
import torch

# LLVM's fast-math flags, but those that assume no NaN or infinity: reassociation lets the loops'
# sums vectorise; a NaN in must still come out as one, for the service to reject it.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}


@numba.njit(cache=True, fastmath=FASTMATH)
def layer_norm(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, eps: float) -> np.ndarray:
    """(rows, D) -> (rows, D), each row normalised."""
    out = np.empty_like(x)
    width = x.shape[1]
    for i in range(x.shape[0]):
        mean = 0.0
        for k in range(width):
            mean += x[i, k]
        mean /= width
        var = 0.0
        for k in range(width):
            var += (x[i, k] - mean) ** 2
        scale = 1.0 / math.sqrt(var / width + eps)
        for k in range(width):
            out[i, k] = (x[i, k] - mean) * scale * weight[k] + bias[k]
    return out


@numba.njit(cache=True, fastmath=FASTMATH)
def gelu(x: np.ndarray) -> np.ndarray:
    """torch's exact GELU, x·(1 + erf(x/√2))/2, elementwise on (rows, width). erf is Abramowitz and
    Stegun's 7.1.26 (error under 1.5e-7, float32's rounding): a third of ``math.erf``'s cost, and
    the step's largest part was its 14,000 erfs."""
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        for k in range(x.shape[1]):
            v = x[i, k]
            z = abs(v) * np.float32(0.70710677)
            t = np.float32(1.0) / (np.float32(1.0) + np.float32(0.3275911) * z)
            poly = ((((np.float32(1.061405429) * t - np.float32(1.453152027)) * t + np.float32(1.421413741)) * t
                     - np.float32(0.284496736)) * t + np.float32(0.254829592)) * t  # fmt: skip
            erf = np.float32(1.0) - poly * math.exp(-z * z)
            out[i, k] = np.float32(0.5) * v * (np.float32(1.0) + (erf if v >= 0 else -erf))
    return out


@numba.njit(cache=True, fastmath=FASTMATH)
def linear(x: np.ndarray, weight_t: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """(rows, in) @ (in, out) + (out,): ``weight_t`` is nn.Linear's weight transposed."""
    return np.dot(x, weight_t) + bias


def float32_array(tensor: torch.Tensor) -> np.ndarray:
    """A model's tensor as the kernels read it: a C-contiguous float32 copy, detached."""
    return np.ascontiguousarray(tensor.detach().numpy(), dtype=np.float32)
