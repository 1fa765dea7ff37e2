"""A suit's exports read and put on one clock: the recording the commands replay, score and inspect.

Sensors share one clock (the Awinda master's, the DOTs' synced one, the CSV's time column): each
file's first count is brought within half a wrap of the earliest file's (a file may start after
another's counter wrapped), and the recording's time 0 is its earliest sample. Files of different
lengths or start counters are so aligned by their counts, not by row; each keeps its own gaps.
Every sensor must run at one rate (the daemon does not resample).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imu_pose.errors import MotionFileError
from imu_pose.readers.csv_columns import read_csv_columns
from imu_pose.readers.movella_dot import read_movella_dot
from imu_pose.readers.sensor_file import RATE_TOLERANCE, SensorFile
from imu_pose.readers.xsens_mt import read_xsens_mt
from imu_pose.suit import Suit, load_suit


@dataclass(frozen=True)
class SensorStream:
    """One sensor's samples in the wire format: time (s, the recording's clock), gyroscope (rad/s),
    specific force (m/s²), magnetometer (any unit) or None; in the sensor's own frame."""

    t_s: np.ndarray
    gyr_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    mag: np.ndarray | None
    clock: str  # the column the time came from


@dataclass(frozen=True)
class SuitRecording:
    suit: Suit
    rate_hz: float
    streams: dict[str, SensorStream]

    @property
    def has_mag(self) -> bool:
        """Whether every sensor has a magnetometer (the filters use it only then)."""
        return all(s.mag is not None for s in self.streams.values())


def read_file(suit: Suit, segment: str) -> SensorFile:
    """One of the suit's exports, read by its format's reader."""
    path = suit.sensors[segment]
    if suit.format == "xsens-mt":
        return read_xsens_mt(path, suit.units, suit.rate_hz)
    if suit.format == "movella-dot":
        return read_movella_dot(path, suit.units, suit.rate_hz)
    assert suit.columns is not None  # load_suit asks a csv suit for them
    return read_csv_columns(path, suit.columns, suit.units, suit.rate_hz)


def read_suit(path: str | Path) -> SuitRecording:
    """The suit file at ``path`` and every export it names, on one clock; ``MotionFileError``
    (one line: file, line, column) for anything malformed."""
    suit = load_suit(path)
    files = {segment: read_file(suit, segment) for segment in suit.sensors}
    rates = {segment: f.rate_hz for segment, f in files.items()}
    rate_hz = float(np.median(list(rates.values())))
    for segment, rate in rates.items():
        if abs(rate / rate_hz - 1.0) > RATE_TOLERANCE:
            raise MotionFileError(files[segment].path, f"runs at {rate:.4g} Hz, the suit's other sensors at "
                                  f"{rate_hz:.4g} Hz: kneestream takes one rate")  # fmt: skip
    reference = next(iter(files.values()))
    for f in files.values():
        if f.clock != reference.clock:  # counts of different clocks cannot be aligned
            raise MotionFileError(f.path, f"its time comes from {f.clock}, {reference.path.name}'s from "
                                  f"{reference.clock}: fill the same column in every file")  # fmt: skip
    starts = {}
    for segment, f in files.items():
        # the count nearest the reference's first, wraps allowed
        wraps = 0.0 if f.period_ticks is None else np.round((f.ticks[0] - reference.ticks[0]) / f.period_ticks)
        starts[segment] = f.ticks[0] - wraps * (f.period_ticks or 0.0)
    zero = min(starts.values())
    streams = {}
    for segment, f in files.items():
        t_s = (starts[segment] - zero + f.ticks - f.ticks[0]) * f.tick_s
        streams[segment] = SensorStream(t_s, f.gyr_rad_s, f.acc_m_s2, f.mag, f.clock)
    return SuitRecording(suit, rate_hz, streams)
