"""Small helpers the tests share."""

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from aepm.windows import MODEL_RATE_HZ
from imu_pose.motion import Motion


def window_fill_s(model) -> float:
    """How long AEPM's window takes to fill with fresh frames after a sensor returns: the model's
    frames at the model rate (25 frames, 0.5 s; the shipped ``full``'s 57 frames, 1.14 s)."""
    return model.config.n_frames / MODEL_RATE_HZ


def turned_about_vertical(motion: Motion, angle_rad: float) -> Motion:
    """The same motion with the whole body turned about the world's vertical (y) axis."""
    turn = Rotation.from_rotvec([0.0, angle_rad, 0.0])
    quats = motion.local_quats.copy()
    quats[:, 0] = (turn * Rotation.from_quat(quats[:, 0])).as_quat()
    translations = np.array(motion.translations_m)
    translations[:, 0] = turn.apply(translations[:, 0])
    return replace(motion, local_quats=quats, translations_m=translations)
