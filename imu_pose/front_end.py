"""The whole IMU front end: filter, align, calibrate, segment orientations.

Streams share one clock but may drop samples independently; each sensor's filter output is
slerped onto a common grid for calibration, and onto the model's frame times after it. The
filters settle on the still pose of the calibration protocol before they run on the rest.
:class:`StreamingFrontEnd` takes samples as they arrive (the service); ``run_front_end`` pushes
whole recordings through it (evaluation), so both give the same numbers.
"""

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from imu_pose import live_frame
from imu_pose.calibration import (
    WALK_FACING_PAIRS,
    Calibration,
    CalibrationError,
    CalibrationSettings,
    calibrate,
    check_still,
)
from imu_pose.calibration_protocol import PROTOCOLS
from imu_pose.calibration_protocol import facing_span_s as protocol_facing_span_s
from imu_pose.calibration_protocol import still_span_s as protocol_still_span_s
from imu_pose.canonical import SegmentOrientations
from imu_pose.orientation import OrientationFilter, OrientationSettings
from imu_pose.presets import Preset
from imu_pose.stand_walk import StandWalkFinder, StandWalkSettings, StandWalkSpans
from imu_pose.stand_walk_protocol import rest_pose
from imu_pose.synthetic import SensorStream

# A longer silence than this between a sensor's samples makes its filter restart (its orientation
# is stale) and its segment count as absent until it has samples on both sides of a frame again.
GAP_S = 0.1
# A frame time this close to a sensor's sample (in sample periods) takes that sample's orientation.
# Frames fall on the sample grid, and time stamps jitter around it: without this, a sensor whose
# sample came a few microseconds before the frame holds the frame until its next sample arrives
# (a whole message later, 20 ms with 2 samples a message), for a difference no model can tell
# (10 rad/s for 1 ms is 0.6 deg; the samples' own jitter moves them as far).
FRAME_SNAP_PERIODS = 0.1


@dataclass(frozen=True)
class FrontEndResult:
    calibration: Calibration
    orientations: SegmentOrientations  # at the requested frame times


class _SensorTrack:
    """One sensor's filter and its output so far: settled on the still pose, then sample by sample."""

    def __init__(self, segment: str, rate_hz: float, use_mag: bool, settings: OrientationSettings) -> None:
        self.segment = segment
        self.filter = OrientationFilter(rate_hz, use_mag=use_mag, settings=settings)
        self.use_mag = use_mag
        self.pending: list[tuple[np.ndarray, ...]] = []  # samples until the still pose ends
        self.times: list[np.ndarray] = []
        self.wxyz: list[np.ndarray] = []
        self.resumed_s = -np.inf  # the first sample after the latest gap

    @property
    def settled(self) -> bool:
        return bool(self.times)

    @property
    def last_t_s(self) -> float:
        return float(self.times[-1][-1]) if self.times else -np.inf

    def run(self, t_s: np.ndarray, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None) -> None:
        # A gap may fall inside a batch too (a sensor that buffers across a dropout): the filter,
        # which assumes the nominal sample period, must not integrate across it.
        within = t_s[-1] - t_s[0] <= GAP_S  # so short a batch has no gap inside (a live message's)
        bounds = [0, len(t_s)] if within else [0, *(np.flatnonzero(np.diff(t_s) > GAP_S) + 1).tolist(), len(t_s)]
        for start, end in pairwise(bounds):
            part = slice(start, end)
            if not self.times or t_s[start] - self.last_t_s > GAP_S:  # a gap, or a cold start
                if self.times:
                    self.filter.restart()
                self.resumed_s = float(t_s[start]) + self.filter.settings.restart_settle_s
            self.times.append(t_s[part])
            self.wxyz.append(self.filter.update_batch(gyr[part], acc[part], None if mag is None else mag[part]))

    def settle(self, still: tuple[np.ndarray, ...]) -> None:
        t_s, gyr, acc, mag = still
        self.times.append(t_s)
        self.wxyz.append(self.filter.settle(gyr, acc, mag if self.use_mag else None))

    def on_grid(self, grid_s: np.ndarray) -> np.ndarray:
        """[w, x, y, z] orientations slerped onto ``grid_s`` (clipped to the samples so far)."""
        return slerp_tracks([self], grid_s)[:, 0]

    def output(self) -> tuple[np.ndarray, np.ndarray]:
        """(N,) times and (N, 4) [w, x, y, z] orientations so far, joined into one array each once;
        before the first sample, the identity at no time."""
        if not self.times:
            return np.array([-np.inf]), np.array([[1.0, 0.0, 0.0, 0.0]])
        if len(self.times) > 1:
            self.times, self.wxyz = [np.concatenate(self.times)], [np.concatenate(self.wxyz)]
        return self.times[0], self.wxyz[0]

    def forget_before(self, t_s: float) -> None:
        """Drop the output older than the last sample before ``t_s`` (a live stream's memory)."""
        if not self.times:
            return
        times, wxyz = self.output()
        keep = max(int(np.searchsorted(times, t_s, side="right")) - 1, 0)
        self.times, self.wxyz = [times[keep:]], [wxyz[keep:]]


def slerp_tracks(tracks: "list[_SensorTrack]", grid_s: np.ndarray, snap_s: float = 0.0) -> np.ndarray:
    """(F, S, 4) [w, x, y, z]: each track's output slerped onto ``grid_s`` (clipped to its samples).
    A grid time with a sample within ``snap_s`` takes the first such sample's orientation: known
    once a sample at or after ``t - snap_s`` is, whatever comes after it.

    scipy's ``Slerp`` (the reference, ``tests/test_front_end.py``) rebuilds every interval's rotation
    vector per call: per frame and sensor, that was most of the service's latency. Here only the
    intervals that bracket the grid are interpolated, with ``Slerp``'s arithmetic
    (``q0 · exp(α log(q0⁻¹ q1))``), compiled (``imu_pose.live_frame``).
    """
    return live_frame.interpolate_tracks(*_stacked(tracks), np.ascontiguousarray(grid_s, dtype=np.float64), snap_s)


def _stacked(tracks: "list[_SensorTrack]") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tracks' outputs as (S, N) times, (S, N, 4) [w, x, y, z] and (S,) each one's last index,
    each track padded past its last sample when they hold different counts."""
    outputs = [track.output() for track in tracks]
    counts = np.array([len(times) for times, _ in outputs])
    if np.all(counts == counts[0]):  # live, the sensors keep as many samples each: no padding
        return np.stack([t for t, _ in outputs]), np.stack([q for _, q in outputs]), counts - 1
    times, wxyz = np.full((len(tracks), counts.max()), np.inf), np.empty((len(tracks), counts.max(), 4))
    for i, (t, q) in enumerate(outputs):
        times[i, : len(t)], wxyz[i, : len(t)], wxyz[i, len(t) :] = t, q, q[-1]
    return times, wxyz, counts - 1


class StreamingFrontEnd:
    """The front end fed sample batches of any length as they arrive, per sensor, in time order.

    Spans of the calibration protocol count from ``protocol_start_s`` (stream time). When a
    sensor's samples pass the still pose, it is checked for movement (:class:`CalibrationError`
    names it) and its filter settles on it; once every sensor has passed the protocol's moves, the
    calibration is made and segment orientations can be read at any frame times up to the newest
    sample. Batch evaluation pushes whole recordings; the service pushes what each message brings.

    Given a ``calibration`` (a restarted service's, kept from before), there is no protocol: each
    filter starts cold and its sensor counts as present
    ``OrientationSettings.restart_settle_s`` after its first sample.

    With ``protocol="stand-walk"`` the spans are not fixed: every sensor's samples wait until
    ``imu_pose.stand_walk`` has found the still N-pose and the walk after it (``spans``); then
    each filter settles on the still stretch and runs on from it, and the walk gives the facing.
    """

    def __init__(
        self,
        segments: tuple[str, ...],
        rate_hz: float,
        *,
        protocol_start_s: float = 0.0,
        still_span_s: tuple[float, float] | None = None,
        facing_span_s: tuple[float, float] | None = None,
        use_mag: bool = True,
        orientation_settings: OrientationSettings | None = None,
        calibration_settings: CalibrationSettings | None = None,
        calibration: Calibration | None = None,
        protocol: str = "tpose-moves",
        stand_walk_settings: StandWalkSettings | None = None,
    ) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown calibration protocol {protocol!r}: tpose-moves or stand-walk")
        self.rate_hz = rate_hz
        self.protocol = protocol
        self.frame_snap_s = FRAME_SNAP_PERIODS / rate_hz
        self.calibration_settings = calibration_settings or CalibrationSettings()
        settings = orientation_settings or OrientationSettings()
        self.sensors = {s: _SensorTrack(s, rate_hz, use_mag, settings) for s in segments}
        still = still_span_s or protocol_still_span_s()
        facing = facing_span_s or protocol_facing_span_s()
        self.still_span_s = (protocol_start_s + still[0], protocol_start_s + still[1])
        self.facing_grid_s = protocol_start_s + np.arange(*facing, 1.0 / rate_hz)
        self.calibration = calibration
        self.finder = (StandWalkFinder(segments, rate_hz, protocol_start_s, stand_walk_settings,
                                       self.calibration_settings)
                       if protocol == "stand-walk" and calibration is None else None)  # fmt: skip
        self.spans: StandWalkSpans | None = None  # where the stand-walk protocol's stretches were
        if self.finder is not None:  # not known until found: nothing settles before
            self.still_span_s, self.facing_grid_s = (np.inf, np.inf), np.array([np.inf])
        self._live: tuple | None = None  # frame_tokens' constants: of a calibration and a preset
        self.resumed = calibration is not None
        # orientations are valid from here: the protocol's end, or the cold start's convergence
        self.ready_s = protocol_start_s + settings.restart_settle_s if self.resumed else float(self.facing_grid_s[-1])

    def push(self, segment: str, t_s: np.ndarray, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray,
             mag: np.ndarray | None = None) -> None:  # fmt: skip
        """(N,) times and (N, 3) samples of one sensor, newer than those it sent before."""
        sensor = self.sensors[segment]
        if sensor.settled or self.resumed:
            sensor.run(t_s, gyr_rad_s, acc_m_s2, mag)
        elif self.finder is not None:
            self.finder.add(segment, t_s, gyr_rad_s, acc_m_s2, mag)
            if (spans := self.finder.find()) is not None:
                self._found(spans)
        else:
            sensor.pending.append((t_s, gyr_rad_s, acc_m_s2, mag))
            if t_s[-1] >= self.still_span_s[1]:
                self._settle(sensor)
        if self.calibration is None and all(s.last_t_s >= self.facing_grid_s[-1] for s in self.sensors.values()):
            walking = self.protocol == "stand-walk"
            self.calibration = calibrate(
                {s: track.on_grid(self._still_grid_s()) for s, track in self.sensors.items()},
                {s: track.on_grid(self.facing_grid_s) for s, track in self.sensors.items()},
                self.calibration_settings,
                **({"pairs": WALK_FACING_PAIRS, "rest_pose": rest_pose(tuple(self.sensors))} if walking else {}),
            )

    def _found(self, spans: StandWalkSpans) -> None:
        """The stand-walk protocol's stretches: every sensor settles on the still one and runs on."""
        assert self.finder is not None
        self.spans, self.still_span_s = spans, spans.still_s
        self.facing_grid_s = np.arange(*spans.walk_s, 1.0 / self.rate_hz)
        self.ready_s = float(self.facing_grid_s[-1])
        for segment, sensor in self.sensors.items():
            sensor.pending = [self.finder.joined(segment)]
            self._settle(sensor)
        self.finder = None

    def _still_grid_s(self) -> np.ndarray:
        return np.arange(*self.still_span_s, 1.0 / self.rate_hz)

    def _settle(self, sensor: _SensorTrack) -> None:
        t_s = np.concatenate([p[0] for p in sensor.pending])
        gyr, acc = (np.concatenate([p[i] for p in sensor.pending]) for i in (1, 2))
        mag = None if sensor.pending[0][3] is None else np.concatenate([p[3] for p in sensor.pending])
        sensor.pending = []
        start, end = self.still_span_s
        still = (t_s >= start) & (t_s < end)
        check_still({sensor.segment: gyr[still]}, {sensor.segment: acc[still]}, self.rate_hz, self.calibration_settings)
        sensor.settle((t_s[still], gyr[still], acc[still], None if mag is None else mag[still]))
        after = t_s >= t_s[still][-1] + 1e-9
        if after.any():
            sensor.run(t_s[after], gyr[after], acc[after], None if mag is None else mag[after])

    def orientations(self, frame_times_s: np.ndarray) -> SegmentOrientations:
        """Segment orientations (canonical frame) at ``frame_times_s``, once calibrated."""
        if self.calibration is None:
            raise CalibrationError("the stream has not yet passed the calibration protocol")
        on_grid = slerp_tracks(list(self.sensors.values()), frame_times_s, self.frame_snap_s)  # (F, S, 4)
        frames = {s: on_grid[:, i] for i, s in enumerate(self.sensors)}
        frame_rate_hz = 1.0 / float(np.median(np.diff(frame_times_s))) if len(frame_times_s) > 1 else 0.0
        return self.calibration.segment_orientations(frames, frame_rate_hz)

    def frame_tokens(self, before_s: float, t_s: float, preset: Preset) -> tuple[np.ndarray, SegmentOrientations]:
        """A live frame in one compiled pass (``imu_pose.live_frame``): the (T, 3) tokens of
        ``preset`` at ``t_s``, ``joint_tokens(orientations)[-1]``, and those ``orientations``, the
        segments' at ``before_s`` and ``t_s`` (for the rates), the masked right shank's the identity.
        The front end's sensors must be the preset's, once calibrated."""
        if self.calibration is None:
            raise CalibrationError("the stream has not yet passed the calibration protocol")
        if self._live is None or self._live[0] is not self.calibration or self._live[1] is not preset:
            segments = (*self.sensors, "r_shank")
            column = {s: i for i, s in enumerate(segments)}
            children = np.array([column[child] for child, _ in preset.joints])
            parents = np.array([column[parent] for _, parent in preset.joints])
            to_canonical, mounts_inverse = self.calibration.turns(tuple(self.sensors))
            constants = (to_canonical, mounts_inverse, children, parents, column["pelvis"])
            self._live = (self.calibration, preset, segments, constants)
        _, _, segments, constants = self._live
        tracks, rate_hz = _stacked(list(self.sensors.values())), 1.0 / (t_s - before_s)
        grid_s = np.array([before_s, t_s])
        tokens, quats = live_frame.frame_tokens(*tracks, grid_s, self.frame_snap_s, *constants, rate_hz)
        return tokens, SegmentOrientations(rate_hz, segments, quats)

    def present(self, t_s: float) -> dict[str, bool]:
        """Per segment: whether its sensor has samples from before ``t_s`` since its latest gap and up
        to ``t_s`` (less ``frame_snap_s``) or after, so that its orientation at ``t_s`` is measured, not stale."""
        return {s: track.resumed_s <= t_s and t_s - self.frame_snap_s <= track.last_t_s
                for s, track in self.sensors.items()}  # fmt: skip

    def forget_before(self, t_s: float) -> None:
        """Bound a live stream's memory: frames before ``t_s`` will not be asked for again."""
        if self.calibration is not None:
            for track in self.sensors.values():
                track.forget_before(t_s)


def run_front_end(
    streams: dict[str, SensorStream],
    rate_hz: float,
    frame_times_s: np.ndarray,
    *,
    still_span_s: tuple[float, float] | None = None,
    facing_span_s: tuple[float, float] | None = None,
    use_mag: bool = True,
    orientation_settings: OrientationSettings | None = None,
    calibration_settings: CalibrationSettings | None = None,
    protocol: str = "tpose-moves",
) -> FrontEndResult:
    """Segment orientations at ``frame_times_s`` from whole recorded streams that begin with the
    calibration protocol at time 0 (its spans by default, stream time in seconds)."""
    front = StreamingFrontEnd(
        tuple(streams), rate_hz, still_span_s=still_span_s, facing_span_s=facing_span_s, use_mag=use_mag,
        orientation_settings=orientation_settings, calibration_settings=calibration_settings, protocol=protocol,
    )  # fmt: skip
    for segment, stream in streams.items():
        front.push(segment, stream.t_s, stream.gyr_rad_s, stream.acc_m_s2, stream.mag_ut)
    if front.calibration is None:
        raise CalibrationError("the streams end before the calibration protocol does")
    return FrontEndResult(front.calibration, front.orientations(frame_times_s))
