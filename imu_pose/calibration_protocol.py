"""The calibration protocol a wearer performs after putting the suit on, and its timing.

1. Stand still in a T-pose for ``STILL_S`` (arms out to the sides, palms down, feet together):
   every segment's frame is then the world's turned to the wearer's facing, which gives each
   sensor's mounting up to that one common heading.
2. Lower the arms to the sides (N-pose), raise the left knee (hip 60 deg, knee 70 deg) and put it
   down again, without turning: shoulders turn about the body's forward axis, the left hip and
   knee about its left-right axis, which gives the heading (``imu_pose.calibration``). The left
   leg is the sound one: the right carries the prosthesis.

A synthetic suit performs it before the recording's first frame; the front end reads its spans.
Poses are segment orientations in the canonical frame (+Y up, facing +Z, +X left), as rotation
vectors in radians; segments not named stay as in the T-pose.
"""

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

# The protocols a wearer may calibrate by: this one, and a still N-pose then a walk
# (``imu_pose.stand_walk_protocol``), which labs record anyway.
PROTOCOLS = ("tpose-moves", "stand-walk")
STILL_S = 3.0
HIP_FLEXION_RAD = np.radians(60.0)
KNEE_FLEXION_RAD = np.radians(70.0)

_ARMS_DOWN = {
    "l_upper_arm": (0.0, 0.0, -np.pi / 2), "l_forearm": (0.0, 0.0, -np.pi / 2),
    "r_upper_arm": (0.0, 0.0, np.pi / 2), "r_forearm": (0.0, 0.0, np.pi / 2),
}  # fmt: skip
POSES: dict[str, dict[str, tuple[float, float, float]]] = {
    "t_pose": {},
    "n_pose": _ARMS_DOWN,
    "left_knee_up": {
        **_ARMS_DOWN,
        "l_thigh": (-HIP_FLEXION_RAD, 0.0, 0.0),  # thigh forward: -X turns -Y towards +Z
        "l_shank": (KNEE_FLEXION_RAD - HIP_FLEXION_RAD, 0.0, 0.0),
    },
}
# (seconds to reach the pose from the previous one, pose), after the still T-pose
MOVES = (
    (1.0, "n_pose"), (0.5, "n_pose"), (1.0, "left_knee_up"), (0.5, "left_knee_up"), (1.0, "n_pose"), (0.5, "n_pose"),
)  # fmt: skip
MOVES_S = sum(duration for duration, _ in MOVES)
PROTOCOL_S = STILL_S + MOVES_S


def still_span_s(margin_s: float = 0.25) -> tuple[float, float]:
    """The part of the still T-pose the calibration reads, less a margin at either end."""
    return margin_s, STILL_S - margin_s


def facing_span_s() -> tuple[float, float]:
    """The moves that tell the heading."""
    return STILL_S, PROTOCOL_S


def protocol_orientations(segments: tuple[str, ...], heading_rad: float, rate_hz: float) -> np.ndarray:
    """(round(PROTOCOL_S · rate), S, 4) segment orientations [x, y, z, w] of the whole protocol for a
    wearer facing ``heading_rad`` (about +Y from +Z), each move eased (cosine)."""
    facing = Rotation.from_rotvec([0.0, heading_rad, 0.0])

    def pose(name: str) -> Rotation:
        rotvecs = [POSES[name].get(segment, (0.0, 0.0, 0.0)) for segment in segments]
        return facing * Rotation.from_rotvec(rotvecs)

    frames = [np.broadcast_to(pose("t_pose").as_quat(), (round(STILL_S * rate_hz), len(segments), 4))]
    previous = "t_pose"
    for duration_s, name in MOVES:
        n = round(duration_s * rate_hz)
        eased = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n + 1) / n)
        start, end = pose(previous), pose(name)
        move = [
            Slerp([0.0, 1.0], Rotation.concatenate([start[s], end[s]]))(eased).as_quat() for s in range(len(segments))
        ]
        frames.append(np.stack(move, axis=1))
        previous = name
    return np.concatenate(frames)
