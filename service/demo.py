"""``kneestream demo``: what the project can do today, on the shared recordings.

It reads one walking trial from every dataset folder, reports what each holds, turns them into
the canonical joint angles of every preset, checks the right knee of one CMU walk read from two
formats against each other and draws the knee curves.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: the demo runs on machines without a display
import matplotlib.pyplot as plt
import numpy as np

from imu_pose.alignment import aligned_rmse
from imu_pose.canonical import segment_orientations
from imu_pose.datasets import default_data_root, describe
from imu_pose.inspection import summarise
from imu_pose.presets import PRESETS, joint_tokens, knee_flexion_deg
from imu_pose.recording import load_recording

_TRIALS = (
    ("h36m/S5/walking_1.txt.xz", "Human3.6M S5 walking_1"),
    ("cmu_expmap/train/walking/walking_4.txt.xz", "CMU 07_01 (exp-map)"),
    ("cmu_bvh/07_01.bvh.gz", "CMU 07_01 (BVH)"),
    ("bandai1/dataset-1_walk_normal_001.bvh.gz", "Bandai walk normal 001"),
)
CMU_HINT = (
    "the CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu) is free for all uses; "
    "its BVH conversion (cgspeed) gives files this command reads"
)


def run_demo(data_root: Path | None, out_dir: Path) -> int:
    root = data_root or default_data_root()
    if root is None or not root.is_dir():
        raise ValueError(f"no shared data folder found; pass --data DIR. For free mocap: {CMU_HINT}")
    out_dir.mkdir(parents=True, exist_ok=True)
    curves: dict[str, tuple[np.ndarray, float]] = {}
    for relative, title in _TRIALS:
        path = root / relative
        if not path.is_file():
            print(f"-- {title}: {relative} not in {root}, skipped")
            continue
        known = describe(path)
        assert known is not None
        recording = load_recording(path, known.format, known.rig, rate_hz=known.rate_hz)
        print(f"== {title}")
        print(summarise(recording).as_text())
        orientations = segment_orientations(recording.motion, recording.rig)
        shapes = ", ".join(f"{name} {joint_tokens(orientations, p).shape}" for name, p in PRESETS.items())
        print(f"model tokens (frames, tokens, 3): {shapes}\n")
        curves[title] = (knee_flexion_deg(orientations), recording.motion.rate_hz)
    if not curves:
        raise ValueError(f"none of the demo recordings is in {root}. For free mocap: {CMU_HINT}")
    pair = ("CMU 07_01 (exp-map)", "CMU 07_01 (BVH)")
    if all(p in curves for p in pair):
        rmse, lag = aligned_rmse(curves[pair[0]][0], curves[pair[1]][0], max_lag=12)
        print(f"cross-format right-knee flexion, CMU 07_01: RMSE {rmse:.2f} deg at a lag of {lag} frames")
    figure, axes = plt.subplots(len(curves), 1, figsize=(10, 2.4 * len(curves)), squeeze=False)
    for axis, (title, (flexion, rate_hz)) in zip(axes[:, 0], curves.items(), strict=True):
        axis.plot(np.arange(len(flexion)) / rate_hz, flexion, lw=1)
        axis.set_title(title, fontsize=9)
        axis.set_ylabel("knee flexion (deg)")
    axes[-1, 0].set_xlabel("time (s)")
    figure.tight_layout()
    figure_path = out_dir / "knee_flexion.png"
    figure.savefig(figure_path, dpi=100)
    plt.close(figure)
    print(f"figure: {figure_path}")
    return 0
