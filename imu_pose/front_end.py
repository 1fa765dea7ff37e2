"""The whole IMU front end on recorded streams: filter, align, calibrate, segment orientations.

Streams share one clock but may drop samples independently; each sensor's filter output is
slerped onto a common grid for calibration, and onto the model's frame times after it. The
filters settle on the still pose of the calibration protocol before they run on the rest, exactly
as the live path does when the still pose ends.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from imu_pose.calibration import Calibration, CalibrationSettings, calibrate, check_still
from imu_pose.calibration_protocol import facing_span_s as protocol_facing_span_s
from imu_pose.calibration_protocol import still_span_s as protocol_still_span_s
from imu_pose.canonical import SegmentOrientations
from imu_pose.orientation import OrientationFilter, OrientationSettings
from imu_pose.synthetic import SensorStream


@dataclass(frozen=True)
class FrontEndResult:
    calibration: Calibration
    orientations: SegmentOrientations  # at the requested frame times


def _filtered(
    stream: SensorStream, still: np.ndarray, rate_hz: float, use_mag: bool, settings: OrientationSettings
) -> tuple[np.ndarray, Rotation]:
    """Sample times from the still pose on and the filter's orientations then: settled on the
    still samples (``still`` a mask), then run over those after them."""
    orientation_filter = OrientationFilter(rate_hz, use_mag=use_mag, settings=settings)
    mag = stream.mag_ut if use_mag else None
    settled = orientation_filter.settle(
        stream.gyr_rad_s[still], stream.acc_m_s2[still], None if mag is None else mag[still]
    )
    after = stream.t_s >= stream.t_s[still][-1] + 1e-9
    moving = orientation_filter.update_batch(
        stream.gyr_rad_s[after], stream.acc_m_s2[after], None if mag is None else mag[after]
    )
    wxyz = np.concatenate([settled, moving])
    return np.concatenate([stream.t_s[still], stream.t_s[after]]), Rotation.from_quat(wxyz[:, [1, 2, 3, 0]])


def _on_grid(times_s: np.ndarray, rotations: Rotation, grid_s: np.ndarray) -> np.ndarray:
    """[w, x, y, z] orientations slerped onto ``grid_s``."""
    return Slerp(times_s, rotations)(np.clip(grid_s, times_s[0], times_s[-1])).as_quat()[:, [3, 0, 1, 2]]


def run_front_end(
    streams: dict[str, SensorStream],
    rate_hz: float,
    frame_times_s: np.ndarray,
    *,
    still_span_s: tuple[float, float] | None = None,
    facing_span_s: tuple[float, float] | None = None,
    use_mag: bool = True,
    orientation_settings: OrientationSettings | None = None,
    calibration_settings: CalibrationSettings | None = None,
) -> FrontEndResult:
    """Segment orientations at ``frame_times_s`` from streams that begin with the calibration
    protocol (its spans by default, stream time in seconds)."""
    orientation_settings = orientation_settings or OrientationSettings()
    start, end = still_span_s or protocol_still_span_s()
    still_mask = {s: (st.t_s >= start) & (st.t_s < end) for s, st in streams.items()}
    check_still(
        {s: st.gyr_rad_s[still_mask[s]] for s, st in streams.items()},
        {s: st.acc_m_s2[still_mask[s]] for s, st in streams.items()},
        rate_hz,
        calibration_settings or CalibrationSettings(),
    )
    filtered = {s: _filtered(st, still_mask[s], rate_hz, use_mag, orientation_settings) for s, st in streams.items()}
    still_grid = np.arange(start, end, 1.0 / rate_hz)
    facing_grid = np.arange(*(facing_span_s or protocol_facing_span_s()), 1.0 / rate_hz)
    calibration = calibrate(
        {s: _on_grid(t, r, still_grid) for s, (t, r) in filtered.items()},
        {s: _on_grid(t, r, facing_grid) for s, (t, r) in filtered.items()},
        calibration_settings,
    )
    frames = {s: _on_grid(t, r, frame_times_s) for s, (t, r) in filtered.items()}
    frame_rate_hz = 1.0 / float(np.median(np.diff(frame_times_s))) if len(frame_times_s) > 1 else 0.0
    return FrontEndResult(calibration, calibration.segment_orientations(frames, frame_rate_hz))
