"""Loss weights that balance the right knee's flexion: rare angles weigh more.

Why: the estimate is compressed toward the common angles of the training frames. It is too
flexed where the knee is straight and far too straight in a deep sit or a high step (S5's
sitting down, CMU 03_01's step up). Those angles are rare in the training frames, which are
mostly standing and walking. Under a squared error, an ambiguous window is pulled toward the
common angles. Weighting each frame's error by the inverse square root of how common its true
angle is takes part of that pull off. This is the label-distribution smoothing of Yang et al.,
"Delving into Deep Imbalanced Regression" (ICML 2021): a histogram of the targets, smoothed by a
Gaussian kernel, raised to a negative power.

The weights come from the training frames alone. Every constant is fixed before the lever is
scored (docs/results/levers.md).
"""

from dataclasses import dataclass

import numpy as np

BIN_DEG = 1.0
LOW_DEG, HIGH_DEG = -30.0, 180.0  # past either end an angle counts in the last bin
KERNEL_DEG = 5.0  # the smoothing kernel's sd: neighbouring angles are alike in difficulty
CAP = 5.0  # no frame weighs more than this many times the mean frame (a handful of frames at an angle)
N_BINS = round((HIGH_DEG - LOW_DEG) / BIN_DEG)


@dataclass(frozen=True)
class FlexionBalance:
    """A frame's loss weight as a function of its true flexion; the training frames' mean is one."""

    weights: np.ndarray  # (bins,) weight of each 1-degree bin from LOW_DEG

    @classmethod
    def fit(cls, flexion_deg: np.ndarray, power: float) -> "FlexionBalance":
        """Weights ∝ smoothed density ** -power over ``flexion_deg`` (the training frames), capped
        at CAP times their mean and scaled so that the frames' mean weight is one."""
        if power <= 0:
            raise ValueError("the balance's power must be positive (0 is no balance: do not fit one)")
        bins = _bins(flexion_deg)
        counts = np.bincount(bins, minlength=N_BINS).astype(np.float64)
        offsets = np.arange(-4 * KERNEL_DEG, 4 * KERNEL_DEG + BIN_DEG, BIN_DEG)
        kernel = np.exp(-0.5 * (offsets / KERNEL_DEG) ** 2)
        density = np.convolve(counts, kernel / kernel.sum(), mode="same")
        raw = np.where(density > 0, np.maximum(density, 1e-12) ** -power, 0.0)
        weights = raw / np.mean(raw[bins])
        for _ in range(20):  # capping lowers the mean below one; a few rounds settle it
            weights = np.minimum(weights, CAP)
            weights = weights / np.mean(weights[bins])
        return cls(weights.astype(np.float32))

    def __call__(self, flexion_deg: np.ndarray) -> np.ndarray:
        """Weights of frames at these flexions (any shape)."""
        return self.weights[_bins(flexion_deg)]


def _bins(flexion_deg: np.ndarray) -> np.ndarray:
    index = np.floor((np.asarray(flexion_deg, dtype=np.float64) - LOW_DEG) / BIN_DEG).astype(np.int64)
    return np.clip(index, 0, N_BINS - 1)
