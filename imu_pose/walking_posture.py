"""The mean walking posture of a rig, and that of the built-in rigs that a new rig is held to.

A posture is, per segment, a mean rotation over upright walking frames: the pelvis with its
heading removed, every other segment relative to its parent (``SEGMENT_PARENT``). Two rigs with
natural T-poses give postures that differ only as much as their people walk differently; a rig
whose T-pose puts a segment in no natural posture (the Human3.6M head, pitched 26 degrees back)
stands out by more. ``kneestream rig suggest`` turns such segments onto the reference below.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose import quaternions
from imu_pose.canonical import SegmentOrientations
from imu_pose.presets import heading_rad
from imu_pose.segments import SEGMENT_PARENT, SEGMENTS

UPRIGHT_TILT_DEG = 30.0  # a pelvis tilted less than this from vertical counts as upright

# Mean walking posture of the built-in rigs (h36m, cmu_expmap, cmu_bvh, bandai1: the mean of
# their means, as rotation vectors in degrees) and how far the farthest of them lies from it.
# Measured by ``python scripts/rig_posture.py`` on the training walks (2026-12-18).
REFERENCE_POSTURE_DEG: dict[str, tuple[float, float, float]] = {
    "pelvis": (2.9, 0.0, -1.2),
    "sternum": (3.6, 1.1, 2.0),
    "head": (-3.2, -6.2, 1.9),
    "l_shoulder": (-0.1, -0.5, -0.3),
    "r_shoulder": (-0.2, 1.6, 1.1),
    "l_upper_arm": (17.6, -13.0, -72.8),
    "r_upper_arm": (15.9, 9.4, 72.1),
    "l_forearm": (-0.4, -36.5, 7.5),
    "r_forearm": (0.2, 37.3, -8.5),
    "l_thigh": (-16.6, 1.2, -0.8),
    "r_thigh": (-15.9, 1.2, 2.6),
    "l_shank": (32.2, -0.1, 0.0),
    "r_shank": (32.5, 0.1, -0.0),
}
REFERENCE_SPREAD_DEG: dict[str, float] = {
    "pelvis": 3.8,
    "sternum": 6.6,
    "head": 2.4,
    "l_shoulder": 2.0,
    "r_shoulder": 5.8,
    "l_upper_arm": 15.7,
    "r_upper_arm": 16.5,
    "l_forearm": 20.8,
    "r_forearm": 20.7,
    "l_thigh": 5.6,
    "r_thigh": 8.8,
    "l_shank": 5.2,
    "r_shank": 4.7,
}


def upright_frames(orientations: SegmentOrientations, max_tilt_deg: float = UPRIGHT_TILT_DEG) -> np.ndarray:
    """(F,) True where the pelvis's up axis lies within ``max_tilt_deg`` of vertical."""
    return pelvis_tilt_deg(orientations) < max_tilt_deg


def pelvis_tilt_deg(orientations: SegmentOrientations) -> np.ndarray:
    """(F,) angle between the pelvis's up axis and the world's, degrees."""
    up = orientations.rotation("pelvis").apply([0.0, 1.0, 0.0])
    return np.degrees(np.arccos(np.clip(up[:, 1], -1.0, 1.0)))


def heading_free_pelvis(orientations: SegmentOrientations) -> Rotation:
    """(F,) pelvis orientation with its heading about the vertical removed."""
    pelvis = orientations.quats[:, orientations.segments.index("pelvis")]
    return Rotation.from_quat(quaternions.multiply(quaternions.about_y(-heading_rad(pelvis)), pelvis))


def posture_samples(orientations: SegmentOrientations, frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per segment, the (N, 4) quaternions whose mean is the posture, over the selected frames."""
    samples = {"pelvis": heading_free_pelvis(orientations)[frames].as_quat()}
    for child in SEGMENTS:
        parent = SEGMENT_PARENT.get(child)
        if parent is None or child not in orientations.segments or parent not in orientations.segments:
            continue
        relative = orientations.rotation(parent)[frames].inv() * orientations.rotation(child)[frames]
        samples[child] = relative.as_quat()
    return samples


def mean_posture(samples: list[dict[str, np.ndarray]]) -> dict[str, Rotation]:
    """Per segment, the mean rotation over every recording's samples pooled together."""
    pooled: dict[str, list[np.ndarray]] = {}
    for recording in samples:
        for segment, quats in recording.items():
            pooled.setdefault(segment, []).append(quats)
    return {s: Rotation.from_quat(np.concatenate(q)).mean() for s, q in pooled.items() if sum(map(len, q))}


def reference_posture() -> dict[str, Rotation]:
    """The built-in rigs' mean walking posture, per segment."""
    return {s: Rotation.from_rotvec(v, degrees=True) for s, v in REFERENCE_POSTURE_DEG.items()}
