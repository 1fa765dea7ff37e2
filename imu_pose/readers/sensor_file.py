"""One sensor's export read: its samples in the wire format's units, and its clock as the file counts it.

Readers turn each export into a :class:`SensorFile`; ``imu_pose.readers.suit_recording`` puts
the files of a suit on one clock. A clock is a counter of ``tick_s`` seconds that may wrap around
at ``period_ticks`` (Xsens' SampleTimeFine: 10 kHz ticks, 32 bits; a 16-bit PacketCounter: one
sample a tick), or a time column (no wrap). Within a file the counter is unwrapped here: a step
back of more than half the period is a counter that jumped back, a step of zero a repeated
sample, either one line naming the file, line and column. A step of more than one sample is a gap
(dropped packets), kept as such.
"""

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from imu_pose.errors import MotionFileError
from imu_pose.readers.table import Table

# A declared rate this far from the time stamps' median step is a wrong declaration (or a wrong
# unit): a malformed file, not a clock to trust.
RATE_TOLERANCE = 0.05


@dataclass(frozen=True)
class SensorFile:
    path: Path
    ticks: np.ndarray  # (N,) unwrapped counter or time, increasing
    tick_s: float
    period_ticks: float | None  # where the counter wraps; None for a time column
    gyr_rad_s: np.ndarray  # (N, 3)
    acc_m_s2: np.ndarray  # (N, 3) specific force, +g up at rest
    mag: np.ndarray | None  # (N, 3) in the export's unit, or None
    rate_hz: float  # samples per second, declared or measured
    clock: str  # the column the time came from


def unwrapped(table: Table, column: str, rows: np.ndarray, period_ticks: float | None) -> np.ndarray:
    """Column ``column`` of ``rows`` as an increasing counter: wraps undone, a step back or a
    repeat refused with its line."""
    raw = table.numbers(column, rows)
    steps = np.diff(raw)
    if period_ticks is not None:
        steps = np.mod(steps, period_ticks)
        back = steps > period_ticks / 2
    else:
        back = steps < 0
    bad = np.flatnonzero(back | (steps == 0))
    if len(bad):
        k = int(bad[0]) + 1
        what = "repeats the sample before" if steps[k - 1] == 0 else f"goes back (from {raw[k - 1]:g} to {raw[k]:g})"
        noun = "time" if period_ticks is None else "counter"
        raise MotionFileError(table.path, f"column {column}: the {noun} {what}", int(table.lines[rows[k]]))
    return np.concatenate([[raw[0]], raw[0] + np.cumsum(steps)]) if len(raw) else raw


def checked_rate(table: Table, column: str, ticks: np.ndarray, tick_s: float, declared_hz: float | None,
                 where: int | None) -> float:  # fmt: skip
    """The rate: the declared one, checked against the time stamps' median step, else the measured
    one. ``where``: the line that declares it (for the error)."""
    if len(ticks) < 2:
        if declared_hz is None:
            raise MotionFileError(table.path, "one sample and no declared rate: no rate to read")
        return declared_hz
    measured_hz = 1.0 / (float(np.median(np.diff(ticks))) * tick_s)
    if declared_hz is not None and abs(measured_hz / declared_hz - 1.0) > RATE_TOLERANCE:
        raise MotionFileError(
            table.path, f"column {column}: the time stamps' median step is {1e3 / measured_hz:.3g} ms "
            f"({measured_hz:.4g} Hz), not the declared {declared_hz:g} Hz", where,
        )  # fmt: skip
    return declared_hz or round(measured_hz, 1)  # a nominal rate: jittered stamps give 100.013 Hz


def declared_rate_hz(table: Table, key: str) -> tuple[float | None, int | None]:
    """(rate, line) from a metadata line ``<key> 100.0Hz`` (``// Update Rate: 100.0Hz``,
    ``OutputRate:,60Hz``), or (None, None)."""
    for line, text in table.metadata:
        if key.lower().replace(" ", "") in text.lower().replace(" ", ""):
            found = re.search(r"(\d+(?:\.\d*)?)\s*hz", text, re.IGNORECASE)
            rate = float(found.group(1)) if found else None
            if rate is None or not rate > 0:
                raise MotionFileError(table.path, f"cannot read a rate from {text!r}", line)
            return rate, line
    return None, None


def sample_rows(table: Table, needed: list[str]) -> np.ndarray:
    """The rows with every column of ``needed`` filled: a packet without them is a dropped sample."""
    filled = np.ones(len(table.cells), dtype=bool)
    for name in needed:
        filled &= table.filled(name)
    rows = np.flatnonzero(filled)
    if not len(rows):
        raise MotionFileError(table.path, f"no row has all of {', '.join(needed)} filled", table.header_line)
    return rows


def optional_vectors(table: Table, names: list[str], rows: np.ndarray) -> np.ndarray | None:
    """The columns where the file has them filled in every sample row, else None (a 6-axis export,
    or a magnetometer only now and then: the filter then runs without it)."""
    if not all(table.has(n) and table.filled(n)[rows].all() for n in names):
        return None
    return table.vectors(names, rows)
