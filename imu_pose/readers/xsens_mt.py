"""``xsens-mt``: an MT Manager ASCII export (MTw Awinda, MTi), one file per sensor.

``//`` comment lines (``// Update Rate: 100.0Hz`` gives the rate), then a header row and tab- or
comma-separated values: ``PacketCounter``, ``SampleTimeFine``, ``Acc_X..Z``, ``Gyr_X..Z``,
``Mag_X..Z`` and others (``FreeAcc_*``, ``Quat_*``, ``Roll``/``Pitch``/``Yaw``: the device's own
fusion, not read). Assumed, as MT Manager exports by default: ``Acc`` the calibrated specific
force in m/s² (+9.81 along the sensor's up axis at rest; ``FreeAcc`` is without gravity and is no
substitute), ``Gyr`` in rad/s, ``Mag`` in normalised arbitrary units (any consistent unit does). A
deg/s or g export must say so in the suit's ``[units]``.

Time: ``SampleTimeFine`` (10 kHz ticks of the Awinda master's clock, shared by its sensors, 32
bits) where it is filled in every sample row, else ``PacketCounter`` (16 bits) over the rate.
"""

from pathlib import Path

from imu_pose.readers.counted_export import read_counted_export
from imu_pose.readers.sensor_file import SensorFile
from imu_pose.readers.table import read_table

SAMPLE_TIME_FINE_S = 1e-4


def read_xsens_mt(path: Path, units: dict[str, str], rate_hz: float | None = None) -> SensorFile:
    """One MT Manager export; ``units`` the suit's, ``rate_hz`` the suit's declared rate."""
    table = read_table(path, lambda names: "Acc_X" in names or "Gyr_X" in names or "PacketCounter" in names,
                       comment="//")  # fmt: skip
    return read_counted_export(table, rate_key="Update Rate", sample_time_fine_s=SAMPLE_TIME_FINE_S,
                               gyro_unit="rad/s", units=units, rate_hz=rate_hz)  # fmt: skip
