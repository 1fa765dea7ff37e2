"""Stand-walk against tpose-moves on synthetic suits made from mocap walks (docs/recordings.md).

    python scripts/stand_walk_figures.py [--seeds 0 1 2]

Per walk, preset and seed (the sensor mountings, any orientation, and the mems noise): the facing
error of stand-walk, the segment orientation rms (mean over segments) and the fused knee flexion
RMSE of each protocol, as a markdown table.
"""

import argparse

import numpy as np

from aepm.weights import default_weights, load_model
from fusion.thigh_training import load_thigh
from fusion.variance import SourceCalibrations
from fusion.weights import calibrations_for, default_thigh_weights
from imu_pose.datasets import describe, require_data_root
from service.protocol_comparison import compare

WALKS = ("bandai1/dataset-1_walk_normal_001.bvh.gz", "cmu_bvh/12_02.bvh.gz")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    root = require_data_root(None)
    print(
        "| walk | preset | seed | facing error stand-walk (deg) | segment rms tpose-moves / stand-walk (deg) "
        "| knee RMSE tpose-moves / stand-walk (deg) |"
    )
    print("|---|---|---|---|---|---|")
    thigh_path = default_thigh_weights()
    for preset in ("legs4", "sparse8", "full"):
        weights = default_weights(preset)
        model, thigh = load_model(weights), load_thigh(thigh_path)
        calibrations = calibrations_for(weights, thigh_path)[1] or SourceCalibrations()
        for walk in WALKS:
            for seed in args.seeds:
                r = compare(describe(root / walk), preset, seed, model, thigh, calibrations)
                tpose, stand = r["tpose-moves"], r["stand-walk"]
                seg = [np.mean(list(x["segment_rms_deg"].values())) for x in (tpose, stand)]
                print(
                    f"| {walk.split('/')[-1]} | {preset} | {seed} | {stand['facing_error_deg']:+.2f} | "
                    f"{seg[0]:.2f} / {seg[1]:.2f} | {tpose['knee_rmse_deg']:.2f} / {stand['knee_rmse_deg']:.2f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
