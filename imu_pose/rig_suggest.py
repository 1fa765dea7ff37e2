"""A rig mapping draft for an unknown skeleton, from upright walking frames (``kneestream rig suggest``).

For each segment the joint is found by ``body_chains``; its T-pose orientation is the one that
gives the built-in rigs' mean walking posture (``walking_posture``), built in the order of the
body's tree from the pelvis down. The pelvis faces the way its hips say (its left hip towards +X)
and tilts as the reference pelvis does. That orientation is written as ``axes``, the nearest
orientation whose local axes lie along the canonical ones, because most rigs' joint frames do;
what remains is written as a ``turn`` only where it is more than people differ in their walking
(the reference's spread plus a margin), so that the draft keeps a person's own posture and
removes only a zero pose that is no natural posture.
"""

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.body_chains import body_joints, find_body_joints, stature
from imu_pose.errors import MotionFileError
from imu_pose.motion import Motion
from imu_pose.rig import Rig, SegmentMapping
from imu_pose.segments import SEGMENT_PARENT, SEGMENTS
from imu_pose.walking_posture import REFERENCE_SPREAD_DEG, UPRIGHT_TILT_DEG, reference_posture

_UNITS_M = {1.0: "metres", 0.01: "centimetres", 0.001: "millimetres", 0.0254: "inches"}
_TYPICAL_STATURE_M = 1.7
_WALKING_SPEED_M_S = 0.3  # slower than this the pelvis is not walking
_TURN_MARGIN_DEG = 5.0  # beyond the reference's spread, before a posture counts as unnatural
_MIN_TURN_DEG = 10.0
_AXIS_NAMES = {(1, 0, 0): "+X", (-1, 0, 0): "-X", (0, 1, 0): "+Y", (0, -1, 0): "-Y", (0, 0, 1): "+Z", (0, 0, -1): "-Z"}


@dataclass(frozen=True)
class SegmentSuggestion:
    segment: str
    joint: str
    axes: tuple[str, str]
    turn_deg: tuple[float, float, float] | None
    off_reference_deg: float  # mean walking posture with the axes alone, from the reference's
    turn_above_deg: float  # a turn is suggested where off_reference_deg exceeds this


@dataclass(frozen=True)
class RigSuggestion:
    name: str
    unit_m: float
    up: str
    lead_in_frames: int
    segments: list[SegmentSuggestion]
    n_frames_used: int
    n_frames: int
    n_walks: int
    stature_m: float

    def as_rig(self) -> Rig:
        mappings = {s.segment: SegmentMapping(s.joint, None, s.axes, s.turn_deg) for s in self.segments}
        return Rig(self.name, self.unit_m, self.up, mappings, self.lead_in_frames)

    def as_toml(self, source: str) -> str:
        """The draft in the documented rig mapping format, with the evidence as comments."""
        unit = _UNITS_M.get(self.unit_m, "file units")
        lines = [
            f"# Rig mapping drafted by `kneestream rig suggest` from {source}: {self.n_frames_used} upright",
            f"# walking frames of {self.n_frames} in {self.n_walks} file(s). Check it on each file with",
            "# `kneestream inspect FILE --format bvh --rig THIS.toml`.",
            "# axes: where the joint's local x and y axes point at the T-pose (canonical +X left, +Y up,",
            "# +Z forward); turn: a rotation vector in degrees in that frame, applied after the axes.",
            f'name = "{self.name}"',
            f"unit_m = {self.unit_m:g}  # {unit}: the joints span {self.stature_m:.2f} m top to bottom",
            f'up = "{self.up}"',
            f"lead_in_frames = {self.lead_in_frames}",
            "",
            "[segments]",
        ]
        for s in self.segments:
            fields = f'joint = "{s.joint}", axes = ["{s.axes[0]}", "{s.axes[1]}"]'
            if s.turn_deg is not None:
                fields += ", turn = [{:.1f}, {:.1f}, {:.1f}]".format(*s.turn_deg)
            note = f"walking posture {s.off_reference_deg:.1f} deg from the built-in rigs'"
            note += " (turned)" if s.turn_deg is not None else f" (a turn above {s.turn_above_deg:.0f})"
            lines.append(f"{s.segment} = {{ {fields} }}  # {note}")
        return "\n".join(lines) + "\n"


def suggest_rig(motions: Sequence[Motion], name: str, draft: Rig | None = None) -> RigSuggestion:
    """A mapping draft for the walks ``motions`` (one rig, lengths in file units, as read), pooled;
    ``draft`` fixes the unit, up axis, lead-in and the joints of the segments it names."""
    if not motions:
        raise ValueError("rig suggest needs at least one walk")
    if draft is not None and draft.lead_in_frames:
        motions = [m.from_frame(min(draft.lead_in_frames, m.n_frames - 1)) for m in motions]
    poses = [m.global_pose() for m in motions]
    up = draft.up if draft is not None else _detect_up(poses[0].positions_m)
    world = Rig(name, 1.0, up, {}).world_to_canonical
    positions = [world.apply(p.positions_m.reshape(-1, 3)).reshape(p.positions_m.shape) for p in poses]
    size = float(np.median([stature(p) for p in positions]))
    unit_m = draft.unit_m if draft is not None else _detect_unit(size)
    first = motions[0]
    joints = find_body_joints(first.skeleton, positions[0], first.local_quats, first.rate_hz)
    if draft is not None:
        joints.update({segment: mapping.joint for segment, mapping in draft.segments.items()})
    for segment in ("pelvis", "l_thigh", "r_thigh"):
        if segment not in joints:
            raise ValueError(f"found no {segment} joint; name it in a draft (--rig DRAFT)")
    walks: list[tuple[dict[str, Rotation], Rotation]] = []  # per walk: segment joints' frames, hip heading
    n_used = 0
    for motion, pose, place in zip(motions, poses, positions, strict=True):
        lacking = sorted(j for j in joints.values() if j not in motion.skeleton.names)
        if lacking:
            raise MotionFileError(motion.source, f"lacks joint(s) {', '.join(lacking)} of the other walks")
        index = {segment: motion.skeleton.index(joint) for segment, joint in joints.items()}
        frames = _upright_walking(place * unit_m, index, motion.rate_hz)
        n_used += int(frames.sum())
        frames_of = {s: world * pose.orientation(j)[frames] for s, j in index.items()}
        walks.append((frames_of, _hip_heading(place[frames], index["l_thigh"], index["r_thigh"])))
    reference = reference_posture()

    tpose: dict[str, Rotation] = {}
    suggestions = []
    for segment in (s for s in SEGMENTS if s in joints):
        if segment == "pelvis":
            seen = Rotation.concatenate([heading.inv() * frames_of["pelvis"] for frames_of, heading in walks])
            estimate = reference["pelvis"].inv() * seen.mean()
        else:
            parent, expected = _mapped_parent(segment, tpose, reference)
            seen = Rotation.concatenate([(f[parent] * tpose[parent].inv()).inv() * f[segment] for f, _ in walks])
            estimate = expected.inv() * seen.mean()
        axes, snapped = _nearest_axes(estimate)
        remainder = estimate * snapped.inv()
        off_deg = float(np.degrees(remainder.magnitude()))
        above_deg = max(_MIN_TURN_DEG, REFERENCE_SPREAD_DEG[segment] + _TURN_MARGIN_DEG)
        turn = None
        if off_deg > above_deg:
            x, y, z = (round(float(v), 1) for v in remainder.as_rotvec(degrees=True))
            turn = (x, y, z)
            snapped = Rotation.from_rotvec(turn, degrees=True) * snapped
        tpose[segment] = snapped
        suggestions.append(SegmentSuggestion(segment, joints[segment], axes, turn, off_deg, above_deg))
    lead_in = draft.lead_in_frames if draft is not None else 0
    n_frames = sum(m.n_frames for m in motions)
    return RigSuggestion(name, unit_m, up, lead_in, suggestions, n_used, n_frames, len(motions), size * unit_m)


def _detect_up(positions: np.ndarray) -> str:
    """``+y`` or ``+z``: the axis the body is tallest along (rigs stand the right way up; a root
    that stays at the floor while the body walks, as Bandai's, defeats any test of which end is down)."""
    positions = positions[:, body_joints(positions)]
    extent = np.median(positions.max(axis=1) - positions.min(axis=1), axis=0)
    axis = "xyz"[int(np.argmax(extent))]
    if axis == "x":
        raise ValueError("the body stands along x; rig mappings know only +y and +z up")
    return "+" + axis


def _detect_unit(size: float) -> float:
    """The length unit that makes the body's stature most like a person's."""
    return min(_UNITS_M, key=lambda unit: abs(math.log(size * unit / _TYPICAL_STATURE_M)))


def _upright_walking(positions_m: np.ndarray, index: dict[str, int], rate_hz: float) -> np.ndarray:
    """(F,) frames where the trunk stands within the upright tilt and the pelvis walks, or, in a
    file with under a second of them, every upright frame."""
    top = index.get("sternum", index.get("head"))
    if top is None:
        upright = np.ones(len(positions_m), bool)
    else:
        trunk = positions_m[:, top] - positions_m[:, index["pelvis"]]
        cos = trunk[:, 1] / np.maximum(np.linalg.norm(trunk, axis=1), 1e-12)
        upright = cos > np.cos(np.radians(UPRIGHT_TILT_DEG))
    velocity = (
        np.gradient(positions_m[:, index["pelvis"]], axis=0) * rate_hz if len(positions_m) > 1 else np.zeros((1, 3))
    )
    window = max(1, int(rate_hz / 2))
    speed = np.convolve(np.linalg.norm(velocity[:, [0, 2]], axis=1), np.ones(window) / window, mode="same")
    walking = upright & (speed > _WALKING_SPEED_M_S)
    chosen = walking if walking.sum() >= rate_hz else upright
    if not chosen.any():
        raise ValueError("no upright frames: the trunk is never within 30 deg of vertical")
    return chosen


def _hip_heading(positions: np.ndarray, left_hip: int, right_hip: int) -> Rotation:
    """(F,) turn about the vertical that takes +X onto the horizontal right-to-left hip axis."""
    axis = positions[:, left_hip] - positions[:, right_hip]
    return Rotation.from_euler("y", np.arctan2(-axis[:, 2], axis[:, 0])[:, None])


def _mapped_parent(segment: str, tpose: dict[str, Rotation], reference: dict[str, Rotation]) -> tuple[str, Rotation]:
    """The nearest mapped ancestor and the reference posture of ``segment`` relative to it."""
    expected = reference[segment]
    parent = SEGMENT_PARENT[segment]
    while parent not in tpose:
        expected = reference[parent] * expected
        parent = SEGMENT_PARENT[parent]
    return parent, expected


def _nearest_axes(rotation: Rotation) -> tuple[tuple[str, str], Rotation]:
    """The orientation nearest ``rotation`` whose columns lie along canonical axes, and its axes names."""
    matrix = rotation.as_matrix()
    best, best_trace = None, -np.inf
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            candidate = np.zeros((3, 3))
            for column, (row, sign) in enumerate(zip(perm, signs, strict=True)):
                candidate[row, column] = sign
            if np.linalg.det(candidate) < 0:
                continue
            trace = float(np.trace(candidate.T @ matrix))
            if trace > best_trace:
                best, best_trace = candidate, trace
    assert best is not None
    names = tuple(_AXIS_NAMES[tuple(int(v) for v in best[:, column])] for column in (0, 1))
    return (names[0], names[1]), Rotation.from_matrix(best)
