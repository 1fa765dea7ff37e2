"""``movella-dot``: the Movella DOT app's CSV export, one file per sensor.

Metadata lines (``DeviceTag:,1``, ``OutputRate:,60Hz``, ...), then a header row and
comma-separated values: ``PacketCounter``, ``SampleTimeFine`` (µs, 32 bits, the sensors' synced
clock), ``Acc_X..Z`` (m/s², specific force with gravity: ``FreeAcc`` has it removed and is no
substitute), ``Gyr_X..Z`` (deg/s), ``Mag_X..Z`` (arbitrary units), ``Euler_*``/``Quat_*`` (the
device's own fusion, not read). A rad/s or g export must say so in the suit's ``[units]``.

Time: ``SampleTimeFine`` where it is filled in every sample row, else ``PacketCounter`` (16
bits) over the rate (``OutputRate``, or the suit's ``rate_hz``).
"""

from pathlib import Path

from imu_pose.readers.counted_export import read_counted_export
from imu_pose.readers.sensor_file import SensorFile
from imu_pose.readers.table import read_table

SAMPLE_TIME_FINE_S = 1e-6


def read_movella_dot(path: Path, units: dict[str, str], rate_hz: float | None = None) -> SensorFile:
    """One DOT export; ``units`` the suit's, ``rate_hz`` the suit's declared rate."""
    table = read_table(path, lambda names: "PacketCounter" in names or "SampleTimeFine" in names)
    return read_counted_export(table, rate_key="OutputRate", sample_time_fine_s=SAMPLE_TIME_FINE_S,
                               gyro_unit="deg/s", units=units, rate_hz=rate_hz)  # fmt: skip
