"""The one in-memory motion type every reader returns."""

from dataclasses import dataclass, replace

import numpy as np

from imu_pose.skeleton import GlobalPose, Skeleton, forward_kinematics


@dataclass(frozen=True)
class Motion:
    """A recording: its rate, skeleton, per-frame local rotations (quaternions) and joint translations.

    ``translations_m[:, 0]`` is the root's world position; the other rows are each joint's offset
    from its parent (constant for most rigs, a broadcast view then). ``raw_expmap`` keeps the
    exp-map rows exactly as an exp-map file stores them (Human3.6M and CMU exp-map only), for the
    ``paper`` preset that reproduces the AEPM code's input.
    """

    source: str
    format: str
    rate_hz: float
    skeleton: Skeleton
    local_quats: np.ndarray  # (F, J, 4), scipy order [x, y, z, w]
    translations_m: np.ndarray  # (F, J, 3), may be a read-only broadcast view
    raw_expmap: np.ndarray | None = None  # (F, rows, 3)

    @property
    def n_frames(self) -> int:
        return self.local_quats.shape[0]

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.rate_hz

    @property
    def root_position_m(self) -> np.ndarray:
        return self.translations_m[:, 0]

    def from_frame(self, first: int) -> "Motion":
        """The motion from frame ``first`` on."""
        raw = None if self.raw_expmap is None else self.raw_expmap[first:]
        return replace(self, local_quats=self.local_quats[first:], translations_m=self.translations_m[first:],
                       raw_expmap=raw)  # fmt: skip

    def global_pose(self) -> GlobalPose:
        return forward_kinematics(self.skeleton, self.local_quats, self.translations_m)
