"""One device as the daemon sees it: its clock, its pipeline, what it has sent and when.

Freshness is the contract a controller relies on: a device is ``ok`` only while every sensor its
estimate uses has had a batch *accepted* within ``input_timeout_s`` (wall time). Only accepted
batches count: a rejected, ignored or unused message says nothing of the suit, so a flood of junk
on a dead suit's keys, or a suit whose used sensors stopped while the others go on, reads
``no_input`` (or ``degraded``), never ``ok``.
"""

import math
from collections import Counter, deque
from dataclasses import dataclass, field

from service.messages import KneeEstimate
from service.pipeline import DevicePipeline
from service.sample_timing import SampleTiming
from service.sensor_clock import SensorClockWatch, SensorOffsets

FLOW_HISTORY_S = 2.0  # wall time of accepted batches kept to tell how fast the device's clock runs
MIN_FLOW_SPAN_S = 0.2  # ... of which at least this much to measure it; else real time is assumed


@dataclass
class Flow:
    """Arrival (wall) against sensor time of a device's accepted batches: how fast its clock runs
    (1 for a real suit; a replay may run faster), so that after the daemon stood still it can
    tell which sensor times are the present and which are late."""

    points: deque[tuple[float, float]] = field(default_factory=deque)  # (arrival_s, newest t_s)

    def add(self, arrival_s: float, t_s: float) -> None:
        self.points.append((arrival_s, t_s))
        while self.points and self.points[0][0] < arrival_s - FLOW_HISTORY_S:
            self.points.popleft()

    def present_after_stall(self, stalled_from_s: float) -> tuple[float, float, float] | None:
        """(arrival_s, t_s, speed) of the flow before the daemon stood still from ``stalled_from_s``
        (wall): the device's clock then runs on at ``speed`` from ``t_s`` at ``arrival_s``, so that
        its present at any later wall time is known while the backlog is worked off. None when
        nothing came before the stall."""
        before = [p for p in self.points if p[0] <= stalled_from_s]
        if not before:
            return None
        (a0, t0), (a1, t1) = before[0], before[-1]
        speed = (t1 - t0) / (a1 - a0) if a1 - a0 >= MIN_FLOW_SPAN_S and t1 > t0 else 1.0
        return a1, t1, speed


@dataclass
class DeviceState:
    name: str
    clock: SensorClockWatch
    timing: SampleTiming
    pipeline: DevicePipeline | None = None
    counters: Counter[str] = field(default_factory=Counter)
    last_calibrating_s: float = -math.inf  # wall time of the last "calibrating" heartbeat
    last_calibrating_t_s: float = -math.inf  # sensor time of the last "calibrating" from the pipeline
    last_no_input_s: float = -math.inf
    last_estimate: KneeEstimate | None = None
    last_published_t_s: float = 0.0  # sensor time of the last message published (heartbeats repeat it)
    announced: bool = False  # whether anything was published for it (then silence is told)
    heard_s: dict[str, float] = field(default_factory=dict)  # per sensor, its last accepted batch's arrival
    samples_accepted: Counter[str] = field(default_factory=Counter)  # per sensor: a viewer's rate is their change
    calibration_told: DevicePipeline | None = None  # the pipeline whose calibration was published as an event
    may_resume: bool = True  # on a kept calibration: at this daemon's first clock only
    kept: DevicePipeline | None = None  # the pipeline whose calibration is kept
    offsets: SensorOffsets | None = None  # per sensor clock corrections, of the current pipeline
    resyncing: set[str] = field(default_factory=set)  # after drops or a silence: not yet heard again
    last_heard_s: float = -math.inf  # any accepted batch's arrival
    last_offered_s: float = -math.inf  # a valid batch's arrival while no clock is agreed
    dropped_seen: int = 0  # of the inbox's drops for this device
    logged_s: dict[str, float] = field(default_factory=dict)
    wrong_rate_warned: set[str] = field(default_factory=set)
    flow: Flow = field(default_factory=Flow)
    # After the daemon stood still: the device's clock as it ran before (arrival_s, t_s, speed),
    # until a frame within max_queue_age_s of its present is published (the backlog is worked
    # off), or until stall_reckoning_until_s (wall): a replay may pause where a suit never does
    stall_anchor: tuple[float, float, float] | None = None
    stall_reckoning_until_s: float = -math.inf

    def late_after_stall(self, t_s: float, now_s: float, max_age_s: float) -> bool:
        """Whether a frame is over ``max_age_s`` late by the device's clock after a stall (then it
        is skipped); the first frame that is not ends the stall's reckoning."""
        if self.stall_anchor is None or now_s > self.stall_reckoning_until_s:
            self.stall_anchor = None
            return False
        arrival_s, anchor_t_s, speed = self.stall_anchor
        if t_s < anchor_t_s + speed * (now_s - arrival_s - max_age_s):
            return True
        self.stall_anchor = None
        return False

    def start_protocol(self, segments: tuple[str, ...], rate_hz: float, start_span_s: float) -> None:
        """No pipeline until the sensors agree on a clock again, then a new calibration protocol,
        never the kept calibration (the wearer asked for a new one, or moved during it)."""
        self.pipeline, self.last_estimate, self.may_resume = None, None, False
        self.clock = SensorClockWatch(segments, start_span_s, rate_hz)
        self.last_offered_s = self.last_heard_s

    def active_s(self) -> float:
        """When the device last sent something the daemon took (accepted, or offered to the clock
        agreement while there is none)."""
        return self.last_heard_s if self.pipeline is not None else max(self.last_offered_s, self.last_heard_s)

    def quiet(self, now_s: float, timeout_s: float) -> bool:
        return now_s - self.active_s() > timeout_s

    def all_heard_since(self, segments: tuple[str, ...], since_s: float) -> bool:
        return all(self.heard_s.get(s, -math.inf) >= since_s for s in segments)

    def state(self, segments: tuple[str, ...], now_s: float, timeout_s: float) -> str:
        """``no_input``, ``calibrating``, ``estimating`` (calibrated, no estimate yet) or the status
        of the latest estimate, ``ok`` only while every sensor is fresh."""
        if self.quiet(now_s, timeout_s):
            return "no_input"
        if self.pipeline is None or self.pipeline.front.calibration is None:
            return "calibrating"
        if self.last_estimate is None:
            return "estimating"
        status = self.last_estimate.status
        if status == "ok" and not self.all_heard_since(segments, now_s - timeout_s):
            return "degraded"
        return status
