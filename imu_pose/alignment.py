"""Comparing two curves of the same motion recorded or converted separately."""

import numpy as np


def aligned_rmse(a: np.ndarray, b: np.ndarray, max_lag: int) -> tuple[float, int]:
    """Smallest RMSE of ``a[t + lag]`` against ``b[t]`` over integer lags up to ``max_lag``.

    Returns (rmse, lag). The curves may differ in length; only overlapping samples count.
    """
    best = (np.inf, 0)
    for lag in range(-max_lag, max_lag + 1):
        x = a[max(lag, 0) :]
        y = b[max(-lag, 0) :]
        n = min(len(x), len(y))
        if n == 0:
            continue
        rmse = float(np.sqrt(np.mean((x[:n] - y[:n]) ** 2)))
        if rmse < best[0]:
            best = (rmse, lag)
    return best
