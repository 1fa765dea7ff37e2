"""Whom the variance calibration is fitted on, judged person by person (docs/results/levers.md,
"Whom the variance is fitted on"): leave one person out of each pool, fit, and score the fused
variance on that person's recordings through the IMU path.

    python scripts/variance_people.py collect   # the series, once (about 15 min): reports/variance-people/
    python scripts/variance_people.py score     # the leave-one-person-out table and the rule's verdict
    python scripts/variance_people.py thigh-series --thigh more   # thigh series of training/thigh-more, -f0-more
    python scripts/variance_people.py score --thigh more           # on the chosen pool: that thigh against the shipped
    python scripts/variance_people.py score --posture              # on the wider pool: the variance reading the posture
    python scripts/variance_people.py collect-shipped               # the shipped calibration's pool (about 15 min)
    python scripts/variance_people.py score --weigh-people          # on it: every person alike in the fit

The shipped pool is the calibration people (S11, CMU 16, through the shipped models) and S1
(through the fold-0 ensemble and ``training/thigh-fold``); the wider pool is the calibration people
and all of person fold 0 (through the fold-0 ensemble and ``training/thigh-f0``, trained without
fold 0). The serving settings are the shipped calibration's (its left-knee correction). Those pools
were the calibration of the ensemble shipped on 2026-12-21; ``collect-shipped`` gathers the pool of
today's ``variance-full.json`` (the calibration people through the shipped models, person fold 2
through its fold models, as its record names them), on which ``score --weigh-people`` judges
weighing every person alike in the fit ("Each person alike in the variance fit"). Nothing here
reads a test person.

``collect`` reads today's shipped models and calibration, which have changed since its pools were
scored: the 2026-12-22 series come back from a checkout of that day's commit (``git worktree add
../kneestream-1222 daed990``, then this command there), not from this one.
"""

import argparse
import json
import pickle
import statistics
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch

from aepm.weights import load_model, sha256
from aepm.windows import track_from_file, track_from_imu
from fusion.fit_variance import HeldOutSeries, collect_held_out, fit_from_series, person_of_series, recording_weights
from fusion.kalman import FusionSettings
from fusion.offline import fuse_series, thigh_series
from fusion.thigh_training import load_thigh
from fusion.variance import calibration_figures, coverage_distance, load_calibrations
from imu_pose.datasets import describe, require_data_root
from imu_pose.noise import NOISE_PROFILES

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("reports") / "variance-people"
SHIPPED = {"aepm": "aepm/weights/full.pt", "thigh": "fusion/weights/thigh.pt"}
FOLD_AEPM = "training/levers/ensembles/more-people-f0-s01/ensemble.pt"
SHIPPED_POOL_THIGH = "training/thigh-fold/thigh.pt"  # trained without S1 and the calibration people
WIDER_POOL_THIGH = "training/thigh-f0/thigh.pt"  # trained without fold 0 and the calibration people
CALIBRATION_FILE = "fusion/weights/variance-full.json"
# The pool of today's calibration (its record's fold weights, checked by their sha256 on collecting)
SHIPPED_POOL_FOLD = 2
SHIPPED_POOL_MODELS = {
    "aepm": "training/levers/ensembles/point-gait-cycle-combined-f2-s01/ensemble.pt",
    "thigh": "training/thigh-f2/thigh.pt",
}
MAX_RMSE_RISE_DEG = 0.1
N_FRAMES = 25  # the window of the shipped full model (and its fold ensemble): the frames scored


def person(series: HeldOutSeries) -> str:
    who = person_of_series(series)
    if who == series.source:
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


def collect_shipped(data_root: Path) -> None:
    """The pool the shipped calibration was fitted on: the calibration people through the shipped
    models, person fold 2 through the fold models its record names (same files, by sha256)."""
    record = json.loads((ROOT / CALIBRATION_FILE).read_text())
    for source, path in SHIPPED_POOL_MODELS.items():
        if sha256(ROOT / path) != record["fold_weights"][source]["sha256"]:
            raise SystemExit(f"{path}: not the fold model {CALIBRATION_FILE} was fitted with")
    if f"--fold-people {SHIPPED_POOL_FOLD}" not in record["command"]:
        raise SystemExit(f"{CALIBRATION_FILE}: not fitted on person fold {SHIPPED_POOL_FOLD}")
    bias = load_calibrations(ROOT / CALIBRATION_FILE).left_knee_bias
    noise = NOISE_PROFILES["mems"]
    series = collect_held_out(load_model(ROOT / SHIPPED["aepm"]), load_thigh(ROOT / SHIPPED["thigh"]), "full",
                              data_root, noise, 0, "calibration", bias)  # fmt: skip
    series += collect_held_out(load_model(ROOT / SHIPPED_POOL_MODELS["aepm"]),
                               load_thigh(ROOT / SHIPPED_POOL_MODELS["thigh"]), "full", data_root, noise, 0,
                               "fold", bias, SHIPPED_POOL_FOLD)  # fmt: skip
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    (ROOT / OUT / "shipped-pool.pkl").write_bytes(pickle.dumps(series))
    print(f"shipped-pool: {len(series)} series of {len({person(s) for s in series})} people", flush=True)


def _load(name: str) -> list[HeldOutSeries]:
    path = ROOT / OUT / f"{name}.pkl"
    if not path.exists():
        raise SystemExit(f"{path.relative_to(ROOT)}: not collected yet; run `collect` first")
    return pickle.loads(path.read_bytes())  # written by `collect` above, on this machine


def _scored(series: list[HeldOutSeries], pool: list[HeldOutSeries], fit: dict) -> dict:
    """The fused estimate of ``series`` (IMU input) with variances fitted on ``pool`` (``fit``: the
    options of ``fit_from_series``, e.g. reading the posture too)."""
    calibrations, _ = fit_from_series(pool, **fit)
    settings = FusionSettings()
    imu = [s for s in series if s.input == "imu"]
    fused = [fuse_series(s.aepm, s.thigh, settings, calibrations).fused for s in imu]
    errors = np.concatenate([f.mean_deg - s.truth_deg for f, s in zip(fused, imu, strict=True)])
    weights = recording_weights(imu)
    figures = calibration_figures(errors, np.concatenate([f.var_deg2 for f in fused]), weights)
    rmse = float(np.sqrt(np.sum(weights * errors**2) / np.sum(weights)))
    return {"rmse_deg": rmse, "distance": coverage_distance(figures), **figures}


def _table(rows: dict[str, dict[str, dict]], column: str) -> tuple[str, dict[str, dict]]:
    """The per-person rows of each variant and their means over people, as markdown."""
    people, variants = sorted(rows), list(next(iter(rows.values())))
    keys = ("rmse_deg", "coverage_1sigma", "coverage_2sigma", "mean_z2", "distance")
    means = {v: {k: statistics.mean(rows[p][v][k] for p in people) for k in keys} for v in variants}
    lines = [
        f"| person | {column} | fused RMSE | ±1σ | ±2σ | mean z² | distance |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for who, variant, r in [(p, v, rows[p][v]) for p in people for v in variants] + [
        ("**mean**", v, means[v]) for v in variants
    ]:
        lines.append(f"| {who} | {variant} | {r['rmse_deg']:.2f} | {r['coverage_1sigma']:.3f} | "
                     f"{r['coverage_2sigma']:.3f} | {r['mean_z2']:.2f} | {r['distance']:.2f} |")  # fmt: skip
    return "\n".join(lines), means


_SHARED: dict = {}  # the series and options, inherited by the forked workers of _leave_one_person_out


def _person_row(who: str) -> dict:
    evaluated, pools, options = _SHARED["evaluated"], _SHARED["pools"], _SHARED["options"]
    mine = {v: [s for s in evaluated[v] if person(s) == who] for v in pools}
    others = {v: [s for s in pools[v] if person(s) != who] for v in pools}
    row = {v: _scored(mine[v], others[v], options.get(v, {})) for v in pools}
    print(who, json.dumps({k: round(r["distance"], 2) for k, r in row.items()}), flush=True)
    return row


def _leave_one_person_out(
    evaluated: dict[str, list[HeldOutSeries]],
    pools: dict[str, list[HeldOutSeries]],
    options: dict[str, dict] | None = None,
) -> dict:
    """Per person of ``evaluated`` (per variant, that person's series), each variant's pool fitted
    without the person (with that variant's ``fit_from_series`` options) and scored on the
    person's series of the same variant; two people at a time, one a core."""
    people = sorted({person(s) for s in next(iter(evaluated.values()))})
    _SHARED.update(evaluated=evaluated, pools=pools, options=options or {})
    with ProcessPoolExecutor(2, mp_context=get_context("fork")) as workers:
        return dict(zip(people, workers.map(_person_row, people), strict=True))


def _series_sets(thigh: str) -> tuple[list[HeldOutSeries], list[HeldOutSeries], list[HeldOutSeries]]:
    """The calibration people's, S1's (the shipped pool's) and fold 0's series with thigh variant
    ``thigh`` ("" the shipped estimator's data; "more" the default folders')."""
    if not thigh:
        return _load("calibration"), _load("s1"), _load("fold0")
    fold0 = _load(f"fold0-{thigh}")
    return _load(f"calibration-{thigh}"), [s for s in fold0 if person(s) == "h36m/S1"], fold0


def score_weigh_people() -> None:
    """On the shipped calibration's pool: every recording alike in the fit (shipped) against every
    person alike."""
    pool = _load("shipped-pool")
    pools = {"recordings": pool, "people": pool}
    rows = _leave_one_person_out(pools, pools, {"people": {"weigh_people": True}})
    table, means = _table(rows, "fit weighs")
    candidate, shipped = means["people"], means["recordings"]
    ships = (candidate["distance"] < shipped["distance"]
             and candidate["rmse_deg"] <= shipped["rmse_deg"] + MAX_RMSE_RISE_DEG)  # fmt: skip
    print(f"{table}\n\nEach person alike: mean distance {candidate['distance']:.2f} against "
          f"{shipped['distance']:.2f}, fused RMSE {candidate['rmse_deg']:.2f} against {shipped['rmse_deg']:.2f}: "
          + ("ships" if ships else "does not ship"))  # fmt: skip
    out = ROOT / OUT / "score-weigh-people.json"
    out.write_text(json.dumps({"rows": rows, "means": means, "ships": ships}, indent=2) + "\n")


def score(thigh: str | None, posture: bool = False) -> None:
    """Without ``thigh``: the shipped pool against the wider one. With it: on the pool that rule
    chose, the shipped thigh estimator's series against the ``thigh`` variant's. With ``posture``:
    on the wider pool (shipped), the shipped form of the variance against the one reading the
    posture too (docs/results/levers.md, "What the variance reads")."""
    if posture:
        calibration, _, fold0 = _series_sets("")
        pools = {"shipped": calibration + fold0, "posture": calibration + fold0}
        rows = _leave_one_person_out(pools, pools, {"posture": {"posture": True}})
        table, means = _table(rows, "variance")
        candidate, shipped = means["posture"], means["shipped"]
        ships = (candidate["distance"] < shipped["distance"]
                 and candidate["rmse_deg"] <= shipped["rmse_deg"] + MAX_RMSE_RISE_DEG)  # fmt: skip
        name, out = "Posture", "score-posture.json"
    elif thigh is None:
        calibration, s1, fold0 = _series_sets("")
        pools = {"shipped": calibration + s1, "wider": calibration + fold0}
        rows = _leave_one_person_out({v: calibration + fold0 for v in pools}, pools)
        table, means = _table(rows, "pool")
        candidate, shipped = means["wider"], means["shipped"]
        ships = (candidate["distance"] < shipped["distance"]
                 and candidate["rmse_deg"] <= shipped["rmse_deg"] + MAX_RMSE_RISE_DEG)  # fmt: skip
        name, out = "Wider pool", "score.json"
    else:
        chosen = "wider" if json.loads((ROOT / OUT / "score.json").read_text())["ships"] else "shipped"
        evaluated, pools = {}, {}
        for variant, label in (("", "shipped"), (thigh, thigh)):
            calibration, s1, fold0 = _series_sets(variant)
            evaluated[label], pools[label] = calibration + fold0, calibration + (fold0 if chosen == "wider" else s1)
        rows = _leave_one_person_out(evaluated, pools)
        table, means = _table(rows, f"thigh ({chosen} pool)")
        candidate, shipped = means[thigh], means["shipped"]
        ships = candidate["rmse_deg"] < shipped["rmse_deg"] and candidate["distance"] <= shipped["distance"]
        name, out = f"Thigh {thigh}", f"score-thigh-{thigh}.json"
    print(f"{table}\n\n{name}: mean distance {candidate['distance']:.2f} against {shipped['distance']:.2f}, "
          f"fused RMSE {candidate['rmse_deg']:.2f} against {shipped['rmse_deg']:.2f}: "
          + ("ships" if ships else "does not ship"))  # fmt: skip
    (ROOT / OUT / out).write_text(json.dumps({"rows": rows, "means": means, "ships": ships}, indent=2) + "\n")


def thigh_series_of(thigh: str) -> None:
    """The collected series with their thigh series made again by ``training/thigh-<thigh>`` (the
    calibration people's) and ``training/thigh-f0-<thigh>`` (fold 0's); AEPM's are kept."""
    noise = NOISE_PROFILES["mems"]
    for name, model_dir in (("calibration", f"thigh-{thigh}"), ("fold0", f"thigh-f0-{thigh}")):
        model = load_thigh(ROOT / "training" / model_dir / "thigh.pt")
        remade = []
        for s in _load(name):
            file = describe(s.source)
            if file is None:
                raise ValueError(f"{s.source}: not a shared-data file any more")
            track = track_from_imu(file, "full", noise, 0) if s.input == "imu" else track_from_file(file, "full")
            with torch.no_grad():
                series = thigh_series(model, track, N_FRAMES)
            if len(series.mean_deg) != len(s.truth_deg):
                raise ValueError(f"{s.source}: {len(series.mean_deg)} thigh frames against {len(s.truth_deg)}")
            remade.append(replace(s, thigh=series))
        (ROOT / OUT / f"{name}-{thigh}.pkl").write_bytes(pickle.dumps(remade))
        print(f"{name}-{thigh}: {len(remade)} series", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("collect", "collect-shipped", "thigh-series", "score"))
    parser.add_argument("--data", type=Path, help="the shared data folder (default: ../shared/data)")
    parser.add_argument("--thigh", help="a thigh variant (training/thigh-<T>, thigh-f0-<T>): more", default=None)
    parser.add_argument("--posture", action="store_true", help="score: the variance reading the posture too")
    parser.add_argument("--weigh-people", action="store_true", help="score: on the shipped pool, each person alike")
    args = parser.parse_args()
    if args.action == "collect":
        collect(require_data_root(args.data))
    elif args.action == "collect-shipped":
        collect_shipped(require_data_root(args.data))
    elif args.action == "thigh-series":
        thigh_series_of(args.thigh or "more")
    elif args.weigh_people:
        score_weigh_people()
    else:
        score(args.thigh, args.posture)


if __name__ == "__main__":
    main()
