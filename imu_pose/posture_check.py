"""Does a mapped recording stand like a person? Where each segment points in upright frames, and
warnings for what no body does, so that a wrong rig mapping cannot pass for a right one.

Upright frames are those whose pelvis is within ``UPRIGHT_TILT_DEG`` of vertical. In them every
segment's bone (``TPOSE_BONE_DIRECTION``, turned by its orientation) is averaged in the pelvis's
heading-free frame (+X the body's left, +Y up, +Z forward). Trunk segments should point up, thighs
and shanks down, arms hang or reach out, clavicles point out to their own side; sitting, bowing,
stooping and raised arms stay plausible, a thigh pointing sideways or a knee that never straightens in an
upright body do not.
"""

from dataclasses import dataclass

import numpy as np

from imu_pose.canonical import SegmentOrientations
from imu_pose.presets import knee_euler_deg
from imu_pose.segments import TPOSE_BONE_DIRECTION
from imu_pose.walking_posture import UPRIGHT_TILT_DEG, heading_free_pelvis, pelvis_tilt_deg

_TRUNK = ("pelvis", "sternum", "head")
_LEGS = ("l_thigh", "r_thigh", "l_shank", "r_shank")
_ARMS = ("l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm")
_TRUNK_LEAN_DEG = 100.0  # below the horizontal while the pelvis stays upright (a sad walk stoops 70)
_LEG_SIDEWAYS_DEG = 40.0  # out of the sagittal plane, on average over upright frames
_LEG_UP_DEG = 120.0  # from straight down: a thigh or shank pointing up
_SHOULDER_OFF_DEG = 60.0  # a clavicle this far from its own side
_ARM_ACROSS_DEG = 45.0  # an upper arm this far past the midline (forearms do: phoning, bowing)
_KNEE_STRAIGHT_DEG = 45.0  # an upright knee that never flexes less than this never straightens
_KNEE_STILL_DEG = 5.0  # a knee that moves less while the body travels a metre or more is not walking
_KNEE_SIDEWAYS_DEG = 30.0  # mean ab/adduction: a knee bending sideways is a mis-mapped thigh or shank


@dataclass(frozen=True)
class SegmentPointing:
    segment: str
    points: str  # "up", "down", "forward", "back", "left", "right", "out" or "in"
    off_expected_deg: float  # from where it should point: up (trunk), down (legs, arms), own side (clavicles)


@dataclass(frozen=True)
class PostureCheck:
    n_upright_frames: int
    pointing: list[SegmentPointing]
    knee_upright_deg: dict[str, float] | None  # flexion min, max and mean ab/adduction over upright frames
    warnings: list[str]


def check_posture(orientations: SegmentOrientations, root_travel_m: float) -> PostureCheck:
    """Where each segment points in upright frames, and what no body does."""
    if "pelvis" not in orientations.segments:
        return PostureCheck(0, [], None, ["no pelvis mapped: posture cannot be checked"])
    tilt = pelvis_tilt_deg(orientations)
    upright = tilt < UPRIGHT_TILT_DEG
    if not upright.any():
        warning = (
            f"no upright frames: the pelvis is never within {UPRIGHT_TILT_DEG:.0f} deg of vertical "
            f"(median tilt {np.median(tilt):.0f} deg); check the pelvis's mapping (axes, turn) and up axis"
        )
        return PostureCheck(0, [], None, [warning])
    heading_free = heading_free_pelvis(orientations)[upright]
    pelvis_now = orientations.rotation("pelvis")[upright]
    pointing, warnings = [], []
    for segment in orientations.segments:
        # The bone in the pelvis's heading-free frame: turn by the segment, then undo the heading.
        bone = orientations.rotation(segment)[upright].apply(TPOSE_BONE_DIRECTION[segment])
        local = heading_free.apply(pelvis_now.inv().apply(bone))
        mean = local.mean(axis=0)
        direction = mean / max(float(np.linalg.norm(mean)), 1e-12)
        entry, warning = _judge(segment, direction)
        pointing.append(entry)
        if warning:
            warnings.append(warning)
    knee = None
    if "r_thigh" in orientations.segments and "r_shank" in orientations.segments:
        angles = knee_euler_deg(orientations)
        flexion = angles[upright, 0]
        sideways = float(np.mean(angles[upright, 1]))
        knee = {"min": float(flexion.min()), "max": float(flexion.max()), "abduction_mean": sideways}
        if flexion.min() > _KNEE_STRAIGHT_DEG:
            warnings.append(
                f"right knee flexion stays within {flexion.min():.1f} to {flexion.max():.1f} deg in upright frames: "
                "it never straightens; check r_thigh and r_shank"
            )
        if abs(sideways) > _KNEE_SIDEWAYS_DEG:
            warnings.append(
                f"right knee bends {abs(sideways):.0f} deg sideways on average: check r_thigh and r_shank "
                "(a twisted axes or turn)"
            )
        all_flexion = angles[:, 0]
        if root_travel_m > 1.0 and np.ptp(all_flexion) < _KNEE_STILL_DEG:
            warnings.append(
                f"right knee flexion keeps within {np.ptp(all_flexion):.1f} deg while the body travels "
                f"{root_travel_m:.1f} m; check r_thigh and r_shank"
            )
    return PostureCheck(int(upright.sum()), pointing, knee, warnings)


def _judge(segment: str, direction: np.ndarray) -> tuple[SegmentPointing, str | None]:
    """Where ``segment`` points (a unit vector, heading-free) in words, and a warning if no body does that."""
    own_side = 1.0 if segment.startswith("l_") else -1.0 if segment.startswith("r_") else 0.0
    words = {(1, 1.0): "up", (1, -1.0): "down", (2, 1.0): "forward", (2, -1.0): "back"}
    axis = int(np.argmax(np.abs(direction)))
    sign = float(np.sign(direction[axis]))
    if axis == 0:
        word = ("left" if sign > 0 else "right") if not own_side else ("out" if sign == own_side else "in")
    else:
        word = words[(axis, sign)]

    def angle_to(target: tuple[float, float, float]) -> float:
        return float(np.degrees(np.arccos(np.clip(np.dot(direction, target), -1.0, 1.0))))

    warning = None
    if segment in _TRUNK:
        off = angle_to((0.0, 1.0, 0.0))
        if off > _TRUNK_LEAN_DEG:
            warning = f"{segment} points {word}, {off:.0f} deg from up, in upright frames"
    elif segment in _LEGS:
        off = angle_to((0.0, -1.0, 0.0))
        sideways = float(np.degrees(np.arcsin(min(1.0, abs(direction[0])))))
        if sideways > _LEG_SIDEWAYS_DEG:
            warning = f"{segment} points sideways ({word}), {sideways:.0f} deg out of the body's forward plane"
        elif off > _LEG_UP_DEG:
            warning = f"{segment} points {word}, {off:.0f} deg from down, in upright frames"
    elif segment in _ARMS:
        off = angle_to((0.0, -1.0, 0.0))
        across = float(np.degrees(np.arcsin(min(1.0, max(0.0, -own_side * direction[0])))))
        if across > _ARM_ACROSS_DEG and "upper" in segment:
            warning = f"{segment} points across the body ({word}), {across:.0f} deg past the midline"
    else:  # clavicles
        off = angle_to((own_side, 0.0, 0.0))
        if off > _SHOULDER_OFF_DEG:
            warning = f"{segment} points {word}, {off:.0f} deg from its own side"
    if warning:
        warning += "; check its mapping (joint, axes, turn)"
    return SegmentPointing(segment, word, off), warning
