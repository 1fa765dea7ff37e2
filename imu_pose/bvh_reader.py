"""BVH reader: hierarchy, channels and motion, into a :class:`Motion` in the file's own units.

End sites become joints named ``<parent>_end`` (no channels) so a rig mapping can use them as
bone tips. Rotation channels are intrinsic Euler angles in the order listed (``Zrotation
Xrotation Yrotation`` is ``Rz @ Rx @ Ry``); position channels, where a joint has them, replace its
OFFSET, as BVH exporters with per-joint translation intend. Lengths stay in file units: the rig
mapping says what a unit is in metres.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.errors import MotionFileError
from imu_pose.motion import Motion
from imu_pose.skeleton import Skeleton
from imu_pose.textfile import numbered_lines, read_text

_POSITION = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
_ROTATION = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}


@dataclass
class _Joint:
    name: str
    parent: int
    offset: list[float]
    channels: list[str] = field(default_factory=list)
    first_column: int = 0


class _Lines:
    """Token-level cursor over the file's lines that knows where it is for error messages."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines = [(n, line.split()) for n, line in numbered_lines(text) if line.strip()]
        self.at = 0

    def next(self, what: str) -> tuple[int, list[str]]:
        if self.at >= len(self.lines):
            last = self.lines[-1][0] if self.lines else 1
            raise MotionFileError(self.path, f"file ends early, expected {what}", last)
        item = self.lines[self.at]
        self.at += 1
        return item

    def fail(self, number: int, message: str) -> MotionFileError:
        return MotionFileError(self.path, message, number)


def _floats(lines: _Lines, number: int, words: list[str], count: int, what: str) -> list[float]:
    if len(words) != count:
        raise lines.fail(number, f"{what}: expected {count} numbers, found {len(words)}")
    try:
        values = [float(word) for word in words]
    except ValueError:
        raise lines.fail(number, f"{what}: not a number in {' '.join(words)[:60]!r}") from None
    if not all(np.isfinite(values)):
        raise lines.fail(number, f"{what}: NaN or infinite value")
    return values


def _read_hierarchy(lines: _Lines) -> list[_Joint]:
    number, words = lines.next("HIERARCHY")
    if words != ["HIERARCHY"]:
        raise lines.fail(number, "not a BVH file: first line must be HIERARCHY")
    joints: list[_Joint] = []
    stack: list[int] = []  # open joints; -1 marks an End Site block
    column = 0
    while True:
        number, words = lines.next("a joint, '}' or MOTION")
        keyword = words[0]
        if keyword in ("ROOT", "JOINT"):
            if len(words) != 2:
                raise lines.fail(number, f"{keyword} needs exactly one name")
            if keyword == "ROOT" and (stack or joints):
                raise lines.fail(number, "only one ROOT is supported")
            if keyword == "JOINT" and (not stack or stack[-1] < 0):
                raise lines.fail(number, "JOINT outside a joint")
            parent = stack[-1] if stack else -1
            joints.append(_Joint(words[1], parent, []))
            stack.append(len(joints) - 1)
            _expect_brace(lines)
        elif keyword == "End":
            if not stack or stack[-1] < 0:
                raise lines.fail(number, "End Site outside a joint")
            parent = stack[-1]
            joints.append(_Joint(f"{joints[parent].name}_end", parent, []))
            stack.append(-len(joints))  # negative: an end site, which may hold no joints
            _expect_brace(lines)
        elif keyword == "OFFSET":
            if not stack:
                raise lines.fail(number, "OFFSET outside a joint")
            joint = joints[stack[-1] if stack[-1] >= 0 else -stack[-1] - 1]
            joint.offset = _floats(lines, number, words[1:], 3, "OFFSET")
        elif keyword == "CHANNELS":
            if not stack or stack[-1] < 0:
                raise lines.fail(number, "CHANNELS outside a joint")
            joint = joints[stack[-1]]
            try:
                count = int(words[1])
            except (IndexError, ValueError):
                raise lines.fail(number, "CHANNELS needs a count") from None
            names = words[2:]
            if len(names) != count or any(n not in _POSITION and n not in _ROTATION for n in names):
                raise lines.fail(number, f"bad channel list {' '.join(names)!r}")
            joint.channels = names
            joint.first_column = column
            column += count
        elif keyword == "}":
            if not stack:
                raise lines.fail(number, "unbalanced '}'")
            stack.pop()
        elif keyword == "MOTION":
            if stack:
                raise lines.fail(number, "MOTION before the hierarchy is closed")
            if not joints:
                raise lines.fail(number, "no joints in the hierarchy")
            return joints
        else:
            raise lines.fail(number, f"unexpected {keyword!r} in the hierarchy")


def _expect_brace(lines: _Lines) -> None:
    number, words = lines.next("'{'")
    if words != ["{"]:
        raise lines.fail(number, "expected '{'")


def _header_value(lines: _Lines, label: str) -> tuple[int, str]:
    number, words = lines.next(label)
    text = " ".join(words)
    if not text.startswith(label):
        raise lines.fail(number, f"expected '{label}'")
    return number, text[len(label) :].strip()


def read_bvh(path: str | Path) -> Motion:
    """A BVH file (plain, ``.gz`` or ``.xz``); lengths in file units, see the module note."""
    path = Path(path)
    lines = _Lines(path, read_text(path))
    joints = _read_hierarchy(lines)
    number, text = _header_value(lines, "Frames:")
    try:
        n_frames = int(text)
    except ValueError:
        raise lines.fail(number, f"bad frame count {text!r}") from None
    number, text = _header_value(lines, "Frame Time:")
    try:
        frame_time_s = float(text)
    except ValueError:
        raise lines.fail(number, f"bad frame time {text!r}") from None
    if n_frames < 1 or not np.isfinite(frame_time_s) or frame_time_s <= 0:
        raise lines.fail(number, f"need at least one frame and a positive frame time ({n_frames}, {text})")
    n_columns = sum(len(j.channels) for j in joints)
    values = np.empty((n_frames, n_columns))
    for frame in range(n_frames):
        if lines.at >= len(lines.lines):
            last = lines.lines[-1][0]
            raise lines.fail(last, f"truncated: {n_frames} frames declared, {frame} found")
        number, words = lines.next("a frame")
        values[frame] = _floats(lines, number, words, n_columns, f"frame {frame}")
    if lines.at < len(lines.lines):
        number, _ = lines.lines[lines.at]
        raise lines.fail(number, f"more lines than the {n_frames} frames declared")
    # Frame times are printed with few digits (0.0333333): round the rate to 0.01 Hz.
    return _to_motion(path, joints, values, round(1.0 / frame_time_s, 2))


def _to_motion(path: Path, joints: list[_Joint], values: np.ndarray, rate_hz: float) -> Motion:
    n_frames = values.shape[0]
    offsets = np.array([j.offset if j.offset else [0.0, 0.0, 0.0] for j in joints])
    skeleton = Skeleton(tuple(j.name for j in joints), tuple(j.parent for j in joints), offsets)
    quats = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n_frames, len(joints), 1))
    translations = np.broadcast_to(offsets, (n_frames, len(joints), 3)).copy()
    for index, joint in enumerate(joints):
        rotation_columns = [c for c, name in enumerate(joint.channels) if name in _ROTATION]
        for c, name in enumerate(joint.channels):
            if name in _POSITION:
                translations[:, index, _POSITION[name]] = values[:, joint.first_column + c]
        if rotation_columns:
            order = "".join(_ROTATION[joint.channels[c]] for c in rotation_columns)
            angles = values[:, [joint.first_column + c for c in rotation_columns]]
            quats[:, index] = Rotation.from_euler(order, angles, degrees=True).as_quat()
    return Motion(str(path), "bvh", rate_hz, skeleton, quats, translations)
