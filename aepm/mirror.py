"""Left-right mirror augmentation: windows of the body reflected about its sagittal plane.

The model estimates the masked right knee; a mirrored window makes the left leg the right one, so
every training window can teach the knee twice, from either leg's motion in its context.

Under the reflection x -> -x, x the body's left-right axis (the canonical frame's, and that of
every Human3.6M joint frame, whose zero pose is symmetric about it), a rotation vector (x, y, z)
becomes (x, -y, -z); so does the root token, [tilt_x, heading rate, tilt_z] for the canonical
presets and the per-frame rotation change for ``paper``. Left and right tokens swap, the right
knee with the left.
"""

import re

import numpy as np

from imu_pose.expmap_skeletons import H36M_SKELETON
from imu_pose.presets import PAPER_H36M_JOINTS, PRESETS

REFLECTED_ROTVEC = np.array([1.0, -1.0, -1.0], dtype=np.float32)


def swap_sides(name: str) -> str:
    """``l_knee`` for ``r_knee`` and the other way round (whole-word prefixes only: not uppe*r_*arm)."""
    return re.sub(r"\b([lr])_", lambda m: {"l": "r_", "r": "l_"}[m.group(1)], name)


def token_names(preset: str) -> tuple[str, ...]:
    if preset == "paper":
        return tuple(H36M_SKELETON.names[j] for j in PAPER_H36M_JOINTS)
    return PRESETS[preset].token_names


def mirror_permutation(preset: str) -> np.ndarray:
    """(T,) index of each token's mirror image among the preset's tokens."""
    names = token_names(preset)
    missing = [n for n in names if swap_sides(n) not in names]
    if missing:
        raise ValueError(f"preset {preset} is not left-right symmetric: no mirror for {', '.join(missing)}")
    return np.array([names.index(swap_sides(n)) for n in names])


def mirror_windows(windows: np.ndarray, preset: str) -> np.ndarray:
    """Raw windows (..., T, 3) of ``preset`` mirrored."""
    return windows[..., mirror_permutation(preset), :] * REFLECTED_ROTVEC.astype(windows.dtype)
