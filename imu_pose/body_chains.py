"""Which joints of an unknown skeleton move the body's main bones, found from where they are as it moves.

Names differ from rig to rig, so the joints are found by the shape of the hierarchy and by where
the joints are in upright frames: the feet are the two lowest end joints whose chains part at hip
height (the pelvis joint, where they part), the head the highest, the arms the two longest
chains that leave the trunk above the pelvis (the sternum joint, where they leave). Along a limb
the thigh and upper arm are the first joints whose bone is long, so that short helper bones
(CMU's ``lButtock``, a hip offset) are passed over, and joints named as twist, roll or share bones
are never chosen. Left and right come from the direction of travel: the body's left is the
walker's left, ``up x forward``.
"""

import itertools
import re

import numpy as np

from imu_pose.skeleton import Skeleton

_HELPER_NAME = re.compile(r"twist|roll|share", re.IGNORECASE)
# Bone lengths that make a main bone, as shares of the stature: thigh and shank are about a
# quarter of it, the upper arm a sixth, the forearm (elbow to wrist) an eighth.
_LEG_BONE_SHARE = 0.12
_UPPER_ARM_SHARE = 0.10
_FOREARM_SHARE = 0.07
_MOVING_DEG = 1.0  # a joint whose rotation never strays this far from its mean carries no motion


class BodyNotFoundError(ValueError):
    """The skeleton's motion does not show a person whose main bones can be told apart."""


def body_joints(positions: np.ndarray) -> np.ndarray:
    """(J,) False for joints that stay exactly where they are while others move: a world origin
    some exporters put at the root (Bandai's ``joint_Root``), which is no part of the body."""
    travel = np.ptp(positions, axis=0).max(axis=1)
    return travel > 0 if travel.max() > 0 else np.ones(len(travel), bool)


def stature(positions: np.ndarray) -> float:
    """Median over frames of the body's height (top joint to bottom joint), in the positions' unit."""
    heights = positions[:, body_joints(positions), 1]
    return float(np.median(heights.max(axis=1) - heights.min(axis=1)))


def find_body_joints(
    skeleton: Skeleton, positions: np.ndarray, local_quats: np.ndarray, rate_hz: float
) -> dict[str, str]:
    """Canonical segment -> joint name for every segment that can be found.

    ``positions`` is (F, J, 3) in any length unit with +Y up (the rig's up turned onto +Y);
    ``local_quats`` (F, J, 4) tells joints that move from joints that never do.
    """
    chains = _Chains(skeleton)
    size = stature(positions)
    height = np.median(positions[:, :, 1], axis=0)
    leaves = [j for j in range(skeleton.n_joints) if not chains.children[j]]
    foot_a = min(leaves, key=lambda j: height[j])
    hip_level = [j for j in leaves if height[chains.lca(foot_a, j)] - height[foot_a] > 0.3 * size and j != foot_a]
    if not hip_level:
        raise BodyNotFoundError("found no two legs: no two low end joints whose chains part at hip height")
    foot_b = min(hip_level, key=lambda j: height[j])
    pelvis = chains.lca(foot_a, foot_b)
    legs = {chains.child_towards(pelvis, foot_a), chains.child_towards(pelvis, foot_b)}
    upper = [j for j in leaves if not any(chains.is_under(j, leg) for leg in legs)]
    if not upper:
        raise BodyNotFoundError("found no trunk: every end joint is below the pelvis")
    head_leaf = max(upper, key=lambda j: height[j])
    trunk = chains.path(chains.lca(pelvis, head_leaf), head_leaf)
    moving = _moving(local_quats)
    left_of_walker = _walker_left(positions, pelvis, rate_hz)

    found: dict[str, str] = {"pelvis": skeleton.names[pelvis]}
    leg_chains = [chains.path(pelvis, foot)[1:] for foot in (foot_a, foot_b)]
    a_is_left = _side(positions, leg_chains[0], leg_chains[1], left_of_walker) > 0
    for side, chain in zip(("l", "r") if a_is_left else ("r", "l"), leg_chains, strict=True):
        thigh, shank = _main_bones(chains, positions, chain, size, _LEG_BONE_SHARE, _LEG_BONE_SHARE)
        if thigh is not None:
            found[f"{side}_thigh"] = skeleton.names[thigh]
        if shank is not None:
            found[f"{side}_shank"] = skeleton.names[shank]

    limb_roots = [c for t in trunk[1:] for c in chains.children[t] if c not in trunk]
    limb_roots = [r for r in limb_roots if chains.reach(r) > 0.25 * size]
    arms = sorted(limb_roots, key=chains.reach, reverse=True)[:2]
    sternum = None
    if len(arms) == 2:
        sternum = chains.lca(chains.parents[arms[0]], chains.parents[arms[1]])
        found["sternum"] = skeleton.names[sternum]
        arm_chains = [chains.path(arm, chains.farthest_leaf(arm)) for arm in arms]
        hips = [skeleton.index(found[s]) for s in ("l_thigh", "r_thigh") if s in found]
        body_left = _hip_axis(positions, *hips) if len(hips) == 2 else left_of_walker
        first_is_left = _side(positions, arm_chains[0], arm_chains[1], body_left) > 0
        for side, chain in zip(("l", "r") if first_is_left else ("r", "l"), arm_chains, strict=True):
            upper_arm, forearm = _main_bones(chains, positions, chain, size, _UPPER_ARM_SHARE, _FOREARM_SHARE)
            if upper_arm is None:
                continue
            found[f"{side}_upper_arm"] = skeleton.names[upper_arm]
            if forearm is not None:
                found[f"{side}_forearm"] = skeleton.names[forearm]
            before = [j for j in chain[: chain.index(upper_arm)] if not _HELPER_NAME.search(skeleton.names[j])]
            if before:
                found[f"{side}_shoulder"] = skeleton.names[before[-1]]
    above = trunk[trunk.index(sternum) + 1 : -1] if sternum is not None else []
    if above:
        moved = [j for j in above if moving[j] and not _HELPER_NAME.search(skeleton.names[j])]
        found["head"] = skeleton.names[moved[-1] if moved else above[0]]
    return found


class _Chains:
    """Parent and child look-ups over a skeleton's hierarchy."""

    def __init__(self, skeleton: Skeleton) -> None:
        self.skeleton = skeleton
        self.parents = skeleton.parents
        self.children: list[list[int]] = [[] for _ in skeleton.names]
        for joint, parent in enumerate(skeleton.parents):
            if parent >= 0:
                self.children[parent].append(joint)
        self.lengths = np.linalg.norm(skeleton.offsets_m, axis=1)

    def ancestry(self, joint: int) -> list[int]:
        """Root first, ``joint`` last."""
        line = [joint]
        while self.parents[line[-1]] >= 0:
            line.append(self.parents[line[-1]])
        return line[::-1]

    def lca(self, a: int, b: int) -> int:
        common = -1
        for x, y in zip(self.ancestry(a), self.ancestry(b), strict=False):
            if x != y:
                break
            common = x
        return common

    def is_under(self, joint: int, ancestor: int) -> bool:
        return ancestor in self.ancestry(joint)

    def path(self, top: int, bottom: int) -> list[int]:
        """``top`` to ``bottom`` inclusive; ``top`` must be an ancestor of ``bottom``."""
        line = self.ancestry(bottom)
        return line[line.index(top) :]

    def child_towards(self, top: int, bottom: int) -> int:
        return self.path(top, bottom)[1]

    def reach(self, joint: int) -> float:
        """Longest chain of bones below ``joint``, counting its own."""
        return self.lengths[joint] + max((self.reach(c) for c in self.children[joint]), default=0.0)

    def farthest_leaf(self, joint: int) -> int:
        if not self.children[joint]:
            return joint
        return self.farthest_leaf(max(self.children[joint], key=self.reach))


def _main_bones(
    chains: _Chains, positions: np.ndarray, chain: list[int], size: float, first_share: float, second_share: float
) -> tuple[int | None, int | None]:
    """The first joint of ``chain`` whose bone is long, and the next if its bone is long too."""
    kept = [j for j in chain if not _HELPER_NAME.search(chains.skeleton.names[j]) or j == chain[-1]]
    bones = [
        float(np.median(np.linalg.norm(positions[:, b] - positions[:, a], axis=1))) for a, b in itertools.pairwise(kept)
    ]
    for index, length in enumerate(bones):
        if length > first_share * size:
            second = index + 1
            if second < len(bones) and bones[second] > second_share * size:
                return kept[index], kept[second]
            return kept[index], None
    return None, None


def _moving(local_quats: np.ndarray) -> np.ndarray:
    """(J,) True for joints whose rotation strays from its mean by more than ``_MOVING_DEG``."""
    mean = np.mean(local_quats * np.sign(np.sum(local_quats * local_quats[:1], axis=-1, keepdims=True)), axis=0)
    mean /= np.linalg.norm(mean, axis=-1, keepdims=True)
    cos_half = np.clip(np.abs(np.sum(local_quats * mean, axis=-1)), 0.0, 1.0)
    return np.degrees(2 * np.arccos(cos_half)).max(axis=0) > _MOVING_DEG


def _walker_left(positions: np.ndarray, pelvis: int, rate_hz: float) -> np.ndarray | None:
    """(F, 3) unit horizontal direction to the walker's left in frames where the pelvis travels, else None."""
    root = positions[:, pelvis]
    if len(root) < 3:
        return None
    velocity = np.gradient(root, axis=0) * rate_hz
    velocity[:, 1] = 0.0
    speed = np.linalg.norm(velocity, axis=1)
    travelling = speed > 0.5 * np.median(speed) + 1e-9
    if travelling.sum() < 2:
        return None
    forward = velocity / np.maximum(speed[:, None], 1e-12)
    left = np.cross([0.0, 1.0, 0.0], forward)
    left[~travelling] = 0.0
    return left


def _hip_axis(positions: np.ndarray, left_hip: int, right_hip: int) -> np.ndarray:
    """(F, 3) unit horizontal direction from the right hip to the left."""
    axis = positions[:, left_hip] - positions[:, right_hip]
    axis[:, 1] = 0.0
    return axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)


def _side(positions: np.ndarray, chain_a: list[int], chain_b: list[int], left: np.ndarray | None) -> float:
    """Positive where chain A lies to the left of chain B (on average over frames)."""
    if left is None:
        raise BodyNotFoundError("cannot tell left from right: the body does not travel (give a walk)")
    apart = positions[:, chain_a].mean(axis=1) - positions[:, chain_b].mean(axis=1)
    return float(np.sum(apart * left))
