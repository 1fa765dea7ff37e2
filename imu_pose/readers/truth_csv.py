"""The knee truth of a recording: a CSV with a header and the columns ``t_s`` (the recording's
clock, s) and ``right_knee_flexion_deg`` (others ignored), from optical mocap or a goniometer."""

from pathlib import Path

import numpy as np

from imu_pose.errors import MotionFileError
from imu_pose.readers.sensor_file import unwrapped
from imu_pose.readers.table import read_table

TIME, FLEXION = "t_s", "right_knee_flexion_deg"


def read_truth_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(N,) times (s, increasing) and (N,) right-knee flexion (deg); rows with the flexion empty
    are frames without a truth (the markers hidden), left out."""
    table = read_table(Path(path), lambda names: TIME in names)
    table.require([TIME, FLEXION])
    rows = np.flatnonzero(table.filled(FLEXION))
    if not len(rows):
        raise MotionFileError(path, f"no row has {FLEXION} filled", table.header_line)
    return unwrapped(table, TIME, rows, None), table.numbers(FLEXION, rows)
