"""Small helpers the tests share."""

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.motion import Motion


def turned_about_vertical(motion: Motion, angle_rad: float) -> Motion:
    """The same motion with the whole body turned about the world's vertical (y) axis."""
    turn = Rotation.from_rotvec([0.0, angle_rad, 0.0])
    quats = motion.local_quats.copy()
    quats[:, 0] = (turn * Rotation.from_quat(quats[:, 0])).as_quat()
    translations = np.array(motion.translations_m)
    translations[:, 0] = turn.apply(translations[:, 0])
    return replace(motion, local_quats=quats, translations_m=translations)
