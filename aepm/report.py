"""The evaluation report: JSON per DESIGN.md, a Markdown table beside the paper, per-file figures."""

import json
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only
import matplotlib.pyplot as plt
import numpy as np

from aepm.evaluate import TrackEstimate, average
from aepm.paper_results import H36M_S5_MEAN_RMSE_DEG


def build_report(
    results: dict[str, tuple[str, dict]], *, estimator: str, sensors: str, input: str, weights: dict
) -> dict:
    """``results``: path -> (category, scores). Categories average their files, overall the
    categories, unweighted as in the paper."""
    files = {path: {"category": category, **scores} for path, (category, scores) in results.items()}
    categories: dict[str, list[dict]] = {}
    for category, scores in results.values():
        categories.setdefault(category, []).append(scores)
    by_category = {name: average(members) for name, members in sorted(categories.items())}
    return {
        "protocol": "last-frame", "estimator": estimator, "sensors": sensors, "input": input,
        "weights": weights, "files": files, "categories": by_category,
        "overall": average(list(by_category.values())),
    }  # fmt: skip


# What is put beside the paper's figures, like with like: the measure of its published code
# (``Scores``). Only like is set beside like: the paper's figures are in its code's measure (the euler3 frame
# RMS); our flexion RMSE, what a controller feels, is about sqrt(3) larger and has no paper figure.
PAPER_COMPARISONS = (("euler3_frame_rms_deg", "euler3 frame RMS (the paper code's measure)"),)


def markdown_table(report: dict) -> str:
    """Per category: our mean, best and Euler errors beside the paper's mean RMSE where it has one."""
    lines = [
        f"Estimator `{report['estimator']}`, sensors `{report['sensors']}`, input `{report['input']}`, "
        f"last-frame protocol. RMSE in degrees of right-knee flexion; euler3 over the three Grood-Suntay "
        "angles; frame RMS: per frame the RMS of the three Euler errors, averaged over frames (the paper "
        "code's measure).",
        "",
        "| category | frames | mean RMSE | best RMSE | euler3 RMSE | euler3 frame RMS | paper | ±1σ | ±2σ | NLL | z² |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    pairs: dict[str, list[tuple[float, float]]] = {key: [] for key, _ in PAPER_COMPARISONS}
    for name, s in report["categories"].items():
        paper = H36M_S5_MEAN_RMSE_DEG.get(name)
        for key in pairs:
            if paper is not None and s.get(key) is not None:
                pairs[key].append((s[key], paper))
        lines.append(f"| {name} | {s['n_frames']} | {_row(s, '' if paper is None else f'{paper:.2f}')} |")
    o = report["overall"]
    lines.append(f"| **overall** | {o['n_frames']} | {_row(o, '')} |")
    for key, metric in PAPER_COMPARISONS:
        if pairs[key]:
            ours, paper = np.mean([p[0] for p in pairs[key]]), np.mean([p[1] for p in pairs[key]])
            better = sum(a < b for a, b in pairs[key])
            lines += [
                "",
                f"Our {metric} over the {len(pairs[key])} categories the paper reports: ours {ours:.2f}, paper "
                f"{paper:.2f}; ours lower in {better} of {len(pairs[key])}.",
            ]
    if pairs["euler3_frame_rms_deg"]:
        lines += [
            "",
            "The paper's published code scores the knee's three Euler angles, RMS per frame, averaged over "
            "frames: we believe its figures compare with our euler3 frame RMS only (docs/aepm.md). The "
            "flexion RMSE, the angle a controller receives, has no paper figure to set beside it.",
        ]
    return "\n".join(lines) + "\n"


def _row(s: dict, paper: str) -> str:
    return (
        f"{s['mean_rmse_deg']:.2f} | {s['best_rmse_deg']:.2f} | {_number(s['euler3_rmse_deg'])} "
        f"| {_number(s.get('euler3_frame_rms_deg'))} | {paper} | {s['coverage_1sigma']:.2f} "
        f"| {s['coverage_2sigma']:.2f} | {s['nll']:.2f} | {s['mean_z2']:.2f}"
    )


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


def plot_track(estimate: TrackEstimate, rate_hz: float, title: str, path: Path) -> None:
    """Truth, mean, every sample and the ±2σ band over time, like the paper's result figure."""
    time_s = np.arange(len(estimate.truth_deg)) / rate_hz
    figure, axis = plt.subplots(figsize=(11, 3.2))
    axis.fill_between(
        time_s, estimate.mean_deg - 2 * estimate.std_deg, estimate.mean_deg + 2 * estimate.std_deg,
        color="tab:blue", alpha=0.18, lw=0, label="±2σ",
    )  # fmt: skip
    for sample in estimate.samples_deg:
        axis.plot(time_s, sample, color="tab:blue", lw=0.4, alpha=0.35)
    axis.plot(time_s, estimate.mean_deg, color="tab:blue", lw=1.2, label="mean estimate")
    axis.plot(time_s, estimate.truth_deg, color="black", lw=1.0, label="truth")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("right knee flexion (deg)")
    axis.set_title(title, fontsize=9)
    axis.legend(loc="upper right", fontsize=7, ncol=3)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def figure_name(source: str) -> str:
    """A file name for a recording's figure: its path, flattened."""
    parts = Path(source).parts[-2:]
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", "_".join(parts)) + ".png"


def write_report(report: dict, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    out.with_suffix(".md").write_text(markdown_table(report))
