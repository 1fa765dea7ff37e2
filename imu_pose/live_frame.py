"""The streaming hot path compiled (numba): sensor tracks -> segment orientations -> joint tokens.

A live frame is a dozen quaternions, two frame times, a few samples per sensor: numpy's cost there
is its calls (a few µs each, many more after the pause between two messages, when the machine's
caches have gone cold), not its arithmetic. Through ``slerp_tracks``, ``Calibration.
segment_orientations`` and ``joint_tokens`` a frame took about 150 numpy calls and 0.5-1.1 ms; one
compiled pass does the same arithmetic in a few µs.

The numpy functions stay the reference (and the offline path for the rest): ``frame_tokens``
equals ``joint_tokens(Calibration.segment_orientations(slerp_tracks(...)))[-1]`` to rounding
(``tests/test_live_frame.py``), and ``interpolate_tracks`` is ``slerp_tracks``' arithmetic, which
is tested against scipy's ``Slerp``.

Quaternions are scipy's order, [x, y, z, w], except the filter outputs, [w, x, y, z], as VQF gives
them. Shapes: S sensors, N samples kept per sensor, F frame times, T tokens, J joints (T - 1).
"""

import math

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(4,) the Hamilton product ``a * b`` of [x, y, z, w] quaternions (scipy's ``a * b``)."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    out = np.empty(4)  # the terms in the order of quaternions.multiply's product
    out[0] = aw * bx - az * by + ay * bz + ax * bw
    out[1] = az * bx + aw * by - ax * bz + ay * bw
    out[2] = -ay * bx + ax * by + aw * bz + az * bw
    out[3] = -ax * bx - ay * by - az * bz + aw * bw
    return out


@numba.njit(cache=True, inline="always")
def _inverse(q: np.ndarray) -> np.ndarray:
    return np.array([-q[0], -q[1], -q[2], q[3]])


@numba.njit(cache=True)
def _as_rotvec(q: np.ndarray, out: np.ndarray) -> None:
    """``out`` (3,): the rotation vector of ``q``, angle in [0, π] (``quaternions.as_rotvec``)."""
    sign = math.copysign(1.0, q[3])
    x, y, z = q[0] * sign, q[1] * sign, q[2] * sign
    norm = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(norm, abs(q[3])) / norm if norm > 1e-12 else 2.0
    out[0], out[1], out[2] = x * scale, y * scale, z * scale


@numba.njit(cache=True)
def _from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """(4,) the unit quaternion of a (3,) rotation vector (``quaternions.from_rotvec``)."""
    angle = math.sqrt(rotvec[0] * rotvec[0] + rotvec[1] * rotvec[1] + rotvec[2] * rotvec[2])
    # sin(angle / 2) / angle = sinc(angle / 2π) / 2, as numpy's sinc computes it
    x = angle / (2.0 * math.pi)
    y = math.pi * (x if x != 0.0 else 1.0e-20)
    scale = 0.5 * (math.sin(y) / y)
    return np.array([rotvec[0] * scale, rotvec[1] * scale, rotvec[2] * scale, math.cos(angle / 2.0)])


@numba.njit(cache=True)
def _on_grid(times: np.ndarray, wxyz: np.ndarray, last: int, t_s: float, snap_s: float) -> np.ndarray:
    """(4,) [x, y, z, w]: one track (``times`` (N,) sorted, ``wxyz`` (N, 4), ``last`` its newest
    sample's index) slerped to ``t_s``, clipped to its samples; a sample within ``snap_s`` of
    ``t_s``, the first such, gives its own orientation (``front_end.slerp_tracks``)."""
    t = min(max(t_s, times[0]), times[last])
    if snap_s > 0.0:
        first = np.searchsorted(times[: last + 1], t_s - snap_s)  # the first sample at or after t - snap
        if first <= last and times[first] <= t_s + snap_s:
            t = times[first]
    # Slerp's interval [t_i, t_i+1) within the samples; a track of one sample holds it
    index = min(max(np.searchsorted(times[: last + 1], t) - 1, 0), max(last - 1, 0))
    after = min(index + 1, last)
    t0, t1 = times[index], times[after]
    alpha = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    q0 = np.array([wxyz[index, 1], wxyz[index, 2], wxyz[index, 3], wxyz[index, 0]])
    q1 = np.array([wxyz[after, 1], wxyz[after, 2], wxyz[after, 3], wxyz[after, 0]])
    step = np.empty(3)
    _as_rotvec(_multiply(_inverse(q0), q1), step)
    return _multiply(q0, _from_rotvec(step * alpha))


@numba.njit(cache=True)
def interpolate_tracks(times: np.ndarray, wxyz: np.ndarray, last: np.ndarray, grid_s: np.ndarray,
                       snap_s: float) -> np.ndarray:  # fmt: skip
    """(F, S, 4) [w, x, y, z]: each of the S tracks (``times`` (S, N), ``wxyz`` (S, N, 4), ``last``
    (S,) the index of each one's newest sample) slerped onto ``grid_s`` (F,)."""
    out = np.empty((len(grid_s), len(last), 4))
    for s in range(len(last)):
        for f in range(len(grid_s)):
            q = _on_grid(times[s], wxyz[s], last[s], grid_s[f], snap_s)
            out[f, s, 0], out[f, s, 1], out[f, s, 2], out[f, s, 3] = q[3], q[0], q[1], q[2]
    return out


@numba.njit(cache=True)
def unwrapped(before: float, now: float) -> float:
    """``np.unwrap([before, now])[1]``: ``now`` moved by whole turns to within π of ``before``."""
    step = now - before
    wrapped = np.mod(step + math.pi, 2.0 * math.pi) - math.pi
    if wrapped == -math.pi and step > 0.0:
        wrapped = math.pi
    return now + (wrapped - step) if abs(step) >= math.pi else now + 0.0


@numba.njit(cache=True)
def frame_tokens(
    times: np.ndarray,
    wxyz: np.ndarray,
    last: np.ndarray,
    grid_s: np.ndarray,
    snap_s: float,
    to_canonical: np.ndarray,
    mounts_inverse: np.ndarray,
    children: np.ndarray,
    parents: np.ndarray,
    pelvis: int,
    rate_hz: float,
) -> tuple[np.ndarray, np.ndarray]:
    """A live frame: the tokens (T, 3) at ``grid_s[1]`` and the segment orientations (2, S + 1, 4)
    [x, y, z, w] at ``grid_s`` (the frame before, for the rates, and the frame).

    Per sensor ``C⁻¹ · S · M⁻¹`` (``to_canonical`` (4,) = C⁻¹, ``mounts_inverse`` (S, 4)); column S
    is the identity (the masked shank's, any value). Token 0 is the root (``presets.root_token``),
    token 1 + j the rotation vector of segment ``children[j]`` relative to ``parents[j]``
    (column indices, S for the shank).
    """
    n_sensors = len(last)
    quats = np.zeros((2, n_sensors + 1, 4))
    quats[:, n_sensors, 3] = 1.0
    for f in range(2):
        for s in range(n_sensors):
            q = _on_grid(times[s], wxyz[s], last[s], grid_s[f], snap_s)
            quats[f, s] = _multiply(_multiply(to_canonical, q), mounts_inverse[s])
    tokens = np.empty((len(children) + 1, 3))
    # root: the pelvis without its heading (the twist about +Y), and the heading's backward rate
    before = 2.0 * math.atan2(quats[0, pelvis, 1], quats[0, pelvis, 3])
    now = 2.0 * math.atan2(quats[1, pelvis, 1], quats[1, pelvis, 3])
    now = unwrapped(before, now)
    half = -now / 2.0
    tilt = np.empty(3)
    _as_rotvec(_multiply(np.array([0.0, math.sin(half), 0.0, math.cos(half)]), quats[1, pelvis]), tilt)
    tokens[0, 0], tokens[0, 1], tokens[0, 2] = tilt[0], (now - before) * rate_hz, tilt[2]
    for j in range(len(children)):
        _as_rotvec(_multiply(_inverse(quats[1, parents[j]]), quats[1, children[j]]), tokens[j + 1])
    return tokens, quats


def compile_kernels() -> None:
    """Compile the kernels (or load them from numba's cache, a fraction of a second) now: a
    first call compiles for seconds, which must not fall on a live stream's first frame."""
    times, wxyz, last = np.zeros((1, 2)), np.tile([1.0, 0.0, 0.0, 0.0], (1, 2, 1)), np.ones(1, dtype=np.int64)
    identity, grid_s = np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 0.02])
    interpolate_tracks(times, wxyz, last, grid_s, 0.0)
    frame_tokens(times, wxyz, last, grid_s, 0.001, identity, identity[None], np.zeros(1, dtype=np.int64),
                 np.zeros(1, dtype=np.int64), 0, 50.0)  # fmt: skip
