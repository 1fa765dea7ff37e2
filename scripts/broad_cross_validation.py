"""Leave-one-trial-out choice of the orientation filter's settings on the shared BROAD trials.

For each trial left out, the settings of ``imu_pose.broad.settings_grid()`` (VQF's defaults, the
tau_acc 6 s kneestream shipped before, then tau_acc x tau_mag x rest bias, motion bias and
magnetic disturbance rejection on or off) with the lowest mean total orientation RMSE over the
other trials are scored on it; the cross-validated figure is the mean over left-out trials.
Beside it, scored on every trial: VQF's defaults, tau_acc 6 s, Madgwick (ahrs, its default gain)
and the settings kneestream ships now.

Rule for the shipped settings, fixed before the figure was computed: the settings chosen by the
most folds (ties: the earlier in the grid, which starts with VQF's defaults) if the
cross-validated mean beats VQF's defaults' mean by more than MARGIN_DEG, else VQF's defaults.

    python scripts/broad_cross_validation.py [--data ../shared/data/broad] [--no-madgwick]
"""

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from imu_pose.broad import (
    TAU_ACC_6,
    VQF_DEFAULTS,
    error_table,
    leave_one_trial_out,
    load_trial,
    madgwick_wxyz,
    orientation_error,
    settings_grid,
    settings_label,
    shipped_choice,
)
from imu_pose.orientation import OrientationSettings

MARGIN_DEG = 0.05  # below this, nine trials cannot tell two settings apart


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("../shared/data/broad"))
    parser.add_argument("--no-madgwick", action="store_true", help="leave Madgwick out (it takes ~10 s a trial)")
    args = parser.parse_args()
    paths = sorted(args.data.glob("*.mat"))
    if len(paths) < 2:
        sys.exit(f"{args.data}: fewer than two BROAD trials (*.mat)")
    trials = [load_trial(p) for p in paths]
    grid = settings_grid()
    shipped = OrientationSettings()
    if shipped not in grid:
        grid.append(shipped)
    errors = error_table(trials, grid)  # (settings, trials, [total, heading, inclination])
    chosen = leave_one_trial_out(errors[:, :, 0])
    columns = {
        "cross-validated": errors[chosen, np.arange(len(trials))],
        "vqf_defaults": errors[grid.index(VQF_DEFAULTS)],
        "tau_acc_6": errors[grid.index(TAU_ACC_6)],
    }
    if not args.no_madgwick:
        columns["madgwick"] = np.array([list(vars(orientation_error(madgwick_wxyz(t), t)).values()) for t in trials])
    columns["shipped"] = errors[grid.index(shipped)]

    print(f"BROAD, {len(trials)} trials, leave-one-trial-out over {len(grid)} settings; 9-axis RMSE (deg)")
    print("total / heading / inclination over the motion phases")
    width = 19
    print("trial".ljust(44) + "".join(f"{name:>{width}}" for name in columns) + "  chosen in the fold")
    rows = [(t.name, j) for j, t in enumerate(trials)]
    for name, j in rows:
        cells = "".join(f"{'{:.2f}/{:.2f}/{:.2f}'.format(*c[j]):>{width}}" for c in columns.values())
        print(name[:44].ljust(44) + cells + "  " + settings_label(grid[chosen[j]]))
    means = {name: c.mean(axis=0) for name, c in columns.items()}
    print("mean".ljust(44) + "".join(f"{'{:.2f}/{:.2f}/{:.2f}'.format(*m):>{width}}" for m in means.values()))

    print("\nfolds choosing each settings:")
    for index, count in Counter(chosen.tolist()).most_common():
        print(f"  {count} x {settings_label(grid[index])}  (all trials: {errors[index, :, 0].mean():.2f})")
    best = int(np.argmin(errors[:, :, 0].mean(axis=1)))
    print(f"best on all trials (in-sample, not a figure): {settings_label(grid[best])} "
          f"{errors[best, :, 0].mean():.2f}")  # fmt: skip
    cv, defaults = means["cross-validated"][0], means["vqf_defaults"][0]
    ship = shipped_choice(chosen, cv, defaults, MARGIN_DEG)
    print(f"rule: cross-validated {cv:.2f} against VQF's defaults {defaults:.2f} (margin {MARGIN_DEG}): "
          f"ship {settings_label(grid[ship])}; kneestream ships {settings_label(shipped)}")  # fmt: skip


if __name__ == "__main__":
    main()
