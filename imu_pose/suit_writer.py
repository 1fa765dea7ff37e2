"""A synthetic suit written as a lab's exports would be, with its suit file and the knee truth.

So that every reader is tested end to end with a known truth: ``xsens-mt`` (MT Manager's tab-
separated text, rad/s, SampleTimeFine in 10 kHz ticks and a PacketCounter), ``movella-dot`` (the
DOT app's CSV, deg/s, SampleTimeFine in µs) and ``csv`` (time in ms, deg/s and g, declared in
the suit file's ``[columns]`` and ``[units]``). Counters start where the caller says (near a
wrap, to test it); a sensor may start late or end early (``trim_s``), as a file of another length;
dropped samples are missing rows. The truth CSV has ``t_s`` and ``right_knee_flexion_deg`` on the
recording's clock (0 at its earliest sample).
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from imu_pose.canonical import segment_orientations
from imu_pose.presets import knee_flexion_deg
from imu_pose.recording import Recording
from imu_pose.resample import resample
from imu_pose.suit import ACC_UNITS, FORMATS
from imu_pose.synthetic import SyntheticSuit

TRUTH_RATE_HZ = 50.0


@dataclass(frozen=True)
class ExportOptions:
    """How the exports count and where they start: defaults put a wrap of both counters inside."""

    sample_time_fine_start: int = 2**32 - 15_000  # in the format's ticks; 1.5 s (xsens) before a wrap
    packet_counter_start: int = 2**16 - 200
    trim_s: dict[str, tuple[float, float]] = field(default_factory=dict)  # segment -> (late start, early end)


def write_synthetic_suit(suit: SyntheticSuit, recording: Recording, folder: Path, file_format: str,
                         calibration: str, options: ExportOptions | None = None) -> Path:  # fmt: skip
    """The exports, ``suit.toml`` and ``truth.csv`` in ``folder``; returns the suit file's path."""
    if file_format not in FORMATS:
        raise ValueError(f"unknown suit format {file_format!r}: one of {', '.join(FORMATS)}")
    options = options or ExportOptions()
    folder.mkdir(parents=True, exist_ok=True)
    writer = {"xsens-mt": _xsens_mt, "movella-dot": _movella_dot, "csv": _csv}[file_format]
    extension = {"xsens-mt": "txt", "movella-dot": "csv", "csv": "csv"}[file_format]
    lines = [f'format = "{file_format}"', f'calibration = "{calibration}"', "", "[sensors]"]
    for segment, stream in suit.streams.items():
        late_s, early_s = options.trim_s.get(segment, (0.0, 0.0))
        kept = (stream.t_s >= stream.t_s[0] + late_s) & (stream.t_s <= stream.t_s[-1] - early_s)
        name = f"{segment}.{extension}"
        rows = (np.round(stream.t_s[kept] * suit.rate_hz).astype(np.int64), stream.t_s[kept],
                stream.gyr_rad_s[kept], stream.acc_m_s2[kept], stream.mag_ut[kept])  # fmt: skip
        (folder / name).write_text(writer(rows, suit.rate_hz, options))
        lines.append(f'{segment} = "{name}"')
    if file_format == "csv":
        lines += ["", "[columns]", 'time = "time_ms"', 'gyro = ["gx", "gy", "gz"]', 'acc = ["ax", "ay", "az"]',
                  'mag = ["mx", "my", "mz"]', "", "[units]", 'time = "ms"', 'gyro = "deg/s"', 'acc = "g"']  # fmt: skip
    (folder / "suit.toml").write_text("\n".join(lines) + "\n")
    write_truth(recording, suit.motion_start_s, folder / "truth.csv")
    return folder / "suit.toml"


def write_truth(recording: Recording, motion_start_s: float, path: Path) -> None:
    """The recording's right-knee flexion at ``TRUTH_RATE_HZ`` from ``motion_start_s``."""
    flexion_deg = knee_flexion_deg(segment_orientations(resample(recording.motion, TRUTH_RATE_HZ), recording.rig))
    t_s = motion_start_s + np.arange(len(flexion_deg)) / TRUTH_RATE_HZ
    body = "\n".join(f"{t:.6f},{a:.6f}" for t, a in zip(t_s, flexion_deg, strict=True))
    path.write_text("t_s,right_knee_flexion_deg\n" + body + "\n")


def _numbers(*columns: np.ndarray) -> list[str]:
    """Each row of the (N, k) columns as cells, to 10 significant digits."""
    return [[f"{x:.10g}" for x in row] for row in np.column_stack(columns)]  # type: ignore[misc]


_COUNTED_HEADER = ["PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X", "Gyr_Y", "Gyr_Z",
                   "Mag_X", "Mag_Y", "Mag_Z"]  # fmt: skip


def _counted(rows: tuple, options: ExportOptions, preamble: list[str], delimiter: str, ticks_per_s: float,
             gyro_per_rad_s: float) -> str:  # fmt: skip
    """An Xsens-style export: the preamble, the header, PacketCounter, SampleTimeFine, Acc, Gyr, Mag."""
    index, t_s, gyr, acc, mag = rows
    counter = (options.packet_counter_start + index) % 2**16
    fine = (options.sample_time_fine_start + np.round(t_s * ticks_per_s).astype(np.int64)) % 2**32
    cells = _numbers(acc, gyr * gyro_per_rad_s, mag)
    body = [delimiter.join([str(c), str(f), *row]) for c, f, row in zip(counter, fine, cells, strict=True)]
    return "\n".join([*preamble, delimiter.join(_COUNTED_HEADER), *body]) + "\n"


def _xsens_mt(rows: tuple, rate_hz: float, options: ExportOptions) -> str:
    comments = ["// Start Time: Unknown", f"// Update Rate: {rate_hz:.1f}Hz", "// Filter Profile: human (46.1)",
                "// Option Flags: AHS Disabled ICC Disabled", "// Firmware Version: 4.0.2"]  # fmt: skip
    return _counted(rows, options, comments, "\t", 1e4, 1.0)


def _movella_dot(rows: tuple, rate_hz: float, options: ExportOptions) -> str:
    metadata = ["DeviceTag:,1", "FirmwareVersion:,2.6.0", "SyncStatus:,Synced", f"OutputRate:,{rate_hz:g}Hz",
                "FilterProfile:,General", ""]  # fmt: skip
    return _counted(rows, options, metadata, ",", 1e6, float(np.degrees(1.0)))


def _csv(rows: tuple, rate_hz: float, options: ExportOptions) -> str:
    _, t_s, gyr, acc, mag = rows
    body = [",".join(cells) for cells in _numbers(t_s * 1e3, np.degrees(gyr), acc / ACC_UNITS["g"], mag)]
    return "\n".join(["time_ms,gx,gy,gz,ax,ay,az,mx,my,mz", *body]) + "\n"
