"""The ``stand-walk`` calibration protocol: what labs record anyway, a still N-pose, then a walk.

1. Stand still for at least ``STILL_S`` (legs straight, arms hanging at the sides, palms towards
   the thighs: the N-pose, ``POSES["n_pose"]`` of ``imu_pose.calibration_protocol``): each
   sensor's tilt, and its mounting up to one common heading.
2. Walk straight ahead: the hips and knees flex about the body's left-right axis, which gives the
   heading (``imu_pose.calibration``, the same principal-axis reading as ``tpose-moves``' knee
   raise). No arm movement is asked for; the arms' segment frames are the T-pose's turned down
   by the N-pose, as every canonical pose is relative to the T-pose.

``imu_pose.stand_walk`` finds both stretches in the streams; a synthetic suit performs the still
N-pose before the recording's first frame, which should be a walk.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.calibration_protocol import POSES

STILL_S = 3.0  # what a synthetic suit stands; the calibration asks for 2 s (CalibrationSettings)


def rest_pose(segments: tuple[str, ...]) -> dict[str, Rotation]:
    """Each segment's orientation in the still N-pose, relative to the canonical T-pose."""
    return {s: Rotation.from_rotvec(POSES["n_pose"].get(s, (0.0, 0.0, 0.0))) for s in segments}


def still_orientations(segments: tuple[str, ...], heading_rad: float, rate_hz: float) -> np.ndarray:
    """(round(STILL_S · rate), S, 4) segment orientations [x, y, z, w] of the still N-pose of a
    wearer facing ``heading_rad`` (about +Y from +Z)."""
    facing = Rotation.from_rotvec([0.0, heading_rad, 0.0])
    pose = Rotation.concatenate([facing * r for r in rest_pose(segments).values()]).as_quat()
    return np.broadcast_to(pose, (round(STILL_S * rate_hz), len(segments), 4)).copy()
