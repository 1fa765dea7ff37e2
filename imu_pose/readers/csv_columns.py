"""``csv``: any CSV (or tab-separated) table with a header row, its columns named in the suit file.

``[columns]`` names the time column and three columns each for the gyroscope, the accelerometer
and, optionally, the magnetometer; ``[units]`` their units (default s, rad/s, m/s², arbitrary).
The accelerometer must be the specific force (gravity included, +g up at rest). Lines before the
header row (the first with the time column's name) are skipped; a row with the gyroscope or
accelerometer empty is a dropped sample; the time must increase from row to row.
"""

from pathlib import Path

from imu_pose.readers.sensor_file import SensorFile, checked_rate, optional_vectors, sample_rows, unwrapped
from imu_pose.readers.table import read_table
from imu_pose.suit import ACC_UNITS, GYRO_UNITS, TIME_UNITS, Columns


def read_csv_columns(path: Path, columns: Columns, units: dict[str, str], rate_hz: float | None = None) -> SensorFile:
    """One CSV of the suit's ``columns`` and ``units``; ``rate_hz`` the suit's declared rate."""
    table = read_table(path, lambda names: columns.time in names)
    gyro, acc = list(columns.gyro), list(columns.acc)
    table.require([columns.time, *gyro, *acc, *(columns.mag or ())])
    rows = sample_rows(table, [*gyro, *acc])
    ticks = unwrapped(table, columns.time, rows, None)
    tick_s = TIME_UNITS[units.get("time", "s")]
    return SensorFile(
        Path(path), ticks, tick_s, None, table.vectors(gyro, rows) * GYRO_UNITS[units.get("gyro", "rad/s")],
        table.vectors(acc, rows) * ACC_UNITS[units.get("acc", "m/s2")],
        None if columns.mag is None else optional_vectors(table, list(columns.mag), rows),
        checked_rate(table, columns.time, ticks, tick_s, rate_hz, None), columns.time,
    )  # fmt: skip
