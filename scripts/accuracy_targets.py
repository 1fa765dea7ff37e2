"""The accuracy issue's target table: the published (fused) estimate's flexion RMSE through the
whole IMU path (`mems`, seed 0) on the people no model of the chain trained on.

    python scripts/accuracy_targets.py run --out reports/targets/shipped [-- --weights W ...]
    python scripts/accuracy_targets.py table reports/targets/shipped [reports/targets/new ...]
    python scripts/accuracy_targets.py groups reports/targets/shipped [reports/targets/new ...]

``run`` calls ``kneestream evaluate`` once per group (what follows ``--`` is passed to each call:
other weights, their variance calibration); ``table`` prints the targets against each folder's
reports; ``groups`` every category of every group beside each other. Groups: Human3.6M S5 (13
actions; walking), CMU 06_01 and 03_01, and running in the Bandai dataset-2 style group that no
model trains on (feminine + youthful).
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path("../shared/data")
BANDAI2_HELD_OUT = sorted(
    p.relative_to(ROOT / DATA)
    for style in ("feminine", "youthful")
    for p in (ROOT / DATA / "bandai2").glob(f"*_run_{style}_*")
)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "s5": ([str(DATA / "h36m" / "S5")], ["--format", "h36m"]),
    "cmu-06_01": ([str(DATA / "cmu_bvh" / "06_01.bvh.gz")], ["--format", "bvh"]),
    "cmu-03_01": ([str(DATA / "cmu_bvh" / "03_01.bvh.gz")], ["--format", "bvh"]),
    "bandai2-running": ([str(DATA / p) for p in BANDAI2_HELD_OUT], ["--format", "bvh", "--rig", "bandai1"]),
}
COMMON = ["--sensors", "full", "--input", "imu", "--noise", "mems", "--seed", "0", "--estimator", "fused"]
# (label, group, figure, target deg): "overall" is the mean over the group's categories
TARGETS = [
    ("S5, 13 actions", "s5", "overall", 10.0),
    ("S5 walking", "s5", "walking", 4.5),
    ("CMU 06_01", "cmu-06_01", "overall", 5.0),
    ("CMU 03_01", "cmu-03_01", "overall", 18.0),
    ("Bandai2 held-out running", "bandai2-running", "overall", 10.0),
]


def run(out: Path, extra: list[str], groups: list[str]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for group in groups:
        files, format_args = GROUPS[group]
        report = out / f"{group}.json"
        command = [sys.executable, "-m", "service.cli", "evaluate", *files, *format_args, *COMMON, *extra]
        subprocess.run([*command, "--report", str(report)], check=True, cwd=ROOT)


def _figure(report: dict, figure: str) -> float:
    if figure == "overall":
        return report["overall"]["mean_rmse_deg"]
    return report["categories"][figure]["mean_rmse_deg"]


def table(folders: list[Path]) -> str:
    lines = ["| target | bar | " + " | ".join(f.name for f in folders) + " |", "|---|---:|" + "---:|" * len(folders)]
    for label, group, figure, bar in TARGETS:
        cells = []
        for folder in folders:
            path = folder / f"{group}.json"
            cells.append(f"{_figure(json.loads(path.read_text()), figure):.2f}" if path.exists() else "–")
        lines.append(f"| {label} | ≤ {bar:.1f} | " + " | ".join(cells) + " |")
    for folder in folders:
        path = folder / "s5.json"
        if path.exists():
            overall = json.loads(path.read_text())["overall"]
            lines.append(
                f"\n{folder.name}: S5 fused ±1σ {overall['coverage_1sigma']:.2f}, ±2σ {overall['coverage_2sigma']:.2f}"
            )
    return "\n".join(lines)


def per_group_table(folders: list[Path]) -> str:
    """Every category of every group (S5 per action, the CMU takes, the Bandai group's), one column
    per folder: flexion RMSE and the ±2σ coverage of the published estimate."""
    reports = {f: {g: json.loads((f / f"{g}.json").read_text()) for g in GROUPS if (f / f"{g}.json").exists()}
               for f in folders}  # fmt: skip
    header = " | ".join(f"{f.name} RMSE | ±2σ" for f in folders)
    lines = [f"| group | category | {header} |", "|---|---|" + "---:|---:|" * len(folders)]
    for group in GROUPS:
        categories = next((r[group]["categories"] for r in reports.values() if group in r), {})
        for category in [*categories, "overall"]:
            cells = []
            for folder in folders:
                report = reports[folder].get(group)
                row = None if report is None else (report["overall"] if category == "overall"
                                                   else report["categories"].get(category))  # fmt: skip
                cells += ["–", "–"] if row is None else [f"{row['mean_rmse_deg']:.2f}", f"{row['coverage_2sigma']:.2f}"]
            name = f"**{category}**" if category == "overall" else category
            lines.append(f"| {group} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("run", "table", "groups"))
    parser.add_argument("folders", nargs="*", type=Path)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--groups", default=",".join(GROUPS))
    args = parser.parse_args(argv)
    if args.action == "run":
        if args.out is None:
            parser.error("run needs --out")
        run(args.out, extra, args.groups.split(","))
    elif args.action == "table":
        print(table(args.folders))
    else:
        print(per_group_table(args.folders))


if __name__ == "__main__":
    main()
