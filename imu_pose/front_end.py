"""The whole IMU front end on recorded streams: filter, align, calibrate, segment orientations.

Streams share one clock but may drop samples independently; each sensor's filter output is
slerped onto a common grid before calibration, and onto the model's frame times after it.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from imu_pose.calibration import Calibration, CalibrationError, CalibrationSettings, calibrate, check_still
from imu_pose.canonical import SegmentOrientations
from imu_pose.orientation import OrientationFilter, OrientationSettings
from imu_pose.synthetic import SensorStream

# The poses after the still one that tell the facing: the first span that does (a live stream
# stays calibrating until then).
FACING_WINDOWS_S = (6.0, 12.0, 24.0, 48.0)


@dataclass(frozen=True)
class FrontEndResult:
    calibration: Calibration
    orientations: SegmentOrientations  # at the requested frame times


def _filtered(stream: SensorStream, rate_hz: float, use_mag: bool, settings: OrientationSettings) -> Rotation:
    wxyz = OrientationFilter(rate_hz, use_mag=use_mag, settings=settings).update_batch(
        stream.gyr_rad_s, stream.acc_m_s2, stream.mag_ut if use_mag else None
    )
    return Rotation.from_quat(wxyz[:, [1, 2, 3, 0]])


def _on_grid(times_s: np.ndarray, rotations: Rotation, grid_s: np.ndarray) -> Rotation:
    return Slerp(times_s, rotations)(np.clip(grid_s, times_s[0], times_s[-1]))


def run_front_end(
    streams: dict[str, SensorStream],
    rate_hz: float,
    still_span_s: tuple[float, float],
    frame_times_s: np.ndarray,
    *,
    use_mag: bool = True,
    orientation_settings: OrientationSettings | None = None,
    calibration_settings: CalibrationSettings | None = None,
) -> FrontEndResult:
    """Segment orientations at ``frame_times_s`` from the streams, calibrated on the still span."""
    orientation_settings = orientation_settings or OrientationSettings()
    filtered = {s: _filtered(stream, rate_hz, use_mag, orientation_settings) for s, stream in streams.items()}
    start, end = still_span_s
    still_grid = np.arange(start, end, 1.0 / rate_hz)

    def wxyz(rotations: Rotation) -> np.ndarray:
        return rotations.as_quat()[:, [3, 0, 1, 2]]

    still_mask = {s: (st.t_s >= start) & (st.t_s < end) for s, st in streams.items()}
    check_still(
        {s: st.gyr_rad_s[still_mask[s]] for s, st in streams.items()},
        {s: st.acc_m_s2[still_mask[s]] for s, st in streams.items()},
        rate_hz,
        calibration_settings or CalibrationSettings(),
    )
    still = {s: wxyz(_on_grid(streams[s].t_s, r, still_grid)) for s, r in filtered.items()}
    stream_end = min(st.t_s[-1] for st in streams.values())
    for window_s in FACING_WINDOWS_S:
        motion_grid = np.arange(end, min(end + window_s, stream_end), 1.0 / rate_hz)
        motion = {s: wxyz(_on_grid(streams[s].t_s, r, motion_grid)) for s, r in filtered.items()}
        try:
            calibration = calibrate(still, motion, calibration_settings)
            break
        except CalibrationError:
            if window_s == FACING_WINDOWS_S[-1] or end + window_s >= stream_end:
                raise
    frames = {s: wxyz(_on_grid(streams[s].t_s, r, frame_times_s)) for s, r in filtered.items()}
    frame_rate_hz = 1.0 / float(np.median(np.diff(frame_times_s))) if len(frame_times_s) > 1 else 0.0
    return FrontEndResult(calibration, calibration.segment_orientations(frames, frame_rate_hz))
