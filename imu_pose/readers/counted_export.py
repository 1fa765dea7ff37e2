"""What the Xsens and Movella exports share: Acc/Gyr/Mag columns, a 32-bit SampleTimeFine clock,
a 16-bit PacketCounter, a rate declared in a metadata line."""

from imu_pose.errors import MotionFileError
from imu_pose.readers.sensor_file import (
    SensorFile,
    checked_rate,
    declared_rate_hz,
    optional_vectors,
    sample_rows,
    unwrapped,
)
from imu_pose.readers.table import Table
from imu_pose.suit import ACC_UNITS, GYRO_UNITS

SAMPLE_TIME_FINE_PERIOD = 2.0**32
PACKET_COUNTER_PERIOD = 2.0**16
ACC, GYR, MAG = (["Acc_X", "Acc_Y", "Acc_Z"], ["Gyr_X", "Gyr_Y", "Gyr_Z"], ["Mag_X", "Mag_Y", "Mag_Z"])


def read_counted_export(table: Table, *, rate_key: str, sample_time_fine_s: float, gyro_unit: str,
                        units: dict[str, str], rate_hz: float | None) -> SensorFile:  # fmt: skip
    """The samples of an export whose time is ``SampleTimeFine`` (``sample_time_fine_s`` ticks)
    where it is filled in every sample row, else ``PacketCounter`` over the rate (the metadata line
    with ``rate_key``, else the suit's ``rate_hz``). ``gyro_unit``: the export's default, which
    the suit's ``units`` may override (and ``acc``, m/s² by default). A row without Acc or Gyr is a
    dropped sample (a gap)."""
    table.require(ACC + GYR)
    rows = sample_rows(table, ACC + GYR)
    declared, line = declared_rate_hz(table, rate_key)
    declared = declared or rate_hz
    if table.has("SampleTimeFine") and table.filled("SampleTimeFine")[rows].all():
        clock, tick_s, period = "SampleTimeFine", sample_time_fine_s, SAMPLE_TIME_FINE_PERIOD
    elif table.has("PacketCounter") and table.filled("PacketCounter")[rows].all():
        if declared is None:
            raise MotionFileError(table.path, f"time from PacketCounter needs the rate: no {rate_key} line and no "
                                  "rate_hz in the suit file", table.header_line)  # fmt: skip
        clock, tick_s, period = "PacketCounter", 1.0 / declared, PACKET_COUNTER_PERIOD
    else:
        raise MotionFileError(table.path, "no time: neither SampleTimeFine nor PacketCounter is filled in every "
                              "sample row", table.header_line)  # fmt: skip
    ticks = unwrapped(table, clock, rows, period)
    return SensorFile(
        table.path, ticks, tick_s, period, table.vectors(GYR, rows) * GYRO_UNITS[units.get("gyro", gyro_unit)],
        table.vectors(ACC, rows) * ACC_UNITS[units.get("acc", "m/s2")], optional_vectors(table, MAG, rows),
        checked_rate(table, clock, ticks, tick_s, declared, line), clock,
    )  # fmt: skip
