"""Resampling a motion to another frame rate: rotations by slerp, translations linearly."""

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from imu_pose.motion import Motion


def resample(motion: Motion, rate_hz: float) -> Motion:
    """``motion`` at ``rate_hz``, over the same time span (its first frame kept at t = 0).

    The raw exp-map rows are dropped: they only mean something at the recorded rate.
    """
    if not np.isfinite(rate_hz) or rate_hz <= 0:
        raise ValueError(f"rate must be positive, got {rate_hz}")
    if np.isclose(rate_hz, motion.rate_hz):
        return motion
    times_s = np.arange(motion.n_frames) / motion.rate_hz
    n_new = int(np.floor(times_s[-1] * rate_hz + 1e-9)) + 1
    new_times_s = np.arange(n_new) / rate_hz
    n_joints = motion.skeleton.n_joints
    quats = np.empty((n_new, n_joints, 4))
    translations = np.empty((n_new, n_joints, 3))
    source_translations = np.broadcast_to(motion.translations_m, (motion.n_frames, n_joints, 3))
    for joint in range(n_joints):
        if motion.n_frames == 1:
            quats[:, joint] = motion.local_quats[0, joint]
        else:
            slerp = Slerp(times_s, Rotation.from_quat(motion.local_quats[:, joint]))
            quats[:, joint] = slerp(new_times_s).as_quat()
        for axis in range(3):
            translations[:, joint, axis] = np.interp(new_times_s, times_s, source_translations[:, joint, axis])
    return replace(motion, rate_hz=float(rate_hz), local_quats=quats, translations_m=translations, raw_expmap=None)
