import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose.skeleton import Skeleton, forward_kinematics


def _chain() -> Skeleton:
    # root -> upper (1 m along -y) -> lower (0.5 m along -y) -> tip
    offsets = np.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, -0.5, 0.0]])
    return Skeleton(("root", "knee", "tip"), (-1, 0, 1), offsets)


def test_two_bone_chain_positions_and_orientations():
    skeleton = _chain()
    # Frame 0: rest. Frame 1: root turned 90 deg about z, knee bent 90 deg about x.
    locals_ = np.stack(
        [
            Rotation.identity(3).as_quat(),
            Rotation.from_rotvec([[0, 0, np.pi / 2], [np.pi / 2, 0, 0], [0, 0, 0]]).as_quat(),
        ]
    )
    root = np.array([[[0.0, 2.0, 0.0]], [[1.0, 2.0, 0.0]]])
    translations = np.concatenate([root, np.broadcast_to(skeleton.offsets_m[1:], (2, 2, 3))], axis=1)
    pose = forward_kinematics(skeleton, locals_, translations)
    np.testing.assert_allclose(pose.positions_m[0], [[0, 2, 0], [0, 1, 0], [0, 0.5, 0]], atol=1e-12)
    # The root turn takes -y to +x; the knee then bends the lower bone from -y to -z.
    np.testing.assert_allclose(pose.positions_m[1], [[1, 2, 0], [2, 2, 0], [2, 2, -0.5]], atol=1e-12)
    expected = Rotation.from_rotvec([0, 0, np.pi / 2]) * Rotation.from_rotvec([np.pi / 2, 0, 0])
    assert (pose.orientation(1)[1] * expected.inv()).magnitude() < 1e-12


def test_skeleton_rejects_children_before_parents():
    with pytest.raises(ValueError, match="parents must come before"):
        Skeleton(("a", "b"), (1, -1), np.zeros((2, 3)))
