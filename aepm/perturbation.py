"""Input perturbations that make mocap windows look like the IMU front end's joint angles.

Measured through the front end (``scripts/front_end_error.py``, ``mems`` noise, Human3.6M S1/S6
and CMU walking): a joint token's error is a rotation of about 1.2-1.9 deg per axis (rms) that is
nearly constant over a 0.5 s window (0.2 deg rms within it): filter tilt and heading errors and
accelerometer offsets change over seconds, not frames. The root's tilt is off by about 0.4 deg
and its heading rate by 0.025 rad/s. A window is perturbed accordingly, with the whole error
scaled by a factor drawn from [0, ``max_scale``] per window, so that training covers clean
angles and sensors worse than the profile's. The masked knee is never perturbed: it is the truth.
"""

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class TokenPerturbation:
    joint_offset_deg: float = 1.5  # per axis, constant over the window
    joint_noise_deg: float = 0.2  # per axis, per frame
    root_tilt_deg: float = 0.4  # per tilt channel, constant over the window
    heading_rate_noise_rad_s: float = 0.025  # per frame
    max_scale: float = 2.0

    def apply(self, windows: np.ndarray, knee_index: int, rng: np.random.Generator) -> np.ndarray:
        """A perturbed copy of raw windows (B, F, T, 3): token 0 the root [tilt_x, heading rate,
        tilt_z], the others joint rotation vectors, ``knee_index`` left as it is."""
        b, f, t, _ = windows.shape
        scale = rng.uniform(0.0, self.max_scale, (b, 1, 1, 1))
        joints = [j for j in range(1, t) if j != knee_index]
        offset = rng.normal(0.0, np.radians(self.joint_offset_deg), (b, 1, len(joints), 3))
        noise = rng.normal(0.0, np.radians(self.joint_noise_deg), (b, f, len(joints), 3))
        error = (scale * (offset + noise)).reshape(-1, 3)  # (B·F·J, 3)
        out = windows.copy()
        rotations = Rotation.from_rotvec(windows[:, :, joints].reshape(-1, 3).astype(np.float64))
        out[:, :, joints] = (rotations * Rotation.from_rotvec(error)).as_rotvec().reshape(b, f, len(joints), 3)
        tilt = rng.normal(0.0, np.radians(self.root_tilt_deg), (b, 1, 2))
        out[:, :, 0, [0, 2]] += (scale[..., 0] * tilt).astype(windows.dtype)
        out[:, :, 0, 1] += (scale[..., 0, 0] * rng.normal(0.0, self.heading_rate_noise_rad_s, (b, f))).astype(
            windows.dtype
        )
        return out
