"""Rig mappings: how a dataset's skeleton reaches the canonical segments and their T-pose.

A mapping is a small TOML file (the built-in ones are in ``imu_pose/rigs/``)::

    name = "my_rig"
    unit_m = 0.01          # one file length unit in metres
    up = "+y"              # the rig's world up axis: "+y" or "+z"
    lead_in_frames = 0     # frames at the start of every file to drop (default 0)

    [segments]             # canonical segment -> the joint whose rotation moves it
    pelvis = { joint = "Hips", tip = "Spine" }
    l_thigh = { joint = "LeftUpLeg", tip = "LeftLeg" }
    r_thigh = { joint = "RightUpLeg", axes = ["-Y", "+X"] }
    ...

Each segment's T-pose orientation starts from the rig's zero pose (all local rotations zero,
turned to face +Z), or, where ``axes`` is given, from where the joint's local x and y axes point
at the T-pose (canonical axes: +X left, +Y up, +Z forward). Where ``tip`` names a joint, the bone
from the segment's joint to the tip (as laid out in the zero pose) is then swung by the smallest
rotation onto the segment's T-pose direction. Where ``turn = [x, y, z]`` (a rotation vector in
degrees, canonical frame) is given, the T-pose orientation is finally turned by it: for rigs whose
zero pose puts a segment in no natural posture (the Human3.6M head is pitched 26 degrees back),
``scripts/rig_posture.py`` measures the turn that brings its mean walking posture in line with the
other rigs, and ``kneestream rig suggest`` (``imu_pose/rig_suggest.py``) drafts joints, axes and turns
for a new rig. Segments a rig does not list are simply missing.
"""

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.errors import MotionFileError
from imu_pose.segments import SEGMENTS, TPOSE_BONE_DIRECTION
from imu_pose.skeleton import Skeleton, forward_kinematics

BUILTIN_RIGS = ("h36m", "cmu_expmap", "cmu_bvh", "cmu_asf_bvh", "bandai1", "cmu_asf", "hdm05")
_AXES = {
    "+X": (1, 0, 0),
    "-X": (-1, 0, 0),
    "+Y": (0, 1, 0),
    "-Y": (0, -1, 0),
    "+Z": (0, 0, 1),
    "-Z": (0, 0, -1),
}
# Rotation from the rig's world to the canonical world (+Y up).
_UP = {"+y": Rotation.identity(), "+z": Rotation.from_euler("x", -90, degrees=True)}


@dataclass(frozen=True)
class SegmentMapping:
    joint: str
    tip: str | None = None
    axes: tuple[str, str] | None = None
    turn_deg: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Rig:
    name: str
    unit_m: float
    up: str
    segments: dict[str, SegmentMapping]
    lead_in_frames: int = 0  # frames at the start of every file that are no part of the motion

    @property
    def world_to_canonical(self) -> Rotation:
        return _UP[self.up]

    def missing_joints(self, skeleton: Skeleton) -> list[str]:
        """Joints this mapping names that ``skeleton`` lacks."""
        named = [m.joint for m in self.segments.values()] + [m.tip for m in self.segments.values() if m.tip]
        return sorted({name for name in named if name not in skeleton.names})

    def tpose_orientations(self, skeleton: Skeleton) -> dict[str, Rotation]:
        """Canonical-world orientation of each mapped segment's joint frame at the T-pose."""
        missing = self.missing_joints(skeleton)
        if missing:
            raise ValueError(f"rig {self.name!r} names joints the skeleton lacks: {', '.join(missing)}")
        n_joints = skeleton.n_joints
        zero = forward_kinematics(skeleton, np.tile([0.0, 0.0, 0.0, 1.0], (1, n_joints, 1)), skeleton.offsets_m[None])
        positions = self.world_to_canonical.apply(zero.positions_m[0])
        facing = self._facing(skeleton, positions)
        rest: dict[str, Rotation] = {}
        for segment, mapping in self.segments.items():
            joint = skeleton.index(mapping.joint)
            zero_orientation = Rotation.from_quat(zero.orientations[0, joint])
            if mapping.axes:
                x_axis, y_axis = (np.array(_AXES[a], dtype=float) for a in mapping.axes)
                base = Rotation.from_matrix(np.column_stack([x_axis, y_axis, np.cross(x_axis, y_axis)]))
            else:
                base = facing * self.world_to_canonical * zero_orientation
            if mapping.tip:
                bone = positions[skeleton.index(mapping.tip)] - positions[joint]
                # The bone in the joint's own frame, then where the base orientation puts it.
                bone_local = (self.world_to_canonical * zero_orientation).inv().apply(bone)
                base = _swing(base.apply(bone_local), np.array(TPOSE_BONE_DIRECTION[segment], float)) * base
            if mapping.turn_deg:
                base = Rotation.from_rotvec(mapping.turn_deg, degrees=True) * base
            rest[segment] = base
        return rest

    def _facing(self, skeleton: Skeleton, positions: np.ndarray) -> Rotation:
        """Heading turn that makes the zero pose face +Z (its left hip towards +X)."""
        if "l_thigh" not in self.segments or "r_thigh" not in self.segments:
            return Rotation.identity()
        left = positions[skeleton.index(self.segments["l_thigh"].joint)]
        right = positions[skeleton.index(self.segments["r_thigh"].joint)]
        lateral = left - right
        heading = np.arctan2(lateral[2], lateral[0])  # angle of the hip axis from +X towards +Z
        return Rotation.from_euler("y", heading)


def _swing(direction: np.ndarray, target: np.ndarray) -> Rotation:
    """Smallest rotation taking unit-free ``direction`` onto ``target``."""
    a = direction / np.linalg.norm(direction)
    b = target / np.linalg.norm(target)
    axis = np.cross(a, b)
    sin_angle = np.linalg.norm(axis)
    angle = np.arctan2(sin_angle, float(np.dot(a, b)))
    if sin_angle < 1e-12:
        if np.dot(a, b) > 0:
            return Rotation.identity()
        perpendicular = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perpendicular / np.linalg.norm(perpendicular))
    return Rotation.from_rotvec(axis / sin_angle * angle)


def load_rig(name_or_path: str | Path) -> Rig:
    """A built-in rig by name (see ``BUILTIN_RIGS``) or a mapping file by path."""
    if str(name_or_path) in BUILTIN_RIGS:
        text = resources.files("imu_pose").joinpath(f"rigs/{name_or_path}.toml").read_text()
        return parse_rig(text, f"built-in rig {name_or_path}")
    path = Path(name_or_path)
    if not path.is_file():
        raise MotionFileError(path, f"no such rig mapping file (built-in rigs: {', '.join(BUILTIN_RIGS)})")
    return parse_rig(path.read_text(encoding="utf-8", errors="replace"), str(path))


def parse_rig(text: str, source: str) -> Rig:
    """Validate a rig mapping's TOML text; errors are one line naming ``source``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise MotionFileError(source, f"not valid TOML ({error})") from None
    unknown = set(data) - {"name", "unit_m", "up", "segments", "lead_in_frames"}
    if unknown:
        raise MotionFileError(source, f"unknown key(s) {', '.join(sorted(unknown))}")
    unit_m = data.get("unit_m", 1.0)
    if not isinstance(unit_m, int | float) or not 0 < unit_m < 100:
        raise MotionFileError(source, f"unit_m must be a positive number of metres, got {unit_m!r}")
    up = data.get("up", "+y")
    if up not in _UP:
        raise MotionFileError(source, f"up must be one of {', '.join(_UP)}, got {up!r}")
    table = data.get("segments")
    if not isinstance(table, dict) or not table:
        raise MotionFileError(source, "needs a [segments] table mapping canonical segments to joints")
    segments: dict[str, SegmentMapping] = {}
    for segment, entry in table.items():
        if segment not in SEGMENTS:
            raise MotionFileError(source, f"unknown segment {segment!r} (known: {', '.join(SEGMENTS)})")
        if isinstance(entry, str):
            entry = {"joint": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("joint"), str):
            raise MotionFileError(source, f'segment {segment}: needs joint = "<name>"')
        extra = set(entry) - {"joint", "tip", "axes", "turn"}
        if extra:
            raise MotionFileError(source, f"segment {segment}: unknown key(s) {', '.join(sorted(extra))}")
        tip = entry.get("tip")
        if tip is not None and not isinstance(tip, str):
            raise MotionFileError(source, f"segment {segment}: tip must be a joint name")
        axes = entry.get("axes")
        if axes is not None:
            valid = isinstance(axes, list) and len(axes) == 2 and all(a in _AXES for a in axes)
            if not valid or np.dot(_AXES[axes[0]], _AXES[axes[1]]) != 0:
                raise MotionFileError(
                    source, f'segment {segment}: axes must be two perpendicular axes such as ["-Y", "+X"]'
                )
            axes = (axes[0], axes[1])
        turn = entry.get("turn")
        if turn is not None:
            if not (isinstance(turn, list) and len(turn) == 3 and all(isinstance(v, int | float) for v in turn)):
                raise MotionFileError(source, f"segment {segment}: turn must be three numbers (degrees)")
            turn = (float(turn[0]), float(turn[1]), float(turn[2]))
        segments[segment] = SegmentMapping(entry["joint"], tip, axes, turn)
    lead_in = data.get("lead_in_frames", 0)
    if not isinstance(lead_in, int) or lead_in < 0:
        raise MotionFileError(source, f"lead_in_frames must be a whole number of frames, got {lead_in!r}")
    return Rig(str(data.get("name", source)), float(unit_m), up, segments, lead_in)
