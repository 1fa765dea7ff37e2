"""Segment orientations in the canonical frame, computed from a motion and its rig mapping."""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.motion import Motion
from imu_pose.rig import Rig
from imu_pose.segments import SEGMENTS


@dataclass(frozen=True)
class SegmentOrientations:
    """Per-frame orientation of each available segment: T-pose frame -> world (+Y up).

    The IMU front end produces the same type from calibrated sensors, so everything downstream
    (joint angles, knee flexion, the model) is blind to where orientations came from.
    """

    rate_hz: float
    segments: tuple[str, ...]
    quats: np.ndarray  # (F, S, 4), scipy order [x, y, z, w]

    @property
    def n_frames(self) -> int:
        return self.quats.shape[0]

    def rotation(self, segment: str) -> Rotation:
        """The segment's orientation over all frames, shape (F,)."""
        try:
            index = self.segments.index(segment)
        except ValueError:
            raise KeyError(f"segment {segment!r} is not available") from None
        return Rotation.from_quat(self.quats[:, index])


def segment_orientations(motion: Motion, rig: Rig) -> SegmentOrientations:
    """Forward kinematics, then each mapped joint's frame re-based onto its segment's T-pose.

    A segment's orientation is ``Q(t) = W G(t) C⁻¹`` with ``G`` the joint's global orientation,
    ``W`` the rig-to-canonical world turn and ``C`` the joint's orientation at the T-pose, so that
    ``Q`` is the identity exactly when the body stands in the T-pose facing +Z.
    """
    rest = rig.tpose_orientations(motion.skeleton)
    pose = motion.global_pose()
    present = tuple(s for s in SEGMENTS if s in rest)
    quats = np.empty((motion.n_frames, len(present), 4))
    for index, segment in enumerate(present):
        joint = motion.skeleton.index(rig.segments[segment].joint)
        quats[:, index] = (rig.world_to_canonical * pose.orientation(joint) * rest[segment].inv()).as_quat()
    return SegmentOrientations(motion.rate_hz, present, quats)
