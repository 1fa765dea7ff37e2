"""Readers for the exp-map text formats: Human3.6M (33 rows) and CMU (39 rows) per frame.

Each line is one frame of comma-separated values, three per row. Row 0 is the root translation;
the other rows are exp-map (rotation vector) joint rotations. The files store them in the
row-vector convention of the motion-prediction code that published them, ``p' = p @ R(r)``, so in
our column-vector convention a joint's local rotation is ``R(-r)``.

Human3.6M stores the root translation and rotation as per-frame changes in the body frame; they
are integrated here exactly as that code reverts them (start at identity and the origin):
``G0[t] = G0[t-1] * R(-d_rot[t])`` and ``p0[t] = p0[t-1] + G0[t-1] @ d_pos[t]``.
CMU exp-map stores the root absolutely.
"""

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose.errors import MotionFileError
from imu_pose.expmap_skeletons import CMU_EXPMAP_SKELETON, CMU_UNIT_M, H36M_SKELETON
from imu_pose.motion import Motion
from imu_pose.textfile import numbered_lines, read_text

H36M_RATE_HZ = 50.0
CMU_EXPMAP_RATE_HZ = 120.0


def _read_rows(path: Path, n_rows: int) -> np.ndarray:
    """(F, n_rows, 3) values of a comma-separated exp-map file, checked line by line."""
    n_values = 3 * n_rows
    numbered = [(number, line) for number, line in numbered_lines(read_text(path)) if line.strip()]
    lines = [line for _, line in numbered]
    if not lines:
        raise MotionFileError(path, "no frames (empty file)")
    try:  # fast path for a well-formed file; any doubt falls through to the line-by-line check
        values = np.array(",".join(lines).split(","), dtype=float)
        if values.size == len(lines) * n_values and np.all(np.isfinite(values)):
            return values.reshape(-1, n_rows, 3)
    except ValueError:
        pass
    for number, line in numbered:
        fields = line.split(",")
        if len(fields) != n_values:
            raise MotionFileError(path, f"expected {n_values} comma-separated values, found {len(fields)}", number)
        bad = next((f for f in fields if not _is_float(f)), None)
        if bad is not None:
            raise MotionFileError(path, f"not a number: {bad.strip()[:40]!r}", number)
        if not all(np.isfinite(float(f)) for f in fields):
            raise MotionFileError(path, "value is NaN or infinite", number)
    raise MotionFileError(path, "values could not be parsed as numbers")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _cumulative_product(steps: np.ndarray) -> np.ndarray:
    """(F, 4) running products ``q[t] = q[t-1] * steps[t]`` of scalar-last quaternions."""
    out = np.empty_like(steps)
    x, y, z, w = 0.0, 0.0, 0.0, 1.0
    for frame, (bx, by, bz, bw) in enumerate(steps.tolist()):
        x, y, z, w = (
            w * bx + x * bw + y * bz - z * by,
            w * by - x * bz + y * bw + z * bx,
            w * bz + x * by - y * bx + z * bw,
            w * bw - x * bx - y * by - z * bz,
        )
        norm = (x * x + y * y + z * z + w * w) ** 0.5
        x, y, z, w = x / norm, y / norm, z / norm, w / norm
        out[frame] = (x, y, z, w)
    return out


def read_h36m(path: str | Path) -> Motion:
    """A Human3.6M exp-map file (``.txt``, ``.txt.gz`` or ``.txt.xz``) at 50 Hz."""
    path = Path(path)
    raw = _read_rows(path, 1 + H36M_SKELETON.n_joints)  # (F, 33, 3)
    n_frames = raw.shape[0]
    locals_rotvec = -raw[:, 1:]  # (F, 32, 3): column-vector convention
    root_quat = _cumulative_product(Rotation.from_rotvec(locals_rotvec[:, 0]).as_quat())
    # Each step is taken in the body frame of the frame before it (identity before the first).
    before = Rotation.from_quat(np.vstack([[0.0, 0.0, 0.0, 1.0], root_quat[:-1]]))
    root_pos_m = np.cumsum(before.apply(raw[:, 0] * 1e-3), axis=0)
    quats = Rotation.from_rotvec(locals_rotvec.reshape(-1, 3)).as_quat().reshape(n_frames, -1, 4)
    quats[:, 0] = root_quat
    translations = np.broadcast_to(H36M_SKELETON.offsets_m, (n_frames, H36M_SKELETON.n_joints, 3)).copy()
    translations[:, 0] = root_pos_m
    return Motion(
        source=str(path),
        format="h36m",
        rate_hz=H36M_RATE_HZ,
        skeleton=H36M_SKELETON,
        local_quats=quats,
        translations_m=translations,
        raw_expmap=raw,
    )


def read_cmu_expmap(path: str | Path) -> Motion:
    """A CMU exp-map file (``.txt``, ``.txt.gz`` or ``.txt.xz``) at 120 Hz."""
    path = Path(path)
    raw = _read_rows(path, 1 + CMU_EXPMAP_SKELETON.n_joints)  # (F, 39, 3)
    n_frames = raw.shape[0]
    quats = Rotation.from_rotvec(-raw[:, 1:].reshape(-1, 3)).as_quat().reshape(n_frames, -1, 4)
    translations = np.broadcast_to(CMU_EXPMAP_SKELETON.offsets_m, (n_frames, CMU_EXPMAP_SKELETON.n_joints, 3)).copy()
    translations[:, 0] = raw[:, 0] * CMU_UNIT_M
    return Motion(
        source=str(path),
        format="cmu-expmap",
        rate_hz=CMU_EXPMAP_RATE_HZ,
        skeleton=CMU_EXPMAP_SKELETON,
        local_quats=quats,
        translations_m=translations,
        raw_expmap=raw,
    )
