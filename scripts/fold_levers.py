"""The levers of the accuracy issue on the leave-people-out folds: train each recipe per fold and
seed with a short fixed schedule, score it on the fold's people, and print the lever table.

    python scripts/fold_levers.py run [--recipes A,B] [--folds 0] [--seeds 0,1,2]   # resumes
    python scripts/fold_levers.py run --recipes more-people --serving symmetry-10   # a serving lever
    python scripts/fold_levers.py ensemble --recipes point --seeds 0,1,2 [--serving symmetry-10]
    python scripts/fold_levers.py table [--folds 0]                                 # markdown
    python scripts/fold_levers.py rule [--folds 0]      # the shipping rule applied to the runs there are
    python scripts/fold_levers.py rule --folds 0,1,2 --serving-folds 0,1   # serving judged on folds 0, 1
    python scripts/fold_levers.py full --recipes R --seeds 0,1   # the chosen recipe, shipped schedule

A run's folder is ``training/levers/<recipe>-f<fold>-s<seed>/``: the trainer's checkpoint (until the
run is finished), metrics, summary, and ``fold-score.json``; a serving lever (the same model,
served otherwise) adds ``fold-score-<lever>.json``. An ensemble of a recipe's seeds (their mean
estimates averaged, as ``kneestream ensemble`` serves them) is scored into
``training/levers/ensembles/<recipe>-f<fold>-s<seeds>/``. ``full`` trains the recipe the rule chose on
the shipped schedule with every fold's people, into ``training/<recipe>-s<seed>/`` (resumes; scores
nothing). Nothing here reads a test person.
"""

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEVERS = Path("training") / "levers"  # from the repository root, where every command runs

# The short schedule every lever is compared on: 6 epochs of 65,536 windows, best-of-N from the
# 5th, the calibration subjects out (as every shipped model), one thread. A span model of the
# shipped `full-stream` shape unless the recipe says otherwise.
SCHEDULE = ["--sensors", "full", "--epochs", "6", "--stage-two-epoch", "4", "--patience", "99",
            "--windows-per-epoch", "65536", "--hold-out-calibration", "--threads", "1"]  # fmt: skip
SPAN_7 = ["--temporal-span", "7", "--sequence-frames", "32", "--batch-size", "64"]
# Sequences of 96 frames give 40 windows each: 16 a step keeps about the frames of a step of SPAN_7.
GAIT_CYCLE = ["--temporal-span", "15", "--window-frames", "57", "--sequence-frames", "96", "--batch-size", "16",
              "--windows-per-epoch", "81920"]  # fmt: skip
# The recipe that ships (docs/results/levers.md, "The three together"), and the base of the levers on it.
COMBINED = [*GAIT_CYCLE, "--point-estimate", "--embed-dim", "48", "--mirror", "0.5", "--perturb-scale", "4"]
RECIPES: dict[str, tuple[str, list[str]]] = {
    "shipped-data": ("the shipped full-stream recipe on the shipped folders", [*SPAN_7, "--datasets", "shipped"]),
    "more-people": ("+ cmu_amc and bandai2 (the default folders)", SPAN_7),
    "gait-cycle": ("+ more people, 57-frame context (1.1 s, span 15)", GAIT_CYCLE),
    "point": ("+ more people, μ trained for accuracy, σ² by likelihood", [*SPAN_7, "--point-estimate"]),
    # The two levers ahead on fold 0 together (docs/results/levers.md).
    "point-gait-cycle": ("+ more people, point estimate, 57-frame context", [*GAIT_CYCLE, "--point-estimate"]),
    # On the recipe kept over three folds: each frame's error weighed by how rare its true flexion is
    # in the training frames (aepm/flexion_balance.py), against the estimate's pull toward common angles.
    "point-gait-cycle-balanced": (
        "point-gait-cycle, each frame's error weighed by its flexion's rarity (power 0.5)",
        [*GAIT_CYCLE, "--point-estimate", "--flexion-balance", "0.5"],
    ),
    # Half the windows mirrored left for right (aepm/mirror.py): every person's sits and strides
    # taught from either leg, as a new wearer's asymmetries may fall either way.
    "point-gait-cycle-mirrored": (
        "point-gait-cycle, half the windows mirrored left for right",
        [*GAIT_CYCLE, "--point-estimate", "--mirror", "0.5"],
    ),
    # A wider model (AEPMConfig.embed_dim 48 against 32, the same two heads): whether the error on
    # new people is the model's reach. About 1.6x the training time a step and 0.8 MB a model.
    "point-gait-cycle-wide": (
        "point-gait-cycle, 48 features a token against 32",
        [*GAIT_CYCLE, "--point-estimate", "--embed-dim", "48"],
    ),
    # The IMU-like input errors up to twice as large again (each window's factor from [0, 4] against
    # [0, 2]): training without them was 2.7 deg worse on fold 0, so they may stand in for the
    # differences between people's segments that the calibration does not take off.
    "point-gait-cycle-perturb-4": (
        "point-gait-cycle, input errors up to 4 times the mems profile against 2",
        [*GAIT_CYCLE, "--point-estimate", "--perturb-scale", "4"],
    ),
    # The three changes that each gained 0.3-0.45 on fold 0 under their standard errors, together.
    # Chosen on fold 0, so it is judged on folds 1 and 2 only (docs/results/levers.md).
    "point-gait-cycle-combined": (
        "point-gait-cycle, wider, half the windows mirrored, input errors up to 4 times",
        COMBINED,
    ),
    # On the recipe kept over folds 1 and 2: windows drawn so that each person's share of an epoch
    # grows as the square root of their data, not in proportion (aepm/person_balance.py): one Bandai
    # actor is 42 % of fold 1's training frames.
    "point-gait-cycle-combined-people": (
        "point-gait-cycle-combined, each person's share of the windows ∝ the square root of their data",
        [*COMBINED, "--person-balance", "0.5"],
    ),
    # The sensor presets train on IMU-like input errors (aepm/perturbation.py); a model that learns
    # to distrust its inputs shrinks its estimates toward the training mean, which is what the fold
    # people show (the estimate's 5th percentile 17-23 deg where the truth's is 2-12).
    "no-perturb": ("+ more people, inputs without IMU-like errors", [*SPAN_7, "--no-perturb"]),
}


# Levers of the serving path, scored on a recipe's trained models (no training of their own).
SERVING: dict[str, tuple[str, list[str]]] = {
    "symmetry-10": ("left knee as the bias reference, symmetry, tau 10 s", ["--left-knee-bias", "symmetry"]),
    "mirror-10": ("left knee as the bias reference, mirrored model, tau 10 s", ["--left-knee-bias", "mirror"]),
    "symmetry-10-median": (
        "symmetry, tau 10 s, from the samples' median",
        ["--left-knee-bias", "symmetry", "--median"],
    ),
    # Its time constant, from the median (the lever kept above): a faster or a slower slow mean.
    "symmetry-5-median": (
        "symmetry, tau 5 s, from the samples' median",
        ["--left-knee-bias", "symmetry", "--bias-tau-s", "5", "--median"],
    ),
    "symmetry-20-median": (
        "symmetry, tau 20 s, from the samples' median",
        ["--left-knee-bias", "symmetry", "--bias-tau-s", "20", "--median"],
    ),
    "symmetry-10-range": (
        "symmetry, tau 10 s, then the range map fitted on the calibration people",
        ["--left-knee-bias", "symmetry", "--fit-range"],
    ),
    # Not a lever: the same model scored on the frames the gait-cycle model scores (its 57-frame
    # window leaves out the first 56 of every file), so that the two compare on the same frames.
    "from-56": ("scored from frame 56 on, as gait-cycle is", ["--first-frame", "56"]),
    "from-56-symmetry-10": (
        "scored from frame 56 on, symmetry, tau 10 s",
        ["--first-frame", "56", "--left-knee-bias", "symmetry"],
    ),
}


FOLD_FIGURE_DATASETS = ("h36m", "cmu_bvh", "cmu_amc")


def run_dir(recipe: str, fold: int, seed: int) -> Path:
    return LEVERS / f"{recipe}-f{fold}-s{seed}"


EPOCHS = int(SCHEDULE[SCHEDULE.index("--epochs") + 1])


def _finished(folder: Path) -> bool:
    summary = folder / "summary.json"
    return summary.exists() and json.loads(summary.read_text())["epoch"] >= EPOCHS


def run(recipes: list[str], folds: list[int], seeds: list[int], serving: list[str]) -> None:
    kneestream = [sys.executable, "-m", "service.cli"]
    for seed in seeds:
        for fold in folds:
            for recipe in recipes:
                folder = run_dir(recipe, fold, seed)
                if not _finished(ROOT / folder):
                    args = [*SCHEDULE, *RECIPES[recipe][1], "--leave-out-fold", str(fold), "--seed", str(seed)]
                    subprocess.run([*kneestream, "train", *args, "--run-dir", str(folder)], check=True, cwd=ROOT)
                _score(folder, [folder / "best.pt"], fold, serving)
                (ROOT / folder / "checkpoint.pt").unlink(missing_ok=True)  # finished: summary, metrics, best.pt stay


# The shipped schedule (docs/training.md): 16 epochs of four times the short schedule's windows,
# best-of-N from the 11th, early stop after 8 epochs without a better one; every fold's people.
FULL_EPOCHS = ["--epochs", "16", "--stage-two-epoch", "10", "--patience", "8"]
# The 3 h a model: the rule the earlier shipped runs were stopped by by hand (levers.md).
BUDGET = ["--budget-minutes", "180"]


def full_command(recipe: str, seed: int) -> list[str]:
    """``kneestream train`` flags of a recipe on the shipped schedule, all folds' people together."""
    args = [*SCHEDULE, *RECIPES[recipe][1]]
    for flag in ("--epochs", "--stage-two-epoch", "--patience"):
        at = args.index(flag)
        del args[at : at + 2]
    windows = [int(args[i + 1]) for i, a in enumerate(args) if a == "--windows-per-epoch"][-1]  # the recipe's last
    while "--windows-per-epoch" in args:
        at = args.index("--windows-per-epoch")
        del args[at : at + 2]
    return [*args, *FULL_EPOCHS, *BUDGET, "--windows-per-epoch", str(4 * windows), "--seed", str(seed),
            "--run-dir", str(Path("training") / f"{recipe}-s{seed}")]  # fmt: skip


def full(recipes: list[str], seeds: list[int]) -> None:
    """Train each recipe's seeds on the shipped schedule (resumes); nothing is scored here."""
    for recipe in recipes:
        for seed in seeds:
            subprocess.run([sys.executable, "-m", "service.cli", "train", *full_command(recipe, seed)],
                           check=True, cwd=ROOT)  # fmt: skip


def _score(folder: Path, weights: list[Path], fold: int, serving: list[str]) -> None:
    """``fold-score.json`` of the models (an ensemble if several) in ``folder``, and one per serving
    lever; reports already there are kept."""
    score = [sys.executable, "-m", "service.cli", "fold-score", "--weights", *map(str, weights), "--fold", str(fold)]
    for lever, extra in [("", []), *((f"-{name}", SERVING[name][1]) for name in serving)]:
        report = folder / f"fold-score{lever}.json"
        if not (ROOT / report).exists():
            subprocess.run([*score, *extra, "--report", str(report)], check=True, cwd=ROOT)


def ensemble(recipes: list[str], folds: list[int], seeds: list[int], serving: list[str]) -> None:
    for fold in folds:
        for recipe in recipes:
            members = [run_dir(recipe, fold, seed) / "best.pt" for seed in seeds]
            if missing := [str(m) for m in members if not (ROOT / m).exists()]:
                raise SystemExit(f"fold_levers: no trained member {', '.join(missing)}")
            _score(LEVERS / "ensembles" / f"{recipe}-f{fold}-s{''.join(map(str, seeds))}", members, fold, serving)


def lever_figures(report: Path) -> dict[str, float]:
    datasets = json.loads(report.read_text())["datasets"]
    figures = {f"{d} mean": e["mean_over_categories_deg"] for d, e in datasets.items()}
    figures.update({f"{d} walking": e["walking_deg"] for d, e in datasets.items() if "walking_deg" in e})
    figures.update({f"{d} running": e["running_deg"] for d, e in datasets.items() if "running_deg" in e})
    # the shipping rule's figure (docs/results/levers.md): the mean of the three datasets' means
    if all(f"{d} mean" in figures for d in FOLD_FIGURE_DATASETS):
        figures["fold figure"] = statistics.mean(figures[f"{d} mean"] for d in FOLD_FIGURE_DATASETS)
    return figures


def table(folds: list[int]) -> str:
    lines = []
    for fold in folds:
        rows: dict[str, list[dict[str, float]]] = {}
        for recipe, (what, _) in RECIPES.items():
            for lever, (served, _) in [("", ("", [])), *((f"-{name}", SERVING[name]) for name in SERVING)]:
                reports = sorted((ROOT / LEVERS).glob(f"{recipe}-f{fold}-s*/fold-score{lever}.json"))
                if reports:
                    name = f"{recipe}{lever}: {what}{', ' + served if served else ''}"
                    rows[name] = [lever_figures(r) for r in reports]
                for report in sorted((ROOT / LEVERS / "ensembles").glob(f"{recipe}-f{fold}-s*/fold-score{lever}.json")):
                    seeds = report.parent.name.rsplit("-s", 1)[1]
                    name = f"{recipe}{lever}, ensemble of seeds {', '.join(seeds)}"
                    rows[f"{name}: {what}{', ' + served if served else ''}"] = [lever_figures(report)]
        if not rows:
            continue
        columns = sorted({c for runs in rows.values() for figures in runs for c in figures} - {"fold figure"})
        columns.insert(0, "fold figure")
        lines += [f"Fold {fold} (flexion RMSE deg, mean ± sd over seeds, seeds in brackets):", "",
                  "| recipe | " + " | ".join(columns) + " |", "|---|" + "---:|" * len(columns)]  # fmt: skip
        for recipe, runs in rows.items():
            cells = []
            for column in columns:
                values = [f[column] for f in runs if column in f]
                spread = f" ± {statistics.stdev(values):.2f}" if len(values) > 1 else ""
                cells.append(f"{statistics.mean(values):.2f}{spread} ({len(values)})" if values else "–")
            lines.append(f"| {recipe} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


# The shipping rule's comparisons (docs/results/levers.md): each training change against its base
# recipe, on the same frames (a 57-frame model scores from frame 56: a 25-frame base's from-56
# reports). The changes on the recipe kept over three folds are judged against it.
BASE_RECIPE = "more-people"
RULE_CANDIDATES = {
    "point": (BASE_RECIPE, ""), "gait-cycle": (BASE_RECIPE, "-from-56"), "point-gait-cycle": (BASE_RECIPE, "-from-56"),
    "point-gait-cycle-balanced": ("point-gait-cycle", ""),
    "point-gait-cycle-mirrored": ("point-gait-cycle", ""),
    "point-gait-cycle-wide": ("point-gait-cycle", ""),
    "point-gait-cycle-perturb-4": ("point-gait-cycle", ""),
    "point-gait-cycle-combined": ("point-gait-cycle", ""),
    "point-gait-cycle-combined-people": ("point-gait-cycle-combined", ""),
}  # fmt: skip
MIN_SEEDS = 3
# Changes that must also be no worse on Human3.6M over its categories (the S5 targets' dataset):
# the fold figure weighs Human3.6M as one dataset of three, beside two CMU sets of short walks, so a
# change that shifts the training toward CMU could pass on CMU's gain alone (written before the
# first of these was scored: docs/results/levers.md).
H36M_NO_WORSE = {"point-gait-cycle-combined-people"}


def _seed_figures(recipe: str, folds: list[int], lever: str = "") -> dict[int, dict[str, float]]:
    """Per seed, its figures on ``folds``: with several folds each figure is the mean of the seed's
    runs on them (seed k of one fold with seed k of the others), for the seeds scored on all."""
    per_fold = []
    for fold in folds:
        reports = sorted((ROOT / LEVERS).glob(f"{recipe}-f{fold}-s*/fold-score{lever}.json"))
        per_fold.append({int(r.parent.name.rsplit("-s", 1)[1]): lever_figures(r) for r in reports})
    seeds = sorted(set.intersection(*(set(f) for f in per_fold)))
    return {s: {k: statistics.mean(f[s][k] for f in per_fold) for k in per_fold[0][s]} for s in seeds}


def _passes(a: list[float], b: list[float]) -> bool:
    """The rule's test on fold figures alone: the gain over its standard error."""
    standard_error = (statistics.stdev(a) ** 2 + statistics.stdev(b) ** 2) ** 0.5 / MIN_SEEDS**0.5
    return statistics.mean(b) - statistics.mean(a) > standard_error


def _a_last_seed_could_pass(runs: dict, base: dict) -> bool:
    a, b = [f["fold figure"] for f in runs.values()], [f["fold figure"] for f in base.values()]
    return any(_passes([*a, x / 100], b) for x in range(0, 6001))


def rule(folds: list[int], serving_folds: list[int] | None = None) -> str:
    """The rule applied to the runs there are on ``folds`` (several: each seed's figures are its
    mean over them): each verdict with the figures it rests on. The serving levers and the ensemble
    of the chosen recipe are judged on ``serving_folds`` (default ``folds``): those they were scored on."""
    serving_folds = serving_folds or folds
    named = f"Fold {folds[0]}" if len(folds) == 1 else f"Folds {', '.join(map(str, folds))} (each seed's mean)"
    lines = [f"{named}: training changes against their base (fold figure, mean ± sd over seeds):"]
    kept, undecided = [], []
    for recipe, (base_recipe, base_lever) in RULE_CANDIDATES.items():
        untrained = [f for f in folds if not _seed_figures(recipe, [f])]
        if len(folds) > 1 and untrained and len(untrained) < len(folds):
            # A recipe is judged on the folds it was trained on (docs/results/levers.md, "Fold 1").
            trained = ", ".join(str(f) for f in folds if f not in untrained) or "none"
            lines.append(f"- {recipe}: not trained on fold {', '.join(map(str, untrained))}: its verdict is that "
                         f"of fold {trained} alone")  # fmt: skip
            continue
        base, runs = _seed_figures(base_recipe, folds, base_lever), _seed_figures(recipe, folds)
        if len(base) >= MIN_SEEDS and len(runs) == MIN_SEEDS - 1 and not _a_last_seed_could_pass(runs, base):
            figures = ", ".join(f"{f['fold figure']:.2f}" for f in runs.values())
            lines.append(f"- {recipe}: seeds {figures}: not kept, whatever its last seed (no figure from 0 to 60 "
                         "deg would pass: a low one widens the spread as fast as it lowers the mean)")  # fmt: skip
            continue
        if len(base) < MIN_SEEDS or len(runs) < MIN_SEEDS:
            lines.append(f"- {recipe}: {len(runs)} seeds (and {len(base)} of the base): not decided")
            undecided.append(recipe)
            continue
        a, b = [f["fold figure"] for f in runs.values()], [f["fold figure"] for f in base.values()]
        walk_a, walk_b = (statistics.mean(f["h36m walking"] for f in x.values()) for x in (runs, base))
        h36m_a, h36m_b = (statistics.mean(f["h36m mean"] for f in x.values()) for x in (runs, base))
        gain = statistics.mean(b) - statistics.mean(a)
        standard_error = (statistics.stdev(a) ** 2 + statistics.stdev(b) ** 2) ** 0.5 / MIN_SEEDS**0.5
        passes = _passes(a, b) and walk_a <= walk_b and (recipe not in H36M_NO_WORSE or h36m_a <= h36m_b)
        if passes:
            kept.append((statistics.mean(a), recipe))
        lines.append(
            f"- {recipe}: {statistics.mean(a):.2f} ± {statistics.stdev(a):.2f} against {statistics.mean(b):.2f} ± "
            f"{statistics.stdev(b):.2f} ({base_recipe}{base_lever}); gain {gain:.2f}, its standard error "
            f"{standard_error:.2f}; Human3.6M walking {walk_a:.2f} against {walk_b:.2f}"
            + (f", over its categories {h36m_a:.2f} against {h36m_b:.2f}" if recipe in H36M_NO_WORSE else "")
            + (": kept" if passes else ": not kept")
        )
    chosen = min(kept)[1] if kept else BASE_RECIPE
    lines.append(f"Recipe: {chosen}" + (f" (not final: {', '.join(undecided)} undecided)." if undecided else "."))
    # Each serving lever against what it is served on: the symmetry on the plain models, the range
    # map and the median on the symmetry (they change the symmetry's corrected estimate).
    served_on = {"symmetry-10": "", "symmetry-10-range": "-symmetry-10", "symmetry-10-median": "-symmetry-10",
                 "symmetry-5-median": "-symmetry-10-median", "symmetry-20-median": "-symmetry-10-median"}  # fmt: skip
    # A chain: a lever is judged only on a serving that was kept; the first not kept ends its branch.
    kept_serving, serving = {""}, ""
    for lever, on in served_on.items():
        plain, served = _seed_figures(chosen, serving_folds, on), _seed_figures(chosen, serving_folds, f"-{lever}")
        if len(plain) >= MIN_SEEDS and set(plain) <= set(served):
            lowered = all(served[s]["fold figure"] < plain[s]["fold figure"] for s in plain)
            figure = "fold figure"
            changes = ", ".join(f"{plain[k][figure]:.2f} -> {served[k][figure]:.2f}" for k in sorted(plain))
            against = f" (against {on[1:]})" if on else ""
            if on not in kept_serving:
                verdict = f"not judged: the chain stopped at {on[1:]}"
            elif lowered:
                verdict, serving = "kept", lever
                kept_serving.add(f"-{lever}")
            else:
                verdict = "not kept"
            lines.append(f"Serving lever {lever} on its seeds{against}: {changes}: {verdict}")
    lines.append(f"Serving: {serving or 'plain'}.")
    for lever in ("", *(f"-{name}" for name in served_on)):
        reports = [ROOT / LEVERS / "ensembles" / f"{chosen}-f{fold}-s01" / f"fold-score{lever}.json"
                   for fold in serving_folds]  # fmt: skip
        members = [_seed_figures(chosen, serving_folds, lever).get(s) for s in (0, 1)]
        if all(r.exists() for r in reports) and all(members):
            mean = statistics.mean(m["fold figure"] for m in members)  # type: ignore[index]
            figure = statistics.mean(lever_figures(r)["fold figure"] for r in reports)
            served = f" with {lever[1:]}" if lever else ""
            lines.append(f"Ensemble of seeds 0, 1{served}: {figure:.2f} against its members' {mean:.2f} "
                         f"(gain {mean - figure:.2f}; ships if > 0.2 and the latency holds)")  # fmt: skip
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("run", "ensemble", "table", "full", "rule"))
    parser.add_argument("--recipes", default=",".join(RECIPES))
    parser.add_argument("--folds", default="0")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--serving", default="", help=f"serving levers to score too: {', '.join(SERVING)}")
    parser.add_argument("--serving-folds", default="", help="rule: the folds the serving levers are judged on")
    args = parser.parse_args()
    folds = [int(f) for f in args.folds.split(",")]
    if args.action in ("run", "ensemble"):
        serving = [name for name in args.serving.split(",") if name]
        if unknown := set(serving) - set(SERVING) or set(args.recipes.split(",")) - set(RECIPES):
            parser.error(f"no such lever: {', '.join(sorted(unknown))}")
        act = run if args.action == "run" else ensemble
        act(args.recipes.split(","), folds, [int(s) for s in args.seeds.split(",")], serving)
    elif args.action == "rule":
        serving_folds = [int(f) for f in args.serving_folds.split(",") if f] or None
        per_fold = [rule([fold]) for fold in folds if serving_folds is None]  # one fold's serving is its own
        print("\n\n".join([*per_fold, *([rule(folds, serving_folds)] if len(folds) > 1 else [])]))
    elif args.action == "full":
        full(args.recipes.split(","), [int(s) for s in args.seeds.split(",")])
    else:
        print(table(folds))


if __name__ == "__main__":
    main()
