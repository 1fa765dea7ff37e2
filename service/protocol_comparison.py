"""``stand-walk`` against ``tpose-moves`` on one recording: what each calibration gets right.

The same mocap walk, the same sensor mountings (the seed) and noise profile, each protocol
before it: the facing found against the wearer's, each segment's orientation against the mocap's
over the recording (rms, the facing's error included), and the knee flexion RMSE of the published
estimate (AEPM fused with the thigh-only estimator), frame for frame the same in both.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from aepm.evaluate import estimate_track, score
from aepm.left_knee_bias import left_knee_flexion_deg
from aepm.model import AEPM
from aepm.windows import track_from_imu
from fusion.kalman import FusionSettings
from fusion.offline import estimator_track, thigh_series
from fusion.thigh import ThighRegressor
from fusion.variance import SourceCalibrations
from imu_pose.calibration_protocol import PROTOCOLS
from imu_pose.datasets import DatasetFile
from imu_pose.front_end import run_front_end
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS
from imu_pose.recording import load_recording
from imu_pose.synthetic import synthesize


def front_end_errors(file: DatasetFile, preset: str, seed: int, protocol: str, noise: str = "mems") -> dict:
    """Facing error (deg, signed) and per segment rms orientation error (deg) over the recording."""
    recording = load_recording(file.path, file.format, file.rig, rate_hz=file.rate_hz)
    suit = synthesize(recording, PRESETS[preset].segments, noise=NOISE_PROFILES[noise], seed=seed, protocol=protocol)
    first, last = round(suit.motion_start_s * suit.rate_hz), len(suit.sample_times_s) - 1
    times_s = suit.sample_times_s[first:last]
    result = run_front_end(suit.streams, suit.rate_hz, times_s, protocol=protocol)
    # Both protocols face the first frame's heading; the canonical frame faces +Z, ENU's facing
    # is the heading turned by half a turn (imu_pose.calibration).
    pelvis = suit.truth.quats[first - 1, suit.truth.segments.index("pelvis")]
    heading_rad = 2.0 * np.arctan2(pelvis[1], pelvis[3])
    facing_error_deg = (np.degrees(result.calibration.facing_rad - heading_rad) + 360.0) % 360.0 - 180.0
    unturn = Rotation.from_rotvec([0.0, -heading_rad, 0.0])
    segment_deg = {}
    for i, segment in enumerate(result.orientations.segments):
        truth = Rotation.from_quat(suit.truth.quats[first:last, suit.truth.segments.index(segment)])
        error = (Rotation.from_quat(result.orientations.quats[:, i]).inv() * unturn * truth).magnitude()
        segment_deg[segment] = float(np.degrees(np.sqrt(np.mean(error**2))))
    return {"facing_error_deg": float(facing_error_deg), "segment_rms_deg": segment_deg}


def knee_rmse_deg(file: DatasetFile, preset: str, seed: int, protocol: str, model: AEPM, thigh: ThighRegressor,
                  calibrations: SourceCalibrations, noise: str = "mems") -> float:  # fmt: skip
    """The fused flexion RMSE over the recording's frames (the last-frame protocol)."""
    track = track_from_imu(file, preset, NOISE_PROFILES[noise], seed, protocol=protocol)
    aepm = estimate_track(model, track, preset)
    left_knee_deg = None
    if calibrations.left is not None:  # the left-stride source reads the measured left knee
        left_knee_deg = left_knee_flexion_deg(track, preset)[model.config.n_frames - 1 :]
    fused, _ = estimator_track("fused", aepm, thigh_series(thigh, track, model.config.n_frames), FusionSettings(),
                               calibrations, left_knee_deg)  # fmt: skip
    return score(fused).mean_rmse_deg


def compare(file: DatasetFile, preset: str, seed: int, model: AEPM, thigh: ThighRegressor,
            calibrations: SourceCalibrations) -> dict[str, dict]:  # fmt: skip
    """Per protocol: the front end's errors and the knee RMSE (deg)."""
    out = {}
    for protocol in PROTOCOLS:
        errors = front_end_errors(file, preset, seed, protocol)
        errors["knee_rmse_deg"] = knee_rmse_deg(file, preset, seed, protocol, model, thigh, calibrations)
        out[protocol] = errors
    return out
