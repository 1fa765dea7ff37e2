"""Synthetic IMU streams from mocap: the sensor suit a recording would have produced.

For each instrumented segment a sensor is mounted at a rotation and a lever arm on it (seeded,
plausible ranges). The stream starts with the calibration protocol (``imu_pose.calibration_protocol``;
or ``stand-walk``'s still N-pose, ``imu_pose.stand_walk_protocol``, before a walk) facing the
recording's initial heading, a smooth move into the first frame (``transition_s``),
then the motion, all low-passed at 12 Hz (``low_pass``). At the IMU rate, saturating at
±2000 deg/s and ±16 g per axis as the device would (mocap glitches still reach that now and then):

- gyroscope: body-frame angular velocity from the orientation increments of a smooth (C2) rotation
  spline, ``ω[k] = log(R[k-1]⁻¹ R[k]) · rate`` (so integrating it reproduces the orientation);
- accelerometer: specific force ``Rᵀ (a − g)``, with ``a`` the second derivative of a cubic spline
  through the sensor's positions (joint position plus the lever arm), ``g = (0, −9.81, 0)``;
- magnetometer: a homogeneous earth field (49 uT, 65 deg inclination, north along −Z) in the
  sensor frame, optionally disturbed by an extra field over a time span.

The world is the canonical one (+Y up); an orientation filter reports ENU, which is this world
turned so that +X is east, −Z north and +Y up (``CANONICAL_TO_ENU``).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

from imu_pose.calibration_protocol import protocol_orientations
from imu_pose.canonical import SegmentOrientations, segment_orientations
from imu_pose.noise import G_M_S2, NoiseProfile
from imu_pose.recording import Recording
from imu_pose.segments import TPOSE_BONE_DIRECTION
from imu_pose.stand_walk_protocol import still_orientations

GRAVITY_M_S2 = np.array([0.0, -G_M_S2, 0.0])
BODY_BANDWIDTH_HZ = 12.0  # what a body-worn IMU senses of the motion (see ``low_pass``)
# Full-scale ranges of the simulated device (BMI270 class), per axis: readings saturate there.
GYRO_RANGE_RAD_S = float(np.radians(2000.0))
ACC_RANGE_M_S2 = 16 * G_M_S2
FIELD_UT = 49.0
INCLINATION_DEG = 65.0
# canonical (X, Y, Z) -> ENU: X is east, Y up, Z south
CANONICAL_TO_ENU = Rotation.from_matrix([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def earth_field_ut() -> np.ndarray:
    inclination = np.radians(INCLINATION_DEG)
    north = np.array([0.0, 0.0, -1.0])
    return FIELD_UT * (np.cos(inclination) * north - np.sin(inclination) * np.array([0.0, 1.0, 0.0]))


@dataclass(frozen=True)
class Mount:
    """Where a sensor sits: its frame relative to the segment's, and its position on the segment
    (metres, segment T-pose frame, from the segment's proximal joint)."""

    rotation: Rotation
    position_m: np.ndarray


@dataclass(frozen=True)
class MagneticDisturbance:
    start_s: float
    duration_s: float
    field_ut: tuple[float, float, float]
    segments: tuple[str, ...]


@dataclass(frozen=True)
class SensorStream:
    t_s: np.ndarray  # (N,) sensor timestamps (jittered; dropped samples removed)
    gyr_rad_s: np.ndarray  # (N, 3)
    acc_m_s2: np.ndarray  # (N, 3)
    mag_ut: np.ndarray  # (N, 3)


@dataclass(frozen=True)
class SyntheticSuit:
    rate_hz: float
    motion_start_s: float  # when the recording's first frame is reached
    streams: dict[str, SensorStream]
    mounts: dict[str, Mount]
    truth: SegmentOrientations  # segment orientations at the IMU rate, over the whole stream
    sample_times_s: np.ndarray = field(repr=False)  # (N,) true sample times before drops


def random_mounts(segments: tuple[str, ...], seed: int) -> dict[str, Mount]:
    """Any orientation; 5-20 cm down the bone, 3-6 cm off its axis (on the skin)."""
    rng = np.random.default_rng(seed)
    mounts = {}
    for segment in segments:
        bone = np.array(TPOSE_BONE_DIRECTION[segment], dtype=float)
        side = np.cross(bone, rng.normal(size=3))
        side /= np.linalg.norm(side)
        position = bone * rng.uniform(0.05, 0.20) + side * rng.uniform(0.03, 0.06)
        mounts[segment] = Mount(Rotation.random(random_state=rng), position)
    return mounts


def _with_calibration(
    quats: np.ndarray,
    positions: np.ndarray,
    segments: tuple[str, ...],
    rate_hz: float,
    transition_s: float,
    protocol: str,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Prepend the calibration protocol (facing the first frame's heading) and an eased slerp from
    its last pose into the first frame.

    ``quats`` (F, S, 4) segment orientations and ``positions`` (F, S, 3) joint positions at the mocap
    rate; returns the extended arrays and the index of the first recorded frame. Joint positions
    are held at the first frame's until then: the protocol's sensor accelerations are those of
    segments turning about their proximal joints, the still pose's exactly gravity."""
    pelvis = quats[0, 0]
    poses = {"tpose-moves": protocol_orientations, "stand-walk": still_orientations}[protocol]
    protocol = poses(segments, float(2.0 * np.arctan2(pelvis[1], pelvis[3])), rate_hz)
    n_move = round(transition_s * rate_hz)
    eased = 0.5 - 0.5 * np.cos(np.pi * np.arange(n_move) / n_move)
    moves = []
    for s in range(quats.shape[1]):
        slerp = Slerp([0.0, 1.0], Rotation.from_quat([protocol[-1, s], quats[0, s]]))
        moves.append(slerp(eased).as_quat())
    extended = np.concatenate([protocol, np.stack(moves, axis=1), quats])
    n_before = len(protocol) + n_move
    held = np.broadcast_to(positions[0], (n_before, *positions.shape[1:]))
    return extended, np.concatenate([held, positions]), n_before


def low_pass(quats: np.ndarray, positions: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-phase Butterworth low-pass (``BODY_BANDWIDTH_HZ``, at most 0.4 of the rate) of segment
    orientations (F, S, 4) and joint positions (F, S, 3): optical mocap jitters by millimetres and
    flips a joint now and then, which differentiation turns into tens of g and thousands of deg/s
    that a body-worn IMU on soft tissue never sees; and the recording's first frame, reached from
    the protocol's last pose, starts with a velocity that would otherwise appear in one frame."""
    cutoff_hz = min(BODY_BANDWIDTH_HZ, 0.4 * rate_hz)
    b, a = butter(2, cutoff_hz / (rate_hz / 2))
    signs = np.sign(np.sum(quats[1:] * quats[:-1], axis=-1))  # q and -q: keep each track continuous
    continuous = (
        quats
        * np.concatenate([np.ones((1, quats.shape[1])), np.cumprod(np.where(signs < 0, -1.0, 1.0), axis=0)])[..., None]
    )
    smooth = filtfilt(b, a, continuous, axis=0)
    smooth /= np.linalg.norm(smooth, axis=-1, keepdims=True)
    return smooth, filtfilt(b, a, positions, axis=0)


def synthesize(
    recording: Recording,
    segments: tuple[str, ...],
    *,
    imu_rate_hz: float = 100.0,
    noise: NoiseProfile,
    seed: int = 0,
    transition_s: float = 1.0,
    disturbances: tuple[MagneticDisturbance, ...] = (),
    protocol: str = "tpose-moves",
) -> SyntheticSuit:
    """The suit, its streams beginning with ``protocol`` (``tpose-moves`` or ``stand-walk``)."""
    motion, rig = recording.motion, recording.rig
    orientations = segment_orientations(motion, rig)
    missing = [s for s in segments if s not in orientations.segments]
    if missing:
        raise KeyError(f"the recording has no {', '.join(missing)} to put a sensor on")
    index = [orientations.segments.index(s) for s in segments]
    pose = motion.global_pose()
    joints = [motion.skeleton.index(rig.segments[s].joint) for s in segments]
    positions = rig.world_to_canonical.apply(pose.positions_m[:, joints].reshape(-1, 3)).reshape(-1, len(segments), 3)
    quats, positions, first_frame = _with_calibration(
        orientations.quats[:, index], positions, tuple(segments), motion.rate_hz, transition_s, protocol
    )
    quats, positions = low_pass(quats, positions, motion.rate_hz)
    mocap_t = np.arange(len(quats)) / motion.rate_hz
    n_samples = int(np.floor(mocap_t[-1] * imu_rate_hz)) + 1
    t = np.arange(n_samples) / imu_rate_hz
    mounts = random_mounts(segments, seed)
    rng = np.random.default_rng(seed + 1)
    streams, truth = {}, np.empty((n_samples, len(segments), 4))
    for s, segment in enumerate(segments):
        segment_rotation = Rotation.from_quat(quats[:, s])
        truth[:, s] = RotationSpline(mocap_t, segment_rotation)(t).as_quat()
        sensor_rotation = segment_rotation * mounts[segment].rotation  # sensor -> world
        spline = RotationSpline(mocap_t, sensor_rotation)
        at_samples = spline(t)
        steps = (at_samples[:-1].inv() * at_samples[1:]).as_rotvec() * imu_rate_hz
        gyr = np.vstack([steps[:1], steps])  # ω[k] turns sample k-1 into sample k
        sensor_positions = positions[:, s] + segment_rotation.apply(mounts[segment].position_m)
        acceleration = CubicSpline(mocap_t, sensor_positions, axis=0)(t, 2)
        acc = at_samples.inv().apply(acceleration - GRAVITY_M_S2)
        world_field = np.tile(earth_field_ut(), (n_samples, 1))
        for disturbance in disturbances:
            if segment in disturbance.segments:
                active = (t >= disturbance.start_s) & (t < disturbance.start_s + disturbance.duration_s)
                world_field[active] += disturbance.field_ut
        mag = at_samples.inv().apply(world_field)
        gyr, acc, mag = noise.corrupt(gyr, acc, mag, imu_rate_hz, rng)
        gyr, acc = np.clip(gyr, -GYRO_RANGE_RAD_S, GYRO_RANGE_RAD_S), np.clip(acc, -ACC_RANGE_M_S2, ACC_RANGE_M_S2)
        stamps = t + rng.normal(0.0, noise.time_jitter_s, n_samples) if noise.time_jitter_s else t.copy()
        kept = rng.random(n_samples) >= noise.drop_probability
        kept[0] = True
        streams[segment] = SensorStream(stamps[kept], gyr[kept], acc[kept], mag[kept])
    return SyntheticSuit(
        rate_hz=imu_rate_hz,
        motion_start_s=first_frame / motion.rate_hz,
        streams=streams,
        mounts=mounts,
        truth=SegmentOrientations(imu_rate_hz, tuple(segments), truth),
        sample_times_s=t,
    )
