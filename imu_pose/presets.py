"""Sensor presets and the joint angles the model reads (DESIGN.md, presets table).

A preset's tokens are, in order: the root (the pelvis in heading-invariant form), one rotation
vector per instrumented segment relative to its nearest instrumented ancestor, and last the right
knee (right shank relative to right thigh), which the model sees masked and must estimate.

The root token is ``[tilt_x, yaw_rate_rad_s, tilt_z]``: the pelvis orientation with its heading
removed (a swing about a horizontal axis, whose rotation vector has no vertical part) plus the
rate of change of heading, taken backwards in time so that no future frame is needed. Turning
the whole motion about the vertical therefore changes no token.
"""

from dataclasses import dataclass

import numpy as np

from imu_pose import quaternions
from imu_pose.canonical import SegmentOrientations
from imu_pose.segments import SEGMENT_PARENT, SEGMENTS


@dataclass(frozen=True)
class Preset:
    name: str
    segments: tuple[str, ...]  # segments that carry an IMU, pelvis first

    @property
    def joints(self) -> tuple[tuple[str, str], ...]:
        """(child, parent) pairs, one per instrumented non-root segment, then the right knee."""
        pairs = []
        for segment in self.segments[1:]:
            parent = SEGMENT_PARENT[segment]
            while parent not in self.segments:
                parent = SEGMENT_PARENT[parent]
            pairs.append((segment, parent))
        pairs.append(("r_shank", "r_thigh"))
        return tuple(pairs)

    @property
    def n_tokens(self) -> int:
        return 1 + len(self.joints)

    @property
    def knee_index(self) -> int:
        """Token index of the masked right knee."""
        return self.n_tokens - 1

    @property
    def token_names(self) -> tuple[str, ...]:
        return ("root", *(f"{child}<-{parent}" for child, parent in self.joints))


PRESETS = {
    "full": Preset("full", tuple(s for s in SEGMENTS if s != "r_shank")),
    "sparse8": Preset(
        "sparse8",
        ("pelvis", "sternum", "head", "l_upper_arm", "r_upper_arm", "l_thigh", "r_thigh", "l_shank"),
    ),
    "legs4": Preset("legs4", ("pelvis", "l_thigh", "r_thigh", "l_shank")),
}
for _preset in PRESETS.values():
    assert _preset.segments[0] == "pelvis" and "r_shank" not in _preset.segments


def heading_rad(pelvis_quats: np.ndarray) -> np.ndarray:
    """(F,) heading about the vertical of (F, 4) [x, y, z, w] orientations: the twist of
    ``Q = R_y(heading) · swing``."""
    return 2.0 * np.arctan2(pelvis_quats[:, 1], pelvis_quats[:, 3])


def root_token(pelvis_quats: np.ndarray, rate_hz: float) -> np.ndarray:
    """(F, 3) heading-invariant pelvis: [tilt_x, yaw_rate_rad_s, tilt_z]."""
    heading = np.unwrap(heading_rad(pelvis_quats))
    tilt = quaternions.as_rotvec(quaternions.multiply(quaternions.about_y(-heading), pelvis_quats))
    yaw_rate = np.zeros_like(heading)
    yaw_rate[1:] = np.diff(heading) * rate_hz
    return np.column_stack([tilt[:, 0], yaw_rate, tilt[:, 2]])


def joint_tokens(orientations: SegmentOrientations, preset: Preset) -> np.ndarray:
    """(F, T, 3) tokens of ``preset``, the right knee included unmasked (the training target)."""
    missing = [s for s in (*preset.segments, "r_shank") if s not in orientations.segments]
    if missing:
        raise KeyError(f"preset {preset.name!r} needs segment(s) the recording lacks: {', '.join(missing)}")
    tokens = np.empty((orientations.n_frames, preset.n_tokens, 3))
    column = {s: i for i, s in enumerate(orientations.segments)}
    tokens[:, 0] = root_token(orientations.quats[:, column["pelvis"]], orientations.rate_hz)
    # every joint and frame at once: (F, J, 4) -> (F, J, 3)
    children = orientations.quats[:, [column[child] for child, _ in preset.joints]]
    parents = orientations.quats[:, [column[parent] for _, parent in preset.joints]]
    tokens[:, 1:] = quaternions.as_rotvec(quaternions.multiply(quaternions.inverse(parents), children))
    return tokens


def knee_euler_deg(orientations: SegmentOrientations) -> np.ndarray:
    """(F, 3) right knee as Grood-Suntay angles: flexion (X), ab/adduction (Z), rotation (Y).

    Intrinsic X-Z-Y of the shank relative to the thigh: flexion about the thigh's lateral axis,
    axial rotation about the shank's long axis, ab/adduction about the floating axis between them.
    Flexion is positive when the shank swings backwards.
    """
    relative = orientations.rotation("r_thigh").inv() * orientations.rotation("r_shank")
    return relative.as_euler("XZY", degrees=True)


def knee_flexion_deg(orientations: SegmentOrientations) -> np.ndarray:
    """(F,) right-knee flexion in degrees."""
    return knee_euler_deg(orientations)[:, 0]


# The `paper` preset: the AEPM code's input, rows of the Human3.6M exp-map file after dropping
# the root translation (row 0 of the 32 left is the root rotation, stored as a per-frame change).
PAPER_H36M_JOINTS = (0, 1, 2, 6, 7, 11, 12, 13, 14, 15, 16, 17, 18, 24, 25, 26)
PAPER_KNEE_INDEX = 2
PRESET_NAMES = ("paper", *PRESETS)


def paper_tokens(raw_expmap: np.ndarray) -> np.ndarray:
    """(F, 16, 3) exactly as the paper's code reads a Human3.6M file, the knee unmasked."""
    if raw_expmap.shape[1:] != (33, 3):
        raise ValueError("the paper preset reads Human3.6M exp-map files only (33 rows per frame)")
    return raw_expmap[:, 1:][:, list(PAPER_H36M_JOINTS)]
