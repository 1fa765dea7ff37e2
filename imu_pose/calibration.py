"""Sensor-to-segment calibration from the calibration protocol (``imu_pose.calibration_protocol``).

During the still T-pose every segment's frame is the world's turned to the wearer's facing
direction, so each sensor's mean orientation then gives its mounting, once the facing is known.
A still pose cannot tell the facing with sensors mounted in any orientation (every facing fits
it), so it is found from the protocol's moves that follow (arms down, left knee up and down): for
a pair of segments, ``G = S_p(T) S_p(t)⁻¹ S_c(t) S_c(T)⁻¹`` (S a sensor's orientation, T the still
pose) is the joint's rotation since the T-pose expressed in the earth frame of the pose, whatever
the mountings. Hips and knees rotate about the body's left-right axis (flexion), shoulders,
lowering the arms, about its forward axis; the principal horizontal axis of these rotation
vectors is the left-right axis, and its sign is the one for which the left knee flexes (rather
than hyperextends) and the left arm hangs down (rather than up).

Orientations from the filter are sensor-to-earth, ENU, [w, x, y, z].
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from imu_pose import quaternions
from imu_pose.canonical import SegmentOrientations
from imu_pose.synthetic import CANONICAL_TO_ENU

# (parent, child, axis the joint mostly turns about at the T-pose: "lateral" or "forward")
FACING_PAIRS: tuple[tuple[str, str, str], ...] = (
    ("pelvis", "l_thigh", "lateral"), ("pelvis", "r_thigh", "lateral"), ("l_thigh", "l_shank", "lateral"),
    ("sternum", "l_upper_arm", "forward"), ("sternum", "r_upper_arm", "forward"),
)  # fmt: skip
# Walking (``stand-walk``): the hips and the left knee flex about the left-right axis; the arms'
# swing is too small and too free to add to them.
WALK_FACING_PAIRS = FACING_PAIRS[:3]


class CalibrationError(ValueError):
    """Calibration refused; the message says why (one line)."""


@dataclass(frozen=True)
class CalibrationSettings:
    min_still_s: float = 2.0
    max_gyro_rms_rad_s: float = 0.05  # a still sensor; walking turns legs at several rad/s
    max_acc_std_m_s2: float = 0.3
    min_joint_rotation_rad: float = 0.2  # rms joint rotation since the pose needed to find the facing
    min_axis_ratio: float = 2.0  # principal to secondary horizontal axis, energy


@dataclass(frozen=True)
class Calibration:
    """Each sensor's mounting (sensor frame -> segment frame) and the wearer's facing."""

    mounting: dict[str, Rotation]
    facing_rad: float  # heading of the body's forward (+Z) axis, ENU, counter-clockwise from north

    @property
    def canonical_to_enu(self) -> Rotation:
        """The canonical frame of this wearer (facing +Z) in ENU."""
        return Rotation.from_rotvec([0.0, 0.0, self.facing_rad]) * _FACING_NORTH

    def segment_orientations(self, sensor_wxyz: dict[str, np.ndarray], rate_hz: float) -> SegmentOrientations:
        """Segment orientations (canonical frame) from filter outputs sampled together: per frame
        and sensor ``C⁻¹ · S · M⁻¹`` (C the canonical frame in ENU, S the sensor, M its mounting)."""
        columns = [i for i, s in enumerate(self.mounting) if s in sensor_wxyz]  # the sensors given, in order
        segments = tuple(s for s in self.mounting if s in sensor_wxyz)
        wxyz = np.stack([sensor_wxyz[s] for s in segments], axis=1)  # (F, S, 4)
        to_canonical, mounts_inverse = self._turns
        sensors = wxyz[..., [1, 2, 3, 0]]  # scipy's order
        quats = quaternions.multiply(quaternions.multiply(to_canonical, sensors), mounts_inverse[columns])
        return SegmentOrientations(rate_hz, segments, quats)

    def turns(self, segments: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The factors of :meth:`segment_orientations`: (4,) C⁻¹ and (S, 4) each of ``segments``'
        M⁻¹, [x, y, z, w] quaternions."""
        to_canonical, mounts_inverse = self._turns
        order = list(self.mounting)
        return to_canonical, mounts_inverse[[order.index(s) for s in segments]]

    def as_dict(self) -> dict:
        """JSON-ready: mountings as [x, y, z, w] quaternions, and the facing."""
        return {"mounting": {s: r.as_quat().tolist() for s, r in self.mounting.items()}, "facing_rad": self.facing_rad}

    @classmethod
    def from_dict(cls, data: dict) -> "Calibration":
        """The inverse of :meth:`as_dict`; ValueError on anything else."""
        try:
            mounting = {
                str(s): Rotation.from_quat(np.asarray(q, dtype=np.float64)) for s, q in data["mounting"].items()
            }
            facing_rad = float(data["facing_rad"])
        except (KeyError, TypeError, AttributeError, ValueError) as error:
            raise ValueError(f"not a calibration: {error}") from None
        if not np.isfinite(facing_rad) or any(r.single is False for r in mounting.values()):
            raise ValueError("not a calibration: a mounting is not one rotation, or the facing is not finite")
        return cls(mounting, facing_rad)

    @cached_property
    def _turns(self) -> tuple[np.ndarray, np.ndarray]:
        """(4,) ENU -> canonical, and (S, 4) each mounting's inverse, in ``mounting`` order."""
        mounts = Rotation.concatenate(list(self.mounting.values()))
        return self.canonical_to_enu.inv().as_quat(), mounts.inv().as_quat()


# CANONICAL_TO_ENU puts canonical -Z on north; a wearer facing north has +Z there.
_FACING_NORTH = Rotation.from_rotvec([0.0, 0.0, np.pi]) * CANONICAL_TO_ENU


def _rotation(wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(wxyz)[..., [1, 2, 3, 0]])


def check_still(gyr_rad_s: dict[str, np.ndarray], acc_m_s2: dict[str, np.ndarray], rate_hz: float,
                settings: CalibrationSettings) -> None:  # fmt: skip
    """Raise :class:`CalibrationError` naming the first sensor that moved or the pose too short."""
    for segment, gyr in gyr_rad_s.items():
        if len(gyr) < settings.min_still_s * rate_hz:
            raise CalibrationError(f"still pose too short: {len(gyr) / rate_hz:.1f} s < {settings.min_still_s} s")
        gyro_rms = float(np.sqrt(np.mean(np.sum(gyr**2, axis=1))))
        if gyro_rms > settings.max_gyro_rms_rad_s:
            raise CalibrationError(f"{segment} moved during calibration (gyro rms {gyro_rms:.2f} rad/s)")
        acc_std = float(np.linalg.norm(acc_m_s2[segment].std(axis=0)))
        if acc_std > settings.max_acc_std_m_s2:
            raise CalibrationError(f"{segment} moved during calibration (accelerometer std {acc_std:.2f} m/s^2)")


def calibrate(
    still_wxyz: dict[str, np.ndarray],
    motion_wxyz: dict[str, np.ndarray],
    settings: CalibrationSettings | None = None,
    *,
    pairs: tuple[tuple[str, str, str], ...] = FACING_PAIRS,
    rest_pose: dict[str, Rotation] | None = None,
) -> Calibration:
    """Mountings from the filter orientations of the still pose, facing from the poses after it.

    ``motion_wxyz`` holds the orientations that followed the still pose, for the same sensors;
    ``pairs`` the joints that tell the facing; ``rest_pose`` each segment's orientation in the still
    pose relative to the T-pose (default: the T-pose itself; the N-pose turns the arms down).
    """
    settings = settings or CalibrationSettings()
    rest = rest_pose or {}
    at_rest = {s: _rotation(q).mean() for s, q in still_wxyz.items()}  # sensor -> ENU in the pose
    lateral_energy = np.zeros((2, 2))
    for parent, child, axis in pairs:
        if parent not in motion_wxyz or child not in motion_wxyz:
            continue
        since_pose = (
            at_rest[parent]
            * _rotation(motion_wxyz[parent]).inv()
            * _rotation(motion_wxyz[child])
            * at_rest[child].inv()
        )
        horizontal = since_pose.as_rotvec()[:, :2]  # (east, north)
        if axis == "forward":  # turn the forward axis onto the left-right one
            horizontal = np.column_stack([horizontal[:, 1], -horizontal[:, 0]])
        lateral_energy += horizontal.T @ horizontal
    eigenvalues, eigenvectors = np.linalg.eigh(lateral_energy / max(len(next(iter(motion_wxyz.values()))), 1))
    if np.sqrt(eigenvalues[1]) < settings.min_joint_rotation_rad:
        raise CalibrationError("too little joint movement after the still pose to find the facing")
    if eigenvalues[1] < settings.min_axis_ratio * max(eigenvalues[0], 1e-12):
        raise CalibrationError("the joint movement after the still pose has no dominant axis; facing undetermined")
    lateral = eigenvectors[:, 1]  # (east, north) of the body's left-right axis, sign open
    candidates = []
    for sign in (1.0, -1.0):
        left = sign * lateral  # the body's +X (left) in ENU; forward is left turned clockwise
        forward = np.array([left[1], -left[0]])
        facing = float(np.arctan2(-forward[0], forward[1]))  # counter-clockwise from north
        to_enu = Rotation.from_rotvec([0.0, 0.0, facing]) * _FACING_NORTH
        # in the still pose, segment = C · rest, so that the mounting is (C · rest)⁻¹ · sensor
        mounting = {s: (to_enu * rest[s]).inv() * r if s in rest else to_enu.inv() * r for s, r in at_rest.items()}
        candidate = Calibration(mounting, facing)
        candidates.append((_plausibility(candidate, motion_wxyz), candidate))
    return max(candidates, key=lambda c: c[0])[1]


def _plausibility(candidate: Calibration, motion_wxyz: dict[str, np.ndarray]) -> float:
    """Higher when the left knee flexes positively and the left arm hangs down."""
    orientations = candidate.segment_orientations(motion_wxyz, 1.0)
    score = 0.0
    if {"l_thigh", "l_shank"} <= set(orientations.segments):
        relative = orientations.rotation("l_thigh").inv() * orientations.rotation("l_shank")
        score += float(np.median(relative.as_euler("XZY")[:, 0]))
    if "l_upper_arm" in orientations.segments:
        score -= float(np.median(orientations.rotation("l_upper_arm").apply([1.0, 0.0, 0.0])[:, 1]))
    return score
