"""ASF/AMC reader (Acclaim skeleton and motion, as CMU mocap and HDM05 publish them), into a
:class:`Motion` in metres.

The ASF describes the skeleton: ``:units`` (``length`` is a divisor: a length ``v`` is
``v / length`` inches, so CMU's ``length 0.45`` makes one unit 1/0.45 inch; ``angle deg|rad``),
``:root`` (``order`` of the AMC's root values, ``axis`` order and ``position``/``orientation``),
one ``begin ... end`` block per bone (``direction`` in world axes at the rest pose, ``length``,
``axis X Y Z ORDER``: the bone's local frame against the world at rest, ``dof``: its rotation
channels in the AMC's value order) and the ``:hierarchy``. The AMC holds frames: a frame number,
then one ``bone values...`` line per bone with degrees of freedom.

Kinematics (the Acclaim convention): a bone's global rotation is ``G = G_parent C M C⁻¹`` with
``C`` the rotation of its ``axis`` angles and ``M`` that of its AMC values, each an Euler
rotation applied axis after axis in the order listed (``rx ry rz`` is ``Rz Ry Rx`` on column
vectors). The root is a bone whose ``axis`` angles are its ``orientation``. So every joint frame is
world-aligned at the rest pose (all values zero), which is the zero pose a rig mapping starts from.

Our skeleton puts a joint at the start of each bone, named after the bone (its rotation swings the
bone), the root at ``root``, and an end joint ``<bone>_end`` at the tip of each bone without
children; a joint's offset is its parent bone's ``direction`` times ``length``. The AMC carries no
frame rate: 120 Hz (CMU and HDM05) unless told.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.errors import MotionFileError
from imu_pose.motion import Motion
from imu_pose.skeleton import Skeleton
from imu_pose.textfile import read_text

AMC_RATE_HZ = 120.0
INCH_M = 0.0254
_ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")
_BONE_DOFS = ("rx", "ry", "rz")
_UNSUPPORTED_DOFS = ("tx", "ty", "tz", "l")


@dataclass
class _Bone:
    name: str
    line: int
    direction: np.ndarray | None = None
    length: float | None = None
    axis_deg: np.ndarray = field(default_factory=lambda: np.zeros(3))  # in the file's angle unit
    axis_order: str = "XYZ"
    dofs: tuple[str, ...] = ()
    children: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class AsfSkeleton:
    """What an AMC needs of its ASF: the skeleton, and where each bone's values go."""

    source: str
    skeleton: Skeleton  # offsets in metres
    root_order: tuple[str, ...]  # the root's AMC value order, e.g. ("TX", "TY", "TZ", "RX", "RY", "RZ")
    root_position_m: np.ndarray  # (3,)
    dofs: dict[str, tuple[str, ...]]  # bone -> its AMC value order (bones with none included)
    axes: dict[str, Rotation]  # joint -> C, its rest frame's axis rotation ("root" included)
    angle_unit: str  # "deg" or "rad", of the ASF and (unless it says otherwise) the AMC
    length_unit_m: float  # metres per ASF length unit (the AMC's root translations are in it)


class _Cursor:
    """The meaningful lines of a file (no comments, no blanks) with their numbers."""

    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.lines: list[tuple[int, list[str]]] = []
        for number, line in enumerate(text.splitlines(), start=1):
            words = line.split("#", 1)[0].split()
            if words:
                self.lines.append((number, words))
        self.at = 0

    def peek(self) -> tuple[int, list[str]] | None:
        return self.lines[self.at] if self.at < len(self.lines) else None

    def next(self, what: str) -> tuple[int, list[str]]:
        if self.at >= len(self.lines):
            last = self.lines[-1][0] if self.lines else 1
            raise MotionFileError(self.path, f"file ends early, expected {what}", last)
        self.at += 1
        return self.lines[self.at - 1]

    def fail(self, number: int, message: str) -> MotionFileError:
        return MotionFileError(self.path, message, number)


def _numbers(cursor: _Cursor, number: int, words: list[str], count: int, what: str) -> np.ndarray:
    if len(words) != count:
        raise cursor.fail(number, f"{what}: expected {count} numbers, found {len(words)}")
    try:
        values = np.array([float(word) for word in words])
    except ValueError:
        raise cursor.fail(number, f"{what}: not a number in {' '.join(words)[:60]!r}") from None
    if not np.all(np.isfinite(values)):
        raise cursor.fail(number, f"{what}: NaN or infinite value")
    return values


def _euler(order: str, angles: np.ndarray, degrees: bool) -> Rotation:
    """Axis after axis in ``order`` (extrinsic, as the Acclaim formats apply them)."""
    return Rotation.from_euler(order.lower(), angles, degrees=degrees)


def _axis_order(cursor: _Cursor, number: int, order: str) -> str:
    if sorted(order.upper()) != ["X", "Y", "Z"]:
        raise cursor.fail(number, f"axis order must be X, Y and Z in some order, not {order!r}")
    return order.upper()


def read_asf(path: str | Path) -> AsfSkeleton:
    """An ASF skeleton file (plain, ``.gz`` or ``.xz``); lengths in metres, see the module note."""
    path = Path(path)
    cursor = _Cursor(path, read_text(path, latin1_fallback=True))
    length_divisor, angle_unit = 1.0, "deg"
    root_order: tuple[str, ...] | None = None
    root_axis, root_position, root_orientation = "XYZ", np.zeros(3), np.zeros(3)
    bones: dict[str, _Bone] = {}
    hierarchy_seen = False
    if not cursor.lines or not cursor.lines[0][1][0].startswith(":"):
        raise cursor.fail(cursor.lines[0][0] if cursor.lines else 1, "not an ASF file: no ':' section first")
    while cursor.peek() is not None:
        number, words = cursor.next("a section")
        section = words[0].lower()
        if not section.startswith(":"):
            raise cursor.fail(number, f"unexpected {words[0]!r} outside a section")
        body = _section_lines(cursor)
        if section == ":units":
            for line, entry in body:
                if entry[0] == "length":
                    value = _numbers(cursor, line, entry[1:], 1, "length unit")[0]
                    if value <= 0:
                        raise cursor.fail(line, f"length unit must be positive, not {value:g}")
                    length_divisor = float(value)
                elif entry[0] == "angle":
                    if len(entry) != 2 or entry[1].lower() not in ("deg", "rad"):
                        raise cursor.fail(line, f"angle unit must be deg or rad, not {' '.join(entry[1:])!r}")
                    angle_unit = entry[1].lower()
        elif section == ":root":
            for line, entry in body:
                key = entry[0].lower()
                if key == "order":
                    root_order = tuple(word.upper() for word in entry[1:])
                    if (
                        not root_order
                        or any(c not in _ROOT_CHANNELS for c in root_order)
                        or len(set(root_order)) != len(root_order)
                    ):
                        raise cursor.fail(line, f"root order must list TX TY TZ RX RY RZ, not {' '.join(entry[1:])!r}")
                elif key == "axis":
                    if len(entry) != 2:
                        raise cursor.fail(line, "root axis needs one order such as XYZ")
                    root_axis = _axis_order(cursor, line, entry[1])
                elif key == "position":
                    root_position = _numbers(cursor, line, entry[1:], 3, "root position")
                elif key == "orientation":
                    root_orientation = _numbers(cursor, line, entry[1:], 3, "root orientation")
        elif section == ":bonedata":
            for bone in _read_bones(cursor, body):
                if bone.name in bones or bone.name == "root":
                    raise cursor.fail(bone.line, f"bone {bone.name!r} defined twice")
                bones[bone.name] = bone
        elif section == ":hierarchy":
            hierarchy_seen = True
            _read_hierarchy(cursor, body, bones)
        # :version, :name, :documentation and others carry nothing a motion needs
    last = cursor.lines[-1][0]
    if root_order is None:
        raise cursor.fail(last, "no root order (':root' section with 'order TX TY TZ RX RY RZ')")
    if not bones:
        raise cursor.fail(last, "no bones (':bonedata' section)")
    if not hierarchy_seen:
        raise cursor.fail(last, "no ':hierarchy' section")
    unit_m = INCH_M / length_divisor
    degrees = angle_unit == "deg"
    names, parents, offsets = ["root"], [-1], [root_position * unit_m]
    axes = {"root": _euler(root_axis, root_orientation, degrees)}
    root_children = bones.pop("__root__").children if "__root__" in bones else []
    stack = [(child, 0) for child in reversed(root_children)]
    while stack:  # depth first from the root, so every parent comes before its children
        name, parent = stack.pop()
        bone = bones[name]
        parent_name = names[parent]
        offset = np.zeros(3) if parent == 0 else _vector(bones[parent_name]) * unit_m
        names.append(name)
        parents.append(parent)
        offsets.append(offset)
        axes[name] = _euler(bone.axis_order, bone.axis_deg, degrees)
        index = len(names) - 1
        if not bone.children:
            names.append(f"{name}_end")
            parents.append(index)
            offsets.append(_vector(bone) * unit_m)
        stack.extend((child, index) for child in reversed(bone.children))
    unattached = [bone for bone in bones.values() if bone.name not in names]
    if unattached:
        raise cursor.fail(unattached[0].line, f"bone {unattached[0].name!r} is not in the hierarchy")
    skeleton = Skeleton(tuple(names), tuple(parents), np.array(offsets, dtype=float))
    dofs = {name: bone.dofs for name, bone in bones.items()}
    return AsfSkeleton(str(path), skeleton, root_order, root_position * unit_m, dofs, axes, angle_unit, unit_m)


def _vector(bone: _Bone) -> np.ndarray:
    assert bone.direction is not None and bone.length is not None  # checked when the bone was read
    return bone.direction * bone.length


def _section_lines(cursor: _Cursor) -> list[tuple[int, list[str]]]:
    """The lines up to the next ':' section."""
    body = []
    while (item := cursor.peek()) is not None and not item[1][0].startswith(":"):
        body.append(cursor.next("a line"))
    return body


def _read_bones(cursor: _Cursor, body: list[tuple[int, list[str]]]) -> list[_Bone]:
    bones: list[_Bone] = []
    bone: _Bone | None = None
    for number, words in body:
        key = words[0].lower()
        if key == "begin":
            if bone is not None:
                raise cursor.fail(number, "'begin' inside a bone: its 'end' is missing")
            bone = _Bone("", number)
            continue
        if bone is None:
            raise cursor.fail(number, f"{words[0]!r} outside a bone's begin ... end")
        if key == "end":
            if not bone.name:
                raise cursor.fail(number, "bone without a name")
            if bone.direction is None or bone.length is None:
                raise cursor.fail(number, f"bone {bone.name!r} needs a direction and a length")
            bones.append(bone)
            bone = None
        elif key == "name":
            if len(words) != 2:
                raise cursor.fail(number, "name needs exactly one word")
            bone.name, bone.line = words[1], number
        elif key == "direction":
            bone.direction = _numbers(cursor, number, words[1:], 3, "direction")
        elif key == "length":
            bone.length = float(_numbers(cursor, number, words[1:], 1, "length")[0])
            if bone.length < 0:
                raise cursor.fail(number, f"length must not be negative, not {bone.length:g}")
        elif key == "axis":
            if len(words) != 5:
                raise cursor.fail(number, "axis needs three angles and an order, such as 'axis 0 0 20 XYZ'")
            bone.axis_deg = _numbers(cursor, number, words[1:4], 3, "axis")
            bone.axis_order = _axis_order(cursor, number, words[4])
        elif key == "dof":
            dofs = tuple(word.lower() for word in words[1:])
            unsupported = [d for d in dofs if d in _UNSUPPORTED_DOFS]
            if unsupported:
                raise cursor.fail(number, f"dof {unsupported[0]!r} (translation or length) is not supported")
            if not dofs or any(d not in _BONE_DOFS for d in dofs) or len(set(dofs)) != len(dofs):
                raise cursor.fail(number, f"dof must list rx, ry, rz at most once each, not {' '.join(words[1:])!r}")
            bone.dofs = dofs
        # id, limits (and their continuation lines), bodymass, cofmass: not needed for a motion
    if bone is not None:
        raise cursor.fail(bone.line, f"bone {bone.name or '?'!r} has no 'end'")
    return bones


def _read_hierarchy(cursor: _Cursor, body: list[tuple[int, list[str]]], bones: dict[str, _Bone]) -> None:
    """Attach children to their parents; the root's children go to a ``__root__`` entry."""
    inside = False
    for number, words in body:
        if words[0].lower() == "begin":
            inside = True
            continue
        if words[0].lower() == "end":
            inside = False
            continue
        if not inside:
            raise cursor.fail(number, "hierarchy lines belong between 'begin' and 'end'")
        parent, children = words[0], words[1:]
        if parent == "root":
            parent = "__root__"
            bones.setdefault("__root__", _Bone("__root__", number, np.zeros(3), 0.0))
        if parent not in bones:
            raise cursor.fail(number, f"hierarchy names a bone the ASF lacks: {words[0]!r}")
        for child in children:
            if child not in bones or child == "__root__":
                raise cursor.fail(number, f"hierarchy names a bone the ASF lacks: {child!r}")
            if any(child in b.children for b in bones.values()):
                raise cursor.fail(number, f"bone {child!r} has two parents")
            bones[parent].children.append(child)
    # a cycle leaves its bones unreachable from the root: read_asf names the first of them


def find_asf(amc_path: str | Path) -> Path:
    """The ASF beside an AMC: the one whose name begins the AMC's (``02.asf`` for ``02_01.amc``,
    ``HDM_bd.asf`` for ``HDM_bd_squat3Reps_001_120.amc``; the longest such), else the folder's only
    ASF."""
    amc_path = Path(amc_path)
    candidates = sorted(p for p in amc_path.parent.glob("*") if _is_asf_name(p.name))
    stem = amc_path.name.split(".")[0]
    prefixed = [p for p in candidates if stem.startswith(p.name.split(".")[0])]
    if prefixed:
        return max(prefixed, key=lambda p: len(p.name.split(".")[0]))
    if len(candidates) == 1:
        return candidates[0]
    found = f"{len(candidates)} ASF files there" if candidates else "none there"
    raise MotionFileError(amc_path, f"no skeleton: name its ASF file ({found})")


def _is_asf_name(name: str) -> bool:
    return name.lower().endswith((".asf", ".asf.gz", ".asf.xz"))


def read_amc(path: str | Path, asf: str | Path | AsfSkeleton | None = None, rate_hz: float = AMC_RATE_HZ) -> Motion:
    """An AMC motion (plain, ``.gz`` or ``.xz``) with its ASF skeleton (a path, one read
    already, or ``None``: the ASF beside it, see :func:`find_asf`); lengths in metres."""
    path = Path(path)
    skeleton = asf if isinstance(asf, AsfSkeleton) else read_asf(asf if asf is not None else find_asf(path))
    cursor = _Cursor(path, read_text(path, latin1_fallback=True))
    angle_unit = skeleton.angle_unit
    while (item := cursor.peek()) is not None and item[1][0].startswith(":"):
        _, words = cursor.next("a keyword")
        keyword = words[0].upper()
        if keyword in (":DEGREES", ":RADIANS"):
            angle_unit = "deg" if keyword == ":DEGREES" else "rad"
    widths = {"root": len(skeleton.root_order)} | {
        name: len(dofs) for name, dofs in skeleton.dofs.items() if dofs
    }  # bones without DOFs have no line in a frame
    values = _fast_frames(cursor, widths)
    if values is None:
        values = _checked_frames(cursor, widths, skeleton)
    return _to_motion(path, skeleton, values, angle_unit, rate_hz)


def _fast_frames(cursor: _Cursor, widths: dict[str, int]) -> dict[str, np.ndarray] | None:
    """Every bone's (F, width) values where the file repeats its first frame's layout exactly;
    ``None`` at any doubt (the line-by-line check then names the problem)."""
    lines = cursor.lines[cursor.at :]
    per_frame = len(widths) + 1
    if not lines or len(lines) % per_frame or len(lines[0][1]) != 1:
        return None
    layout = [words[0] for _, words in lines[1:per_frame]]
    if sorted(layout) != sorted(widths):
        return None
    try:
        first = int(lines[0][1][0])
        frames = [int(words[0]) for _, words in lines[0::per_frame] if len(words) == 1]
    except ValueError:
        return None
    n_frames = len(lines) // per_frame
    if frames != list(range(first, first + n_frames)):
        return None
    out: dict[str, np.ndarray] = {}
    for slot, name in enumerate(layout, start=1):
        rows = lines[slot::per_frame]
        if any(words[0] != name or len(words) != widths[name] + 1 for _, words in rows):
            return None
        try:
            block = np.array([words[1:] for _, words in rows], dtype=float)
        except ValueError:
            return None
        if not np.all(np.isfinite(block)):
            return None
        out[name] = block.reshape(n_frames, widths[name])
    return out


def _checked_frames(cursor: _Cursor, widths: dict[str, int], skeleton: AsfSkeleton) -> dict[str, np.ndarray]:
    """Frames line by line, each problem named with its line."""
    rows: dict[str, list[np.ndarray]] = {name: [] for name in widths}
    frame: int | None = None
    frame_line = 0
    seen: set[str] = set()

    def close_frame() -> None:
        lacking = [name for name in widths if name not in seen]
        if lacking:
            raise cursor.fail(frame_line, f"frame {frame} lacks {', '.join(lacking[:4])}"
                              + (f" and {len(lacking) - 4} more" if len(lacking) > 4 else ""))  # fmt: skip

    while cursor.peek() is not None:
        number, words = cursor.next("a frame")
        if len(words) == 1 and words[0].lstrip("-").isdigit():
            value = int(words[0])
            if frame is not None:
                close_frame()
                if value != frame + 1:
                    raise cursor.fail(number, f"frame number {value} out of order (after frame {frame})")
            frame, frame_line, seen = value, number, set()
            continue
        if words[0].startswith(":"):
            raise cursor.fail(number, f"keyword {words[0]!r} after the first frame")
        if frame is None:
            raise cursor.fail(number, f"expected a frame number, found {' '.join(words)[:40]!r}")
        name = words[0]
        if name not in widths:
            why = "has no degrees of freedom" if name in skeleton.dofs else "is not in the ASF"
            raise cursor.fail(number, f"bone {name!r} {why} ({skeleton.source})")
        if name in seen:
            raise cursor.fail(number, f"bone {name!r} twice in frame {frame}")
        seen.add(name)
        rows[name].append(_numbers(cursor, number, words[1:], widths[name], name))
    if frame is None:
        last = cursor.lines[-1][0] if cursor.lines else 1
        raise cursor.fail(last, "no frames")
    close_frame()
    return {name: np.array(values) for name, values in rows.items()}


def _to_motion(path: Path, asf: AsfSkeleton, values: dict[str, np.ndarray], angle_unit: str, rate_hz: float) -> Motion:
    skeleton = asf.skeleton
    n_frames = len(values["root"])
    degrees = angle_unit == "deg"
    quats = np.tile(np.array([0.0, 0.0, 0.0, 1.0]), (n_frames, skeleton.n_joints, 1))
    translations = np.broadcast_to(skeleton.offsets_m, (n_frames, skeleton.n_joints, 3)).copy()
    root_values = values["root"]
    rotation_order = "".join(c[1] for c in asf.root_order if c.startswith("R"))
    rotation_columns = [i for i, c in enumerate(asf.root_order) if c.startswith("R")]
    for i, channel in enumerate(asf.root_order):
        if channel.startswith("T"):
            translations[:, 0, "XYZ".index(channel[1])] = root_values[:, i] * asf.length_unit_m
    dofs = {"root": rotation_order.lower()} | {
        name: "".join(d[1] for d in asf.dofs[name]) for name in values if name != "root"
    }
    for name, block in values.items():
        order = dofs[name]
        if not order:
            continue
        angles = block[:, rotation_columns] if name == "root" else block
        axis = asf.axes[name]
        local = axis * _euler(order, angles, degrees) * axis.inv()
        quats[:, skeleton.index(name)] = local.as_quat()
    return Motion(str(path), "amc", float(rate_hz), skeleton, quats, translations)
