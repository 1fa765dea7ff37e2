"""The left knee half a stride earlier as a third fusion source, judged on person fold 1
(docs/results/levers.md, "The left knee half a stride earlier").

    python scripts/left_stride_lever.py collect   # the series (about 40 min): reports/left-stride/
    python scripts/left_stride_lever.py score     # fold 1's published figures, both fusions, and the verdict

The variances of both fusions are fitted on the shipped pool: the calibration people (S11, CMU 16)
through the shipped models and person fold 0 through the fold-0 ensemble and ``training/thigh-f0``.
Fold 1's people (S6, S7; CMU 08, 13, 39, 43) go through the fold-1 ensemble of more-people seeds 0
and 1 and ``training/thigh-f1`` (trained without fold 1 and the calibration people), every file of
theirs (BVH and AMC alike, as the fold figure counts them), IMU path, ``mems``, seed 0. The serving
settings are the shipped calibration's. Nothing here reads a test person.
"""

import argparse
import json
import pickle
from collections import defaultdict
from pathlib import Path

import numpy as np

from aepm.fold_score import summarise
from aepm.splits import person_fold_files
from aepm.train import DEFAULT_DATASETS
from aepm.weights import load_model
from aepm.windows import track_from_imu
from fusion.fit_variance import HeldOutSeries, collect_held_out, fit_from_series, held_out_series, recording_weights
from fusion.kalman import FusionSettings
from fusion.offline import fuse_series
from fusion.thigh_training import load_thigh
from fusion.variance import SourceCalibrations, calibration_figures, coverage_distance, load_calibrations
from imu_pose.datasets import describe, require_data_root
from imu_pose.noise import NOISE_PROFILES

ROOT = Path(__file__).resolve().parents[1]
OUT = Path("reports") / "left-stride"
SHIPPED = {"aepm": "aepm/weights/full.pt", "thigh": "fusion/weights/thigh.pt"}
FOLD_MODELS = {
    0: ("training/levers/ensembles/more-people-f0-s01/ensemble.pt", "training/thigh-f0/thigh.pt"),
    1: ("training/levers/ensembles/more-people-f1-s01/ensemble.pt", "training/thigh-f1/thigh.pt"),
}
CALIBRATION_FILE = "fusion/weights/variance-full.json"
JUDGED_FOLD = 1


def collect(data_root: Path) -> None:
    """The pool's series (both inputs) and fold 1's (the IMU path), each with its measured left knee."""
    bias = load_calibrations(ROOT / CALIBRATION_FILE).left_knee_bias
    noise = NOISE_PROFILES["mems"]
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    shipped = load_model(ROOT / SHIPPED["aepm"]), load_thigh(ROOT / SHIPPED["thigh"])
    fold0 = load_model(ROOT / FOLD_MODELS[0][0]), load_thigh(ROOT / FOLD_MODELS[0][1])
    fold1 = load_model(ROOT / FOLD_MODELS[1][0]), load_thigh(ROOT / FOLD_MODELS[1][1])
    pool = collect_held_out(*shipped, "full", data_root, noise, 0, "calibration", bias)
    pool += collect_held_out(*fold0, "full", data_root, noise, 0, "fold", bias, 0)
    (ROOT / OUT / "pool.pkl").write_bytes(pickle.dumps(pool))
    print(f"pool: {len(pool)} series", flush=True)
    judged = []
    for file in person_fold_files(data_root, JUDGED_FOLD, DEFAULT_DATASETS):
        track = track_from_imu(file, "full", noise, 0)
        if len(track.tokens) >= fold1[0].config.n_frames:
            judged.append(held_out_series(*fold1, track, "full", str(file.path), "imu", "fold", bias))
    (ROOT / OUT / f"fold{JUDGED_FOLD}.pkl").write_bytes(pickle.dumps(judged))
    print(f"fold {JUDGED_FOLD}: {len(judged)} series", flush=True)


def _load(name: str) -> list[HeldOutSeries]:
    path = ROOT / OUT / f"{name}.pkl"
    if not path.exists():
        raise SystemExit(f"{path.relative_to(ROOT)}: not collected yet; run `collect` first")
    return pickle.loads(path.read_bytes())  # written by `collect` above, on this machine


def published(series: list[HeldOutSeries], calibrations: SourceCalibrations) -> dict:
    """The published estimate's figures on ``series``: per dataset the mean over categories (each
    file alike within its category), the fold figure, and the fused variance's coverage."""
    settings = FusionSettings()
    errors_by_file: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    errors, variances = [], []
    for s in series:
        left = s.left_knee_deg if calibrations.left is not None else None
        fused = fuse_series(s.aepm, s.thigh, settings, calibrations, left_knee_deg=left).fused
        error = fused.mean_deg - s.truth_deg
        file = describe(s.source)
        if file is None:
            raise ValueError(f"{s.source}: not a shared-data file any more")
        errors_by_file[file.dataset][file.category].append(float(np.sqrt(np.mean(error**2))))
        errors.append(error)
        variances.append(fused.var_deg2)
    summary = summarise(errors_by_file)
    coverage = calibration_figures(np.concatenate(errors), np.concatenate(variances), recording_weights(series))
    return {
        "fold_figure_deg": float(
            np.mean([summary[d]["mean_over_categories_deg"] for d in ("h36m", "cmu_bvh", "cmu_amc")])
        ),
        "h36m_walking_deg": summary["h36m"]["walking_deg"],
        "distance": coverage_distance(coverage),
        **{k: coverage[k] for k in ("coverage_1sigma", "coverage_2sigma", "mean_z2")},
        "datasets": summary,
    }


def score() -> None:
    pool, judged = _load("pool"), _load(f"fold{JUDGED_FOLD}")
    results = {}
    for name, left_stride in (("two sources", False), ("with the left stride", True)):
        calibrations, _ = fit_from_series(pool, left_stride=left_stride)  # the series are corrected already
        results[name] = published(judged, calibrations)
        r = results[name]
        print(f"{name}: fold figure {r['fold_figure_deg']:.2f}, Human3.6M walking {r['h36m_walking_deg']:.2f}, "
              f"±1σ {r['coverage_1sigma']:.3f}, ±2σ {r['coverage_2sigma']:.3f}, z² {r['mean_z2']:.2f}, "
              f"distance {r['distance']:.2f}; "
              + ", ".join(f"{d} {e['mean_over_categories_deg']:.2f}" for d, e in r["datasets"].items()),
              flush=True)  # fmt: skip
    base, candidate = results["two sources"], results["with the left stride"]
    kept = (candidate["fold_figure_deg"] < base["fold_figure_deg"]
            and candidate["h36m_walking_deg"] < base["h36m_walking_deg"]
            and candidate["distance"] <= base["distance"])  # fmt: skip
    print("The left stride: " + ("kept" if kept else "not kept"))
    (ROOT / OUT / "score.json").write_text(json.dumps({"results": results, "kept": kept}, indent=2) + "\n")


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
