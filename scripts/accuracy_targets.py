"""The accuracy issue's target table: the published (fused) estimate's flexion RMSE through the
whole IMU path (`mems`, seed 0) on the people no model of the chain trained on.

    python scripts/accuracy_targets.py run --out reports/targets/shipped [-- --weights W ...]
    python scripts/accuracy_targets.py table reports/targets/shipped [reports/targets/new ...]

``run`` calls ``kneestream evaluate`` once per group (what follows ``--`` is passed to each call:
other weights, their variance calibration); ``table`` prints the targets against each folder's
reports. Groups: Human3.6M S5 (13 actions; walking), CMU 06_01 and 03_01, and running in the
Bandai dataset-2 style group that no model trains on (feminine + youthful).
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


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("run", "table"))
    parser.add_argument("folders", nargs="*", type=Path)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--groups", default=",".join(GROUPS))
    args = parser.parse_args(argv)
    if args.action == "run":
        if args.out is None:
            parser.error("run needs --out")
        run(args.out, extra, args.groups.split(","))
    else:
        print(table(args.folders))


if __name__ == "__main__":
    main()
