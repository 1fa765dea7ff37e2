"""Quaternion arithmetic on plain arrays: joint tokens, calibration turns and thigh angles.

scipy's ``Rotation`` is the reference everywhere else, and these functions are tested equal to it
(``tests/test_quaternions.py``). They exist because a ``Rotation`` of a dozen quaternions spends
most of its time building itself (array-API dispatch, validation, normalisation: about 30 µs per
construction or product), which the service once paid several times a device and frame. The live
frame is now compiled (``imu_pose.live_frame``); these are its reference, and the path of whole
recordings (evaluation, training data).

Quaternions are scipy's order, [x, y, z, w], unit length, in arrays of shape (..., 4); rotation
vectors are (..., 3) in radians. A product ``multiply(a, b)`` is the rotation ``a * b`` of scipy
(``b`` first, then ``a``).
"""

import numpy as np

# ``a * b`` = L(a) b, with L(a)[i, j] = sign[i, j] · a[index[i, j]]: one product of small arrays
# in place of sixteen (the arrays here are a few dozen quaternions, where each numpy call counts).
_LEFT_INDEX = np.array([[3, 2, 1, 0], [2, 3, 0, 1], [1, 0, 3, 2], [0, 1, 2, 3]])
_LEFT_SIGN = np.array([[1.0, -1.0, 1.0, 1.0], [1.0, 1.0, -1.0, 1.0], [-1.0, 1.0, 1.0, 1.0], [-1.0, -1.0, -1.0, 1.0]])


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) Hamilton products ``a * b`` (broadcasting)."""
    return (np.asarray(a)[..., _LEFT_INDEX] * _LEFT_SIGN @ np.asarray(b)[..., None])[..., 0]


def inverse(q: np.ndarray) -> np.ndarray:
    """(..., 4) the inverse rotations (the conjugates of unit quaternions)."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def as_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors of angle in [0, π], as ``Rotation.as_rotvec``."""
    w = q[..., 3:]
    vector = q[..., :3] * np.copysign(1.0, w)  # the same rotation with w >= 0: the shorter way round
    norm = np.sqrt(np.sum(vector * vector, axis=-1, keepdims=True))
    angle = 2.0 * np.arctan2(norm, np.abs(w))
    # angle / sin(angle / 2); below 1e-12 it is 2 to within 1e-24 (w = 1)
    return vector * np.divide(angle, norm, out=np.full_like(norm, 2.0), where=norm > 1e-12)


def from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions of (..., 3) rotation vectors, as ``Rotation.from_rotvec``."""
    angle = np.sqrt(np.sum(rotvec * rotvec, axis=-1, keepdims=True))
    # sin(angle / 2) / angle = sinc(angle / 2π) / 2, well defined at zero
    return np.concatenate([rotvec * (0.5 * np.sinc(angle / (2.0 * np.pi))), np.cos(angle / 2.0)], axis=-1)


def about_y(angle_rad: np.ndarray) -> np.ndarray:
    """(..., 4) rotations by ``angle_rad`` about the y axis, as ``Rotation.from_euler("y", angle)``."""
    half = np.asarray(angle_rad) / 2.0
    zero = np.zeros_like(half)
    return np.stack([zero, np.sin(half), zero, np.cos(half)], axis=-1)


def as_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices, as ``Rotation.as_matrix``: column j is where axis j goes."""
    x, y, z, w = (q[..., i] for i in range(4))
    rows = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
        [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
        [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)
