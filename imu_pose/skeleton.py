"""A joint hierarchy and its forward kinematics, vectorised over frames.

Conventions (used everywhere in kneestream): rotations act on column vectors; a joint's local
rotation maps its own frame into its parent's, so the global orientation is
``G[j] = G[parent] * L[j]`` and a joint sits at ``p[j] = p[parent] + G[parent] @ t[j]``, where
``t[j]`` is its translation from the parent (the bone offset) in the parent's frame.
Quaternions are stored as arrays in scipy's scalar-last order ``[x, y, z, w]``.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Skeleton:
    """Joint names, parent indices (-1 for the root) and rest offsets from the parent, metres."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets_m: np.ndarray  # (J, 3)

    def __post_init__(self) -> None:
        if len(self.names) != len(self.parents) or self.offsets_m.shape != (len(self.names), 3):
            raise ValueError("skeleton names, parents and offsets disagree in length")
        for joint, parent in enumerate(self.parents):
            if parent >= joint:
                raise ValueError(f"joint {self.names[joint]!r}: parents must come before their children")
        if len(set(self.names)) != len(self.names):
            raise ValueError("skeleton joint names are not unique")

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; KeyError naming it when absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r} in this skeleton") from None


@dataclass(frozen=True)
class GlobalPose:
    """Forward kinematics result for F frames and J joints."""

    orientations: np.ndarray  # (F, J, 4) quaternions, joint frame -> world
    positions_m: np.ndarray  # (F, J, 3)

    def orientation(self, joint: int) -> Rotation:
        """Global orientation of one joint over all frames, shape (F,)."""
        return Rotation.from_quat(self.orientations[:, joint])


def forward_kinematics(skeleton: Skeleton, local_quats: np.ndarray, translations_m: np.ndarray) -> GlobalPose:
    """Global orientation and position of every joint in every frame.

    ``local_quats`` is (F, J, 4); ``translations_m`` is (F, J, 3) or broadcastable to it:
    row 0 is the root's world position, the others each joint's offset from its parent (a BVH
    position channel, or the rest offset).
    """
    n_frames, n_joints = local_quats.shape[:2]
    if n_joints != skeleton.n_joints:
        raise ValueError(f"{n_joints} local rotations for a skeleton of {skeleton.n_joints} joints")
    translations_m = np.array(np.broadcast_to(translations_m, (n_frames, n_joints, 3)))  # writable copy
    quats = np.empty((n_frames, n_joints, 4))
    positions = np.empty((n_frames, n_joints, 3))
    globals_: list[Rotation] = []
    for joint, parent in enumerate(skeleton.parents):
        local = Rotation.from_quat(local_quats[:, joint])
        if parent < 0:
            glob = local
            positions[:, joint] = translations_m[:, joint]
        else:
            glob = globals_[parent] * local
            positions[:, joint] = positions[:, parent] + globals_[parent].apply(translations_m[:, joint])
        globals_.append(glob)
        quats[:, joint] = glob.as_quat()
    return GlobalPose(quats, positions)
