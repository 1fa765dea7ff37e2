"""Degradation of the live pipeline when sensors stop: figures and the clinician figure.

    python scripts/degradation.py [RECORDING] [--out docs/results]

A Human3.6M walk (default S5 walking_1) goes through the real pipeline (synthetic `full` suit, mems
noise, seed 0, shipped AEPM and thigh models, shipped variance calibration), three times: clean;
with the eight upper-body sensors silent for 5 s in the middle; with the right-thigh sensor silent
for 5 s. Prints per stretch the RMSE of each source, the fused variance and the statuses, and the
recovery time after the sensors return; writes a PNG of the upper-body case.
"""

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from aepm.weights import default_weights, load_model
from fusion.figure import plot_fusion
from fusion.thigh import ThighEstimator
from fusion.thigh_training import load_thigh
from fusion.variance import load_calibrations
from fusion.weights import default_calibrations, default_thigh_weights
from imu_pose.datasets import default_data_root, describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize
from service.pipeline import DevicePipeline, PipelineSettings
from service.scenario import Silence, fused_series, run_scenario, truth_at

UPPER_BODY = ("sternum", "head", "l_shoulder", "r_shoulder", "l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm")
GAP_S = 5.0


def _rmse(error: np.ndarray) -> float:
    """NaN where the source gave no estimate at all."""
    return float(np.sqrt(np.nanmean(error**2))) if np.isfinite(error).any() else float("nan")


def recovery_s(t_s: np.ndarray, status: np.ndarray, return_s: float) -> float:
    """Time from the sensors' return to the first frame from which the status stays ``ok``."""
    not_ok = np.flatnonzero((t_s >= return_s) & (status != "ok"))
    last_bad = t_s[not_ok[-1]] if len(not_ok) else return_s
    return float(last_bad + 0.02 - return_s)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", nargs="?", type=Path)
    parser.add_argument("--out", type=Path, default=Path("docs/results"))
    args = parser.parse_args()
    root = default_data_root()
    path = args.recording or (root / "h36m/S5/walking_1.txt.xz" if root else None)
    file = describe(path) if path and path.is_file() else None
    if file is None:
        print("give a Human3.6M or CMU recording from the shared data folder", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # one window per frame, as the daemon runs it
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS["full"].segments, noise=NOISE_PROFILES["mems"], seed=0)
    model, thigh = load_model(default_weights("full")), ThighEstimator(load_thigh(default_thigh_weights()))
    calibrations = load_calibrations(default_calibrations("full"))
    start_s = recording.motion.n_frames / recording.motion.rate_hz / 2 - GAP_S / 2
    cases = {
        "clean": (),
        "upper body silent": (Silence(UPPER_BODY, start_s, start_s + GAP_S),),
        "right thigh silent": (Silence(("r_thigh",), start_s, start_s + GAP_S),),
    }
    print(f"{file.path.name}: silent from {start_s:.1f} s to {start_s + GAP_S:.1f} s of motion\n")
    print("| case | stretch | frames | fused RMSE | aepm RMSE | thigh RMSE | fused σ (deg) | statuses |")
    print("|---|---|---:|---:|---:|---:|---:|---|")
    for name, silences in cases.items():
        pipeline = DevicePipeline(PipelineSettings("full"), model, thigh, calibrations=calibrations)
        estimates = run_scenario(pipeline, suit, silences)
        series = fused_series(estimates, pipeline.fusion.filter.counters)
        t_s = np.array([e.t for e in estimates]) - suit.motion_start_s
        truth = truth_at(recording, suit, t_s + suit.motion_start_s)
        assert np.all(np.isfinite(series.fused.mean_deg)) and np.all(np.isfinite(series.fused.var_deg2))
        stretches = {"before": t_s < start_s, "silent": (t_s >= start_s) & (t_s < start_s + GAP_S),
                     "after +1 s": t_s >= start_s + GAP_S + 1.0}  # fmt: skip
        for stretch, mask in stretches.items():
            statuses = ", ".join(f"{s} {n}" for s, n in zip(*np.unique(series.status[mask], return_counts=True),
                                                              strict=True))  # fmt: skip
            print(f"| {name} | {stretch} | {mask.sum()} | {_rmse(series.fused.mean_deg[mask] - truth[mask]):.2f} "
                  f"| {_rmse(series.aepm.mean_deg[mask] - truth[mask]):.2f} "
                  f"| {_rmse(series.thigh.mean_deg[mask] - truth[mask]):.2f} "
                  f"| {np.sqrt(np.mean(series.fused.var_deg2[mask])):.2f} | {statuses} |")  # fmt: skip
        if silences:
            print(f"| {name} | recovery | | status ok for good {recovery_s(t_s, series.status, start_s + GAP_S):.2f} s "
                  "after the return | | | | |")  # fmt: skip
        if name == "upper body silent":
            args.out.mkdir(parents=True, exist_ok=True)
            figure = args.out / "degradation-upper-body.png"
            plot_fusion(truth, series, 50.0, f"{file.path.name}, full suit: upper-body sensors silent for 5 s",
                        figure, t0_s=float(t_s[0]), span_s=(start_s - 5.0, start_s + GAP_S + 5.0))  # fmt: skip
            print(f"\nfigure: {figure}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
