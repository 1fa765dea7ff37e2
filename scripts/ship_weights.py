"""Ship trained runs as ``aepm/weights/<name>.pt`` with its card ``<name>.json``, in two steps.

    python scripts/ship_weights.py ship RUN_DIR [RUN_DIR ...] --preset full [--name NAME] [--fold-reports R.json ...]
    python scripts/ship_weights.py evaluations NAME --angles S5.json [--targets DIR] [--cmu ANGLES.json IMU.json]

``ship`` copies one run's ``best.pt`` (the model config and state dict only: tensors, loadable with
``weights_only=True``), or makes one ensemble file of several runs' (``kneestream ensemble``), and
writes the card: how each member was made (its settings, i.e. the command's flags, data, seed, how
long it trained, its validation figure), the shipping rule that chose it (the section of
docs/results/levers.md, copied at shipping) and the fold figures of its recipe (``--fold-reports``,
the lever runs' fold-score reports). No test person is scored at this step: the rule is on the card
before any figure of them is (the accuracy issue's honest selection).

``evaluations`` then adds the test figures to the card: ``--angles``, ``kneestream evaluate`` of
the shipped file on Human3.6M S5 from the recordings' joint angles (AEPM alone; the paper code's
measure, and the figures tests/test_shipped_weights.py checks the file against); ``--targets``, a
folder of ``scripts/accuracy_targets.py run`` (the published, fused estimate through the IMU path:
S5 per action, CMU 06_01 and 03_01, the held-out Bandai group); ``--cmu``, CMU subjects 3 and 6
from angles and through the front end. Every report must be of the shipped file.
"""

import argparse
import json
import shutil
import statistics
import sys
from pathlib import Path

import torch
from fold_levers import RECIPES, full_command, lever_figures  # scripts/, beside this one

from aepm.ensemble import save_ensemble
from aepm.weights import WEIGHTS_DIR, sha256

ROOT = Path(__file__).resolve().parents[1]
LEVERS_PAGE = ROOT / "docs" / "results" / "levers.md"
RULE_HEADING = "## The shipping rule"


def member_command(run_dir: Path, settings: dict, budget_minutes: float = 0.0) -> str:
    """How the run was made: a recipe of scripts/fold_levers.py on the shipped schedule by its exact
    command (``training/<recipe>-s<seed>``, or a rerun of it in ``training/<recipe>-<tag>-s<seed>``),
    any other by its preset and seed. ``budget_minutes``: the one it ran under (0: none, as the
    runs made before ``--budget-minutes``, which were stopped by the same rule by hand)."""
    name, _, seed = run_dir.name.rpartition("-s")
    # The longest recipe name first: point-gait-cycle-16 is a rerun of point-gait-cycle, not of point.
    recipe = next((r for r in sorted(RECIPES, key=len, reverse=True) if name == r or name.startswith(r + "-")), None)
    if recipe is not None and seed.isdigit() and int(seed) == settings["seed"]:
        flags = full_command(recipe, int(seed))
        at = flags.index("--budget-minutes")
        if budget_minutes:
            flags[at + 1] = f"{budget_minutes:g}"
        else:
            del flags[at : at + 2]
        how = f"python scripts/fold_levers.py full --recipes {recipe} --seeds {seed}, i.e. kneestream train"
        if name != recipe:
            flags[-1] = run_dir.as_posix()
            how = (f"python scripts/fold_levers.py full --recipes {recipe} --seeds {seed}'s command in another "
                   "run dir: kneestream train")  # fmt: skip
        return f"{how} {' '.join(flags)} (resumed across sessions with the same command)"
    return (f"kneestream train --sensors {settings['preset']} --seed {settings['seed']} --run-dir "
            f"{run_dir.as_posix()} (the flags below; resumed across sessions with the same command)")  # fmt: skip


def _member(run_dir: Path) -> dict:
    """One run's record: its flags, seed, schedule, wall time and validation figure, from its
    checkpoint while it has one, else from the summary a finished run keeps in its place."""
    if (run_dir / "checkpoint.pt").exists():
        record = torch.load(run_dir / "checkpoint.pt", weights_only=True)
        settings, state = record["settings"], record["state"]
    else:
        record = json.loads((run_dir / "summary.json").read_text())
        settings, state = record["settings"], record
    flags = {k: v for k, v in settings.items() if k not in ("data_root", "threads", "max_minutes")}
    metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return {
        "run_dir": run_dir.as_posix(),
        "command": member_command(run_dir, settings, state.get("budget_minutes", 0.0)),
        "settings": flags,
        "seed": settings["seed"],
        "epochs_trained": state["epoch"],
        "best_epoch": state["best_epoch"],
        "best_validation_rmse_deg": state["best_rmse_deg"],
        "training_wall_s": state["wall_s"],
        "final_training_windows_per_s": metrics[-1]["windows_per_s"],
        "best_sha256": sha256(run_dir / "best.pt"),
    }


def shipping_rule() -> str:
    """The rule's section of the levers page, as it reads now (its subsections included)."""
    text = LEVERS_PAGE.read_text()
    start = text.index(RULE_HEADING)
    end = text.find("\n## ", start + len(RULE_HEADING))
    return text[start : end if end > 0 else len(text)].strip()


def fold_figures(reports: list[Path]) -> dict:
    """The recipe's fold figure over its lever runs (mean and spread over seeds), and each run's:
    the figures of scripts/fold_levers.py's table."""
    runs = {report.as_posix(): lever_figures(report) for report in reports}
    values = [r["fold figure"] for r in runs.values()]
    return {
        "fold_figure_deg": statistics.mean(values) if values else None,
        "spread_deg": statistics.stdev(values) if len(values) > 1 else None,
        "runs": runs,
    }


def ship(args: argparse.Namespace) -> int:
    name = args.name or args.preset
    members = [_member(run_dir) for run_dir in args.run_dirs]
    if any(m["settings"]["preset"] != args.preset for m in members):
        print(f"a run is not of preset {args.preset}", file=sys.stderr)
        return 2
    for run_dir in args.run_dirs:
        if set(torch.load(run_dir / "best.pt", weights_only=True)) != {"config", "model"}:
            print(f"{run_dir / 'best.pt'} is not a plain weights file", file=sys.stderr)
            return 2
    WEIGHTS_DIR.mkdir(exist_ok=True)
    weights_path = WEIGHTS_DIR / f"{name}.pt"
    if len(args.run_dirs) == 1:
        shutil.copyfile(args.run_dirs[0] / "best.pt", weights_path)
        made = f"a copy of {args.run_dirs[0].as_posix()}/best.pt"
    else:
        save_ensemble([run_dir / "best.pt" for run_dir in args.run_dirs], weights_path)
        made = (
            "kneestream ensemble "
            + " ".join(f"{r.as_posix()}/best.pt" for r in args.run_dirs)
            + (f" --out aepm/weights/{name}.pt")
        )
    held_out = all(m["settings"].get("hold_out_calibration", False) for m in members)
    card = {
        "preset": args.preset,
        "name": name,
        "kind": "model" if len(members) == 1 else f"ensemble of {len(members)} seeds (their samples pooled)",
        "made_by": made,
        "data": "../shared/data, splits in aepm/splits.toml (train split"
        + (" without the calibration subjects" if held_out else "")
        + "; validation for the best epoch)",
        "members": members,
        "training_wall_s_per_model": [m["training_wall_s"] for m in members],
        "shipping_rule": {"page": LEVERS_PAGE.relative_to(ROOT).as_posix(), "text": shipping_rule()},
        "fold_figures": fold_figures(args.fold_reports) if args.fold_reports else None,
        "sha256": sha256(weights_path),
        "size_bytes": weights_path.stat().st_size,
    }
    weights_path.with_suffix(".json").write_text(json.dumps(card, indent=2, ensure_ascii=False) + "\n")
    print(f"aepm/weights/{weights_path.name} ({card['size_bytes']} bytes) and its card; no test person scored yet")
    return 0


def _of_shipped(report: dict, weights_path: Path, what: str, model_alone: bool = False) -> dict:
    """``report`` if it scored ``weights_path``; ``model_alone``: and without the left-knee correction
    (the figures tests/test_shipped_weights.py recomputes from the model alone)."""
    if report["weights"]["sha256"] != sha256(weights_path):
        raise ValueError(f"{what} was made with other weights than {weights_path.name}")
    if model_alone and report.get("left_knee_bias") is not None:
        raise ValueError(f"{what} was made with the left-knee correction: evaluate with --left-knee-bias none")
    return report


def evaluations(args: argparse.Namespace) -> int:
    weights_path = WEIGHTS_DIR / f"{args.name}.pt"
    card_path = weights_path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    preset, flag = card["preset"], f"--weights aepm/weights/{args.name}.pt "
    try:
        angles = _of_shipped(json.loads(args.angles.read_text()), weights_path, str(args.angles), model_alone=True)
        card["evaluation"] = {
            "command": f"kneestream evaluate ../shared/data/h36m/S5 --format h36m --sensors {preset} {flag}"
            "--left-knee-bias none --report REPORT.json",
            "overall": angles["overall"],
            "categories": angles["categories"],
        }
        if args.targets:
            targets = {}
            for report_path in sorted(args.targets.glob("*.json")):
                report = _of_shipped(json.loads(report_path.read_text()), weights_path, str(report_path))
                files = {Path(k).name: v for k, v in report["files"].items()}
                targets[report_path.stem] = {"overall": report["overall"], "categories": report["categories"],
                                             "files": files}  # fmt: skip
            card["targets"] = {
                "command": f"python scripts/accuracy_targets.py run --out DIR -- {flag.strip()} (the published, fused "
                "estimate through the IMU path, mems noise, seed 0)",
                "groups": targets,
            }
        if args.cmu:
            reports = [_of_shipped(json.loads(p.read_text()), weights_path, str(p), model_alone=True) for p in args.cmu]
            card["cmu_evaluation"] = {
                "command": "kneestream evaluate ../shared/data/cmu_bvh/03_01.bvh.gz 03_02.bvh.gz 06_01.bvh.gz --format "
                f"bvh --sensors {preset} {flag}--left-knee-bias none [--input imu --noise mems --seed 0] "
                "--report REPORT.json",
                "angles": {Path(k).name: v for k, v in reports[0]["files"].items()},
                "imu": {Path(k).name: v for k, v in reports[1]["files"].items()},
            }
    except ValueError as error:
        print(f"ship_weights: {error}", file=sys.stderr)
        return 2
    card_path.write_text(json.dumps(card, indent=2, ensure_ascii=False) + "\n")
    print(f"aepm/weights/{card_path.name}: evaluations added")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(usage=__doc__)
    steps = parser.add_subparsers(dest="step", required=True)
    first = steps.add_parser("ship")
    first.add_argument("run_dirs", type=Path, nargs="+")
    first.add_argument("--preset", required=True)
    first.add_argument("--name")
    first.add_argument("--fold-reports", type=Path, nargs="*", help="the recipe's lever runs' fold-score.json")
    first.set_defaults(run=ship)
    second = steps.add_parser("evaluations")
    second.add_argument("name")
    second.add_argument("--angles", type=Path, required=True)
    second.add_argument("--targets", type=Path)
    second.add_argument("--cmu", type=Path, nargs=2)
    second.set_defaults(run=evaluations)
    args = parser.parse_args()
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
