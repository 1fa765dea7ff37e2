"""The IMU-like input errors of training (aepm/perturbation.py): the knee stays the truth, the
errors follow the profile, and ``max_scale`` (``kneestream train --perturb-scale``) scales them."""

import numpy as np
from scipy.spatial.transform import Rotation

from aepm.perturbation import TokenPerturbation

KNEE = 15


def _windows(rng: np.random.Generator) -> np.ndarray:
    """(B, F, T, 3) raw windows: a root [tilt_x, heading rate, tilt_z] and joint rotation vectors."""
    return rng.normal(0.0, 0.5, (400, 25, 16, 3))


def _joint_error_deg(clean: np.ndarray, perturbed: np.ndarray) -> np.ndarray:
    """(B, F, J, 3) each joint's error as a rotation vector in degrees, in the joint's own frame."""
    a = Rotation.from_rotvec(clean[:, :, 1:KNEE].reshape(-1, 3))
    b = Rotation.from_rotvec(perturbed[:, :, 1:KNEE].reshape(-1, 3))
    return np.degrees((a.inv() * b).as_rotvec()).reshape(*clean.shape[:2], KNEE - 1, 3)


def test_the_knee_stays_the_truth_and_the_joints_get_the_profiles_error():
    windows = _windows(np.random.default_rng(0))
    profile = TokenPerturbation()
    out = profile.apply(windows, KNEE, np.random.default_rng(1))
    np.testing.assert_array_equal(out[:, :, KNEE], windows[:, :, KNEE])
    error = _joint_error_deg(windows, out)
    # Constant over the window but for the per-frame noise: the window's mean error is the offset.
    offset = error.mean(axis=1)  # (B, J, 3)
    within = error - offset[:, None]
    # scale ~ U(0, 2): E[scale²] = 4/3, so the offset's rms per axis is 1.5 · sqrt(4/3) deg
    np.testing.assert_allclose(np.sqrt((offset**2).mean()), 1.5 * np.sqrt(4 / 3), rtol=0.05)
    np.testing.assert_allclose(np.sqrt((within**2).mean()), 0.2 * np.sqrt(4 / 3), rtol=0.1)
    tilt = out[:, 0, 0, [0, 2]] - windows[:, 0, 0, [0, 2]]
    np.testing.assert_allclose(np.degrees(np.sqrt((tilt**2).mean())), 0.4 * np.sqrt(4 / 3), rtol=0.1)


def test_the_scale_multiplies_every_error():
    windows = _windows(np.random.default_rng(2))
    # The same draws: each window's factor is max_scale times the same uniform number.
    twice = TokenPerturbation(max_scale=4.0).apply(windows, KNEE, np.random.default_rng(3))
    once = TokenPerturbation(max_scale=2.0).apply(windows, KNEE, np.random.default_rng(3))
    np.testing.assert_allclose(_joint_error_deg(windows, twice), 2 * _joint_error_deg(windows, once), atol=1e-6)
    np.testing.assert_allclose(twice[..., 0, :] - windows[..., 0, :], 2 * (once[..., 0, :] - windows[..., 0, :]),
                               atol=1e-9)  # fmt: skip
