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


def markdown_table(report: dict) -> str:
    """Per category: our mean, best and euler3 RMSE beside the paper's mean RMSE where it has one."""
    lines = [
        f"Estimator `{report['estimator']}`, sensors `{report['sensors']}`, input `{report['input']}`, "
        f"last-frame protocol. RMSE in degrees of right-knee flexion; euler3 over the three Grood-Suntay angles.",
        "",
        "| category | frames | mean RMSE | paper mean RMSE | best RMSE | euler3 RMSE | ±1σ | ±2σ | NLL | z² |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ours_vs_paper, euler3_vs_paper = [], []
    for name, s in report["categories"].items():
        paper = H36M_S5_MEAN_RMSE_DEG.get(name)
        if paper is not None:
            ours_vs_paper.append((s["mean_rmse_deg"], paper))
            if s["euler3_rmse_deg"] is not None:
                euler3_vs_paper.append((s["euler3_rmse_deg"], paper))
        lines.append(
            f"| {name} | {s['n_frames']} | {s['mean_rmse_deg']:.2f} | {'' if paper is None else f'{paper:.2f}'} "
            f"| {s['best_rmse_deg']:.2f} | {_number(s['euler3_rmse_deg'])} | {s['coverage_1sigma']:.2f} "
            f"| {s['coverage_2sigma']:.2f} | {s['nll']:.2f} | {s['mean_z2']:.2f} |"
        )
    o = report["overall"]
    lines.append(
        f"| **overall** | {o['n_frames']} | **{o['mean_rmse_deg']:.2f}** | | {o['best_rmse_deg']:.2f} "
        f"| {_number(o['euler3_rmse_deg'])} | {o['coverage_1sigma']:.2f} | {o['coverage_2sigma']:.2f} "
        f"| {o['nll']:.2f} | {o['mean_z2']:.2f} |"
    )
    for pairs, metric in ((ours_vs_paper, "mean RMSE (flexion)"), (euler3_vs_paper, "euler3 RMSE")):
        if pairs:
            ours, paper = np.mean([p[0] for p in pairs]), np.mean([p[1] for p in pairs])
            better = sum(a < b for a, b in pairs)
            lines += [
                "",
                f"Our {metric} over the {len(pairs)} categories the paper reports: ours {ours:.2f}, paper "
                f"{paper:.2f}; ours lower in {better} of {len(pairs)}.",
            ]
    if euler3_vs_paper:
        lines += [
            "",
            "The paper's code scores the knee's three Euler angles, two of them forced to zero, averaged per "
            'frame: we believe its figures compare with our euler3 RMSE (README, "The AEPM model").',
        ]
    return "\n".join(lines) + "\n"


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
