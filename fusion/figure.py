"""The figure a clinician looks at: truth, AEPM, thigh-only and fused estimates over time with their
±2σ bands, and the stretches where the fused estimate was not ``ok`` shaded."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt
import numpy as np

from fusion.offline import FusedSeries

COLOURS = {"aepm": "tab:blue", "thigh": "tab:orange", "fused": "tab:green"}


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index spans where ``mask`` holds."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2], strict=True))


def plot_fusion(truth_deg: np.ndarray, fused: FusedSeries, rate_hz: float, title: str, path: Path,
                t0_s: float = 0.0, span_s: tuple[float, float] | None = None) -> None:  # fmt: skip
    """``span_s``: the stretch of time to show (default: all)."""
    time_s = t0_s + np.arange(len(truth_deg)) / rate_hz
    figure, axis = plt.subplots(figsize=(12, 3.6))
    for start, end in _spans(fused.status != "ok"):
        label = "not ok (" + "/".join(sorted(set(fused.status[start:end]))) + ")"
        axis.axvspan(time_s[start], time_s[min(end, len(time_s) - 1)], color="0.85", lw=0, label=label)
    for name in ("aepm", "thigh", "fused"):
        series = getattr(fused, name)
        std = np.sqrt(series.var_deg2)
        axis.fill_between(time_s, series.mean_deg - 2 * std, series.mean_deg + 2 * std, color=COLOURS[name],
                          alpha=0.15, lw=0)  # fmt: skip
        axis.plot(time_s, series.mean_deg, color=COLOURS[name], lw=1.6 if name == "fused" else 0.9,
                  label=f"{name} (±2σ band)")  # fmt: skip
    axis.plot(time_s, truth_deg, color="black", lw=1.0, label="truth")
    if span_s is not None:
        axis.set_xlim(*span_s)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("right knee flexion (deg)")
    axis.set_title(title, fontsize=9)
    handles, labels = axis.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    axis.legend(unique.values(), unique.keys(), loc="upper right", fontsize=7, ncol=5)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
