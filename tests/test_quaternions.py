"""The hot path's quaternion arithmetic against scipy's ``Rotation``, the reference."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imu_pose import live_frame, quaternions


def _rotations(n: int, seed: int) -> Rotation:
    """Random rotations, with tiny ones, half turns and quaternions of negative w among them."""
    rng = np.random.default_rng(seed)
    quats = Rotation.random(n, random_state=seed).as_quat()
    quats[: n // 4] *= -1.0  # the same rotations, the other sign
    tiny = rng.normal(size=(5, 3)) * np.array([[1e-14], [1e-9], [1e-6], [1e-3], [0.0]])
    half = rng.normal(size=(3, 3))
    half = half / np.linalg.norm(half, axis=1, keepdims=True) * (np.pi - np.array([[0.0], [1e-9], [1e-5]]))
    return Rotation.from_quat(np.concatenate([quats, Rotation.from_rotvec(np.concatenate([tiny, half])).as_quat()]))


def _same_rotation(mine: np.ndarray, reference: np.ndarray, atol: float = 1e-12) -> None:
    sign = np.sign(np.sum(mine * reference, axis=-1, keepdims=True))
    np.testing.assert_allclose(mine * sign, reference, atol=atol)


def test_products_and_inverses_equal_scipys():
    a, b = _rotations(64, 1), _rotations(64, 2)
    np.testing.assert_allclose(quaternions.multiply(a.as_quat(), b.as_quat()), (a * b).as_quat(), atol=1e-15)
    _same_rotation(quaternions.inverse(a.as_quat()), a.inv().as_quat())
    # broadcasting: one rotation against many, as the calibration's turns are applied
    one = a[0].as_quat()
    np.testing.assert_allclose(quaternions.multiply(one, b.as_quat()), (a[0] * b).as_quat(), atol=1e-15)


def test_rotation_vectors_equal_scipys_both_ways():
    rotations = _rotations(64, 3)
    np.testing.assert_allclose(quaternions.as_rotvec(rotations.as_quat()), rotations.as_rotvec(), atol=1e-9)
    away_from_half_turn = rotations.magnitude() < np.pi - 1e-6  # there ±axis are one rotation
    np.testing.assert_allclose(
        quaternions.as_rotvec(rotations.as_quat())[away_from_half_turn],
        rotations.as_rotvec()[away_from_half_turn],
        atol=1e-12,
    )
    vectors = rotations.as_rotvec()
    _same_rotation(quaternions.from_rotvec(vectors), Rotation.from_rotvec(vectors).as_quat())
    # (F, S, 3) in, (F, S, 4) out: the shapes of the hot path
    grid = vectors[:60].reshape(5, 12, 3)
    assert quaternions.from_rotvec(grid).shape == (5, 12, 4)
    assert quaternions.as_rotvec(quaternions.from_rotvec(grid)).shape == (5, 12, 3)


@pytest.mark.parametrize("angle_rad", [0.0, 1e-10, 0.3, -2.5, np.pi])
def test_turns_about_y_equal_scipys(angle_rad: float):
    angles = np.array([angle_rad, -angle_rad, 1.0])
    _same_rotation(quaternions.about_y(angles), Rotation.from_euler("y", angles[:, None]).as_quat())


def test_matrices_equal_scipys():
    rotations = _rotations(64, 4)
    np.testing.assert_allclose(quaternions.as_matrix(rotations.as_quat()), rotations.as_matrix(), atol=1e-12)
    assert quaternions.as_matrix(rotations.as_quat()[:60].reshape(5, 12, 4)).shape == (5, 12, 3, 3)


def test_compiled_slerp_equals_scipys_through_tiny_turns_and_half_turns():
    """``live_frame.interpolate_tracks``, one two-sample track per pair, each at its own fraction."""
    q0, q1 = _rotations(64, 5), _rotations(64, 6)
    alpha = np.random.default_rng(6).uniform(0.0, 1.0, len(q0))
    reference = q0 * Rotation.from_rotvec((q0.inv() * q1).as_rotvec() * alpha[:, None])
    times = np.tile([0.0, 1.0], (len(q0), 1))
    wxyz = np.stack([q0.as_quat(), q1.as_quat()], axis=1)[..., [3, 0, 1, 2]]  # (S, 2, 4)
    out = live_frame.interpolate_tracks(times, wxyz, np.ones(len(q0), dtype=np.int64), alpha, 0.0)  # (F, S, 4)
    mine = out[np.arange(len(q0)), np.arange(len(q0))][:, [1, 2, 3, 0]]
    _same_rotation(mine, reference.as_quat(), atol=1e-9)
