"""Whom the variance calibration is fitted on, judged person by person (docs/results/levers.md,
"Whom the variance is fitted on"): leave one person out of each pool, fit, and score the fused
variance on that person's recordings through the IMU path.

    python scripts/variance_people.py collect   # the series, once (about 15 min): reports/variance-people/
    python scripts/variance_people.py score     # the leave-one-person-out table and the rule's verdict

The shipped pool is the calibration people (S11, CMU 16, through the shipped models) and S1
(through the fold-0 ensemble and ``training/thigh-fold``); the wider pool is the calibration people
and all of person fold 0 (through the fold-0 ensemble and ``training/thigh-f0``, trained without
fold 0). The serving settings are the shipped calibration's (its left-knee correction). Nothing
here reads a test person.
"""

import argparse
import json
import pickle
import statistics
from pathlib import Path

import numpy as np

from aepm.splits import person_of
from aepm.weights import load_model
from fusion.fit_variance import HeldOutSeries, collect_held_out, fit_from_series
from fusion.kalman import FusionSettings
from fusion.offline import fuse_series
from fusion.thigh_training import load_thigh
from fusion.variance import NOMINAL, TOLERANCE, calibration_figures, load_calibrations
from imu_pose.datasets import describe, require_data_root
from imu_pose.noise import NOISE_PROFILES

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("reports") / "variance-people"
SHIPPED = {"aepm": "aepm/weights/full.pt", "thigh": "fusion/weights/thigh.pt"}
FOLD_AEPM = "training/levers/ensembles/more-people-f0-s01/ensemble.pt"
SHIPPED_POOL_THIGH = "training/thigh-fold/thigh.pt"  # trained without S1 and the calibration people
WIDER_POOL_THIGH = "training/thigh-f0/thigh.pt"  # trained without fold 0 and the calibration people
CALIBRATION_FILE = "fusion/weights/variance-full.json"
MAX_RMSE_RISE_DEG = 0.1


def person(series: HeldOutSeries) -> str:
    described = describe(series.source)
    who = person_of(described) if described else None
    if who is None:
        raise ValueError(f"{series.source}: no person known for this recording")
    return who


def collect(data_root: Path) -> None:
    """The three sets of series: the calibration people through the shipped models, S1 through the
    shipped pool's fold models, and person fold 0 through the wider pool's."""
    bias = load_calibrations(ROOT / CALIBRATION_FILE).left_knee_bias
    noise = NOISE_PROFILES["mems"]
    fold_aepm = load_model(ROOT / FOLD_AEPM)
    runs = {
        "calibration": (load_model(ROOT / SHIPPED["aepm"]), load_thigh(ROOT / SHIPPED["thigh"]), "calibration", None),
        "s1": (fold_aepm, load_thigh(ROOT / SHIPPED_POOL_THIGH), "fold", None),
        "fold0": (fold_aepm, load_thigh(ROOT / WIDER_POOL_THIGH), "fold", 0),
    }
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    for name, (model, thigh, split, fold) in runs.items():
        series = collect_held_out(model, thigh, "full", data_root, noise, 0, split, bias, fold)
        (ROOT / OUT / f"{name}.pkl").write_bytes(pickle.dumps(series))
        print(f"{name}: {len(series)} series", flush=True)


def _load(name: str) -> list[HeldOutSeries]:
    path = ROOT / OUT / f"{name}.pkl"
    if not path.exists():
        raise SystemExit(f"{path.relative_to(ROOT)}: not collected yet; run `collect` first")
    return pickle.loads(path.read_bytes())  # written by `collect` above, on this machine


def _distance(figures: dict) -> float:
    return sum(((figures[k] - NOMINAL[k]) / TOLERANCE[k]) ** 2 for k in NOMINAL)


def _scored(series: list[HeldOutSeries], pool: list[HeldOutSeries]) -> dict:
    """The fused estimate of ``series`` (IMU input) with variances fitted on ``pool``."""
    calibrations, _ = fit_from_series(pool)
    settings = FusionSettings()
    imu = [s for s in series if s.input == "imu"]
    fused = [fuse_series(s.aepm, s.thigh, settings, calibrations).fused for s in imu]
    errors = np.concatenate([f.mean_deg - s.truth_deg for f, s in zip(fused, imu, strict=True)])
    weights = np.concatenate([np.full(len(s.truth_deg), 1.0 / len(s.truth_deg)) for s in imu])
    figures = calibration_figures(errors, np.concatenate([f.var_deg2 for f in fused]), weights)
    rmse = float(np.sqrt(np.sum(weights * errors**2) / np.sum(weights)))
    return {"rmse_deg": rmse, "distance": _distance(figures), **figures}


def score() -> None:
    calibration, s1, fold0 = _load("calibration"), _load("s1"), _load("fold0")
    pools = {"shipped": calibration + s1, "wider": calibration + fold0}
    evaluated = calibration + fold0  # each person's own series: the calibration people's, the fold's
    people = sorted({person(s) for s in evaluated})
    rows = {}
    for who in people:
        mine = [s for s in evaluated if person(s) == who]
        rows[who] = {name: _scored(mine, [s for s in pool if person(s) != who]) for name, pool in pools.items()}
        print(who, json.dumps({k: round(v["distance"], 2) for k, v in rows[who].items()}), flush=True)
    means = {name: {k: statistics.mean(rows[p][name][k] for p in people)
                    for k in ("distance", "rmse_deg", "coverage_1sigma", "coverage_2sigma", "mean_z2")}
             for name in pools}  # fmt: skip
    lines = ["| person | pool | fused RMSE | ±1σ | ±2σ | mean z² | distance |", "|---|---|---:|---:|---:|---:|---:|"]
    for who in people:
        for name in pools:
            r = rows[who][name]
            lines.append(f"| {who} | {name} | {r['rmse_deg']:.2f} | {r['coverage_1sigma']:.3f} | "
                         f"{r['coverage_2sigma']:.3f} | {r['mean_z2']:.2f} | {r['distance']:.2f} |")  # fmt: skip
    for name in pools:
        m = means[name]
        lines.append(f"| **mean** | {name} | {m['rmse_deg']:.2f} | {m['coverage_1sigma']:.3f} | "
                     f"{m['coverage_2sigma']:.3f} | {m['mean_z2']:.2f} | {m['distance']:.2f} |")  # fmt: skip
    ships = (means["wider"]["distance"] < means["shipped"]["distance"]
             and means["wider"]["rmse_deg"] <= means["shipped"]["rmse_deg"] + MAX_RMSE_RISE_DEG)  # fmt: skip
    wider, shipped = means["wider"], means["shipped"]
    verdict = (f"Wider pool: mean distance {wider['distance']:.2f} against {shipped['distance']:.2f}, "
               f"fused RMSE {wider['rmse_deg']:.2f} against {shipped['rmse_deg']:.2f}: "
               + ("ships" if ships else "does not ship"))  # fmt: skip
    print("\n".join(lines) + "\n\n" + verdict)
    (ROOT / OUT / "score.json").write_text(json.dumps({"rows": rows, "means": means, "ships": ships}, indent=2) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("collect", "score"))
    parser.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    args = parser.parse_args()
    if args.action == "collect":
        collect(require_data_root(args.data))
    else:
        score()


if __name__ == "__main__":
    main()
