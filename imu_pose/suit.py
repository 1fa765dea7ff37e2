"""The suit file: which export holds which segment's sensor, in which format, and how to read it.

A TOML file (``docs/recordings.md``); paths in it are relative to the suit file::

    format = "xsens-mt"          # or "movella-dot", "csv"
    calibration = "stand-walk"   # or "tpose-moves"
    rate_hz = 100.0              # optional: where no file says it and the time is a packet counter
    [sensors]
    pelvis = "trial-000_00B40B91.txt"
    l_thigh = "trial-000_00B40C45.txt"
    [columns]                    # csv only: time, and three columns per quantity (mag optional)
    time = "t"
    gyro = ["gx", "gy", "gz"]
    acc = ["ax", "ay", "az"]
    [units]                      # where they differ from the format's (imu_pose.readers)
    gyro = "deg/s"

Anything else fails in one line naming the suit file (``MotionFileError``).
"""

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from imu_pose.calibration_protocol import PROTOCOLS
from imu_pose.errors import MotionFileError
from imu_pose.segments import SEGMENTS

FORMATS = ("xsens-mt", "movella-dot", "csv")
# unit name -> factor to the wire format's unit (s, rad/s, m/s²; a magnetometer's unit is any)
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
GYRO_UNITS = {"rad/s": 1.0, "deg/s": 3.141592653589793 / 180.0}
ACC_UNITS = {"m/s2": 1.0, "m/s^2": 1.0, "m/s²": 1.0, "g": 9.80665}
MAG_UNITS = ("uT", "µT", "arbitrary")
_UNITS = {"time": TIME_UNITS, "gyro": GYRO_UNITS, "acc": ACC_UNITS, "mag": dict.fromkeys(MAG_UNITS, 1.0)}
_KEYS = {"format", "calibration", "rate_hz", "sensors", "columns", "units"}


@dataclass(frozen=True)
class Suit:
    """A suit file read and checked: its sensors' exports and how to read them."""

    path: Path
    format: str
    calibration: str
    sensors: dict[str, Path]  # segment -> its export (resolved against the suit file's folder)
    rate_hz: float | None = None
    columns: "Columns | None" = None
    units: dict[str, str] = field(default_factory=dict)  # quantity -> unit, as given


@dataclass(frozen=True)
class Columns:
    """A ``csv`` suit's column names."""

    time: str
    gyro: tuple[str, str, str]
    acc: tuple[str, str, str]
    mag: tuple[str, str, str] | None = None


def load_suit(path: str | Path) -> Suit:
    """The suit file at ``path``, checked; ``MotionFileError`` (one line) when it is not one."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MotionFileError(path, "no such suit file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise MotionFileError(path, f"cannot read the suit file ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise MotionFileError(path, f"not TOML: {error}") from None
    if unknown := sorted(set(data) - _KEYS):
        raise MotionFileError(path, f"unknown key {unknown[0]!r} (known: {', '.join(sorted(_KEYS))})")
    file_format = _choice(path, data, "format", FORMATS, None)
    calibration = _choice(path, data, "calibration", PROTOCOLS, "tpose-moves")
    rate_hz = data.get("rate_hz")
    if rate_hz is not None and (isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or rate_hz <= 0):
        raise MotionFileError(path, f"rate_hz must be a positive number of Hz, not {rate_hz!r}")
    return Suit(path, file_format, calibration, _sensors(path, data.get("sensors")),
                None if rate_hz is None else float(rate_hz), _columns(path, data.get("columns"), file_format),
                _units(path, data.get("units", {})))  # fmt: skip


def _choice(path: Path, data: dict, key: str, choices: tuple[str, ...], default: str | None) -> str:
    value = data.get(key, default)
    if value not in choices:
        given = "missing" if value is None else f"{value!r}"
        raise MotionFileError(path, f"{key} is {given}: one of {', '.join(choices)}")
    return value


def _sensors(path: Path, sensors: object) -> dict[str, Path]:
    if not isinstance(sensors, dict) or not sensors:
        raise MotionFileError(path, 'no [sensors] table naming each segment\'s file (pelvis = "...")')
    out = {}
    for segment, file in sensors.items():
        if segment not in SEGMENTS:
            raise MotionFileError(path, f"[sensors] {segment!r} is no segment (one of {', '.join(SEGMENTS)})")
        if not isinstance(file, str) or not file:
            raise MotionFileError(path, f"[sensors] {segment} must be a file name, not {file!r}")
        resolved = (path.parent / file).resolve()
        if not resolved.is_file():
            raise MotionFileError(path, f"[sensors] {segment}: no such file {resolved}")
        out[segment] = resolved
    return out


def _columns(path: Path, columns: object, file_format: str) -> Columns | None:
    if file_format != "csv":
        if columns is not None:
            raise MotionFileError(path, f"[columns] is for csv suits; {file_format} names its own columns")
        return None
    if not isinstance(columns, dict) or "time" not in columns or "gyro" not in columns or "acc" not in columns:
        raise MotionFileError(path, "a csv suit needs [columns] with time, gyro and acc (mag optional)")
    if unknown := sorted(set(columns) - {"time", "gyro", "acc", "mag"}):
        raise MotionFileError(path, f"[columns] {unknown[0]!r}: only time, gyro, acc and mag")
    if not isinstance(columns["time"], str):
        raise MotionFileError(path, "[columns] time must be one column name")
    triples = {}
    for quantity in ("gyro", "acc", "mag"):
        names = columns.get(quantity)
        if names is None:
            continue
        if not (isinstance(names, list) and len(names) == 3 and all(isinstance(n, str) for n in names)):
            raise MotionFileError(path, f"[columns] {quantity} must be three column names (x, y, z)")
        triples[quantity] = tuple(names)
    return Columns(columns["time"], triples["gyro"], triples["acc"], triples.get("mag"))


def _units(path: Path, units: object) -> dict[str, str]:
    if not isinstance(units, dict):
        raise MotionFileError(path, '[units] must be a table (gyro = "deg/s")')
    for quantity, unit in units.items():
        if quantity not in _UNITS:
            raise MotionFileError(path, f"[units] {quantity!r}: only {', '.join(_UNITS)}")
        if unit not in _UNITS[quantity]:
            raise MotionFileError(path, f"[units] {quantity} = {unit!r}: one of {', '.join(_UNITS[quantity])}")
    return dict(units)
