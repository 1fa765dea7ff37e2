"""Which sensor clock a device is on: the one most of its sensors agree on.

A device's sensors share one clock, but a message may carry any time stamp: a replay restarted
from zero, a sensor hub that rebooted, a duplicate, garbage far in the future. A batch that fits
no clock yet (before the first, or off the current one) goes into a per-sensor track of batches
that follow each other; once tracks of at least ``quorum`` sensors, each spanning ``min_span_s``,
end within ``agree_s`` of each other, their clock is the device's: the daemon starts a pipeline on
it (a new calibration protocol) and feeds it the tracks' batches, so nothing of the new stream is
lost. Scattered bad time stamps never make such tracks; they are counted and dropped.

A track counts only with a plausible number of samples for the rate (at least
``MIN_SAMPLE_FRACTION`` of its span's worth: two samples a second apart are no second of a clock)
and, where ``min_wall_s`` is set, after arriving over that much wall time: a burst of forged
batches, however dense, agrees on nothing (the daemon sets it for the restart of a running
device, whose calibration a restart discards).
"""

import math
import statistics
from dataclasses import dataclass, field

from service.messages import ImuBatch

GAP_S = 0.5  # a batch further than this after a track's end starts a track of its own
MAX_TRACKS_PER_SENSOR = 3  # the least recently extended goes first: scattered stamps never extend
MAX_BATCHES_PER_TRACK = 1000
MIN_SAMPLE_FRACTION = 0.5  # of span x rate: half the samples may be lost, not more


@dataclass
class _Track:
    batches: list[ImuBatch] = field(default_factory=list)
    extended: int = 0  # when it was last extended, in batches offered
    first_arrival_s: float = 0.0  # wall time (perf_counter) of its first batch's arrival
    last_arrival_s: float = 0.0
    n_samples: int = 0

    @property
    def first_s(self) -> float:
        return self.batches[0].t[0]

    @property
    def last_s(self) -> float:
        return self.batches[-1].t[-1]

    @property
    def span_s(self) -> float:
        return self.last_s - self.first_s

    def continues(self, batch: ImuBatch) -> bool:
        return self.last_s < batch.t[0] <= self.last_s + GAP_S

    def plausible(self, min_span_s: float, min_wall_s: float, rate_hz: float) -> bool:
        """Long enough in sensor time and wall time, with samples enough for the rate."""
        return (self.span_s >= min_span_s and self.last_arrival_s - self.first_arrival_s >= min_wall_s
                and self.n_samples >= MIN_SAMPLE_FRACTION * self.span_s * rate_hz)  # fmt: skip

    def evidence(self) -> dict[str, float]:
        return {"from_s": self.first_s, "to_s": self.last_s, "samples": self.n_samples,
                "wall_s": round(self.last_arrival_s - self.first_arrival_s, 3)}  # fmt: skip


class SensorClockWatch:
    def __init__(self, segments: tuple[str, ...], min_span_s: float, rate_hz: float = 100.0,
                 min_wall_s: float = 0.0, agree_s: float = 0.5) -> None:  # fmt: skip
        self.quorum = math.ceil(len(segments) / 2)
        self.min_span_s, self.agree_s = min_span_s, agree_s
        self.rate_hz, self.min_wall_s = rate_hz, min_wall_s
        self.evidence: dict[str, dict[str, float]] = {}  # per sensor, of the tracks last agreed on
        self.tracks: dict[str, list[_Track]] = {s: [] for s in segments}
        self.offered = 0
        self.discarded = 0  # batches dropped: tracks evicted or not agreed on, or beyond a track's length

    def offer(self, segment: str, batch: ImuBatch, arrival_s: float = 0.0) -> list[tuple[str, ImuBatch]] | None:
        """Take a batch that fits no clock (``arrival_s``: its arrival, perf_counter); returns, once
        the sensors agree on a clock, the batches of the agreeing tracks in time order (and forgets
        every track), else None."""
        self.offered += 1
        tracks = self.tracks[segment]
        track = next((t for t in tracks if t.continues(batch)), None)
        if track is None:
            if len(tracks) == MAX_TRACKS_PER_SENSOR:
                evicted = min(tracks, key=lambda t: t.extended)
                tracks.remove(evicted)
                self.discarded += len(evicted.batches)
            track = _Track(first_arrival_s=arrival_s)
            tracks.append(track)
        track.batches.append(batch)
        track.extended = self.offered
        track.last_arrival_s = arrival_s
        track.n_samples += len(batch.t)
        if (beyond := len(track.batches) - MAX_BATCHES_PER_TRACK) > 0:
            self.discarded += beyond
            track.n_samples -= sum(len(b.t) for b in track.batches[:beyond])
            del track.batches[:beyond]
        return self._agreed()

    def _agreed(self) -> list[tuple[str, ImuBatch]] | None:
        long = sorted((t.last_s, s) for s, tracks in self.tracks.items() for t in tracks
                      if t.plausible(self.min_span_s, self.min_wall_s, self.rate_hz))  # fmt: skip
        for i, (end_s, _) in enumerate(long):
            agreeing = {s for last_s, s in long[i:] if last_s <= end_s + self.agree_s}
            if len(agreeing) >= self.quorum:
                return self._take(end_s - self.agree_s, end_s + 2 * self.agree_s)
        return None

    def _take(self, from_s: float, to_s: float) -> list[tuple[str, ImuBatch]]:
        """Each sensor's longest track that ends within [from_s, to_s], merged in time order."""
        batches = []
        self.evidence = {}
        for segment, tracks in self.tracks.items():
            inside = [t for t in tracks if from_s <= t.last_s <= to_s]
            if inside:
                longest = max(inside, key=lambda t: t.span_s)
                batches.extend((segment, b) for b in longest.batches)
                self.evidence[segment] = longest.evidence()
        self.discarded += self.n_batches - len(batches)
        self.clear()
        return sorted(batches, key=lambda sb: sb[1].t[-1])

    def clear(self) -> None:
        for tracks in self.tracks.values():
            tracks.clear()

    @property
    def n_batches(self) -> int:
        return sum(len(t.batches) for tracks in self.tracks.values() for t in tracks)


LEAD_TOLERANCE_S = 0.2  # a sensor further ahead of (or behind) the others is on a clock of its own
OFFSET_SPAN_S = 0.5  # its lead must hold this long (its own sensor time) to be corrected
OFFSET_SPREAD_S = 0.06  # ... and vary by less than this (one 5-sample batch of jitter)
MAX_OFFSET_S = 60.0  # a lead beyond is garbage, not a clock
# Sensors further behind the newest are silent, not a reference: less than LEAD_TOLERANCE_S, so
# that when most sensors fall silent, the rest are not "ahead" of them.
SOUNDING_S = 0.15


class SensorOffsets:
    """One sensor whose clock jumped or drifted away from the others', put back on theirs.

    A batch's lead is its newest time stamp minus the median of the other sensors' newest. Sensors
    of one device send together, so the lead stays within a batch's length of zero. The daemon
    refuses a batch ahead by more than ``LEAD_TOLERANCE_S`` (it must not drag the device's clock)
    and one whose time went backwards (out of order), and shows it here; when a sensor's refused
    batches lead steadily by the same amount for ``OFFSET_SPAN_S`` of its own time, its time
    stamps are shifted by that lead (whole sample periods) from then on. The device says
    ``degraded`` meanwhile. A sensor merely behind is not moved: late delivery looks the same as
    a slow clock, and shifting a late sensor would misplace its samples; it stays silent. One whose
    time went backwards is: its batches are watched, refused or not, until it is back.
    """

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.offset_s: dict[str, float] = {}
        self._leads: dict[str, list[tuple[float, float]]] = {}  # per sensor: (its t, lead) beyond tolerance
        self.went_back: set[str] = set()  # sensors whose time stamps went backwards, until put back

    def corrected(self, segment: str, batch: ImuBatch) -> ImuBatch:
        offset = self.offset_s.get(segment, 0.0)
        return batch if offset == 0.0 else batch.model_copy(update={"t": [t - offset for t in batch.t]})

    @staticmethod
    def lead_s(segment: str, batch: ImuBatch, newest_s: dict[str, float]) -> float | None:
        """The batch's lead over the median of the other sounding sensors' newest samples (None:
        too few). Silent sensors (further than ``SOUNDING_S`` behind the newest) do not count:
        with most sensors silent, the rest are not ahead."""
        others = [t for s, t in newest_s.items() if s != segment and t > -math.inf]
        since_s = max(others, default=0.0) - SOUNDING_S
        sounding = [t for t in others if t >= since_s]
        return batch.t[-1] - statistics.median(sounding) if len(sounding) >= 2 else None

    def observe(self, segment: str, batch: ImuBatch, lead_s: float) -> float | None:
        """Record a (corrected) batch's lead; returns the new offset when one has just been adopted."""
        leads = self._leads.setdefault(segment, [])
        if not LEAD_TOLERANCE_S < abs(lead_s) <= MAX_OFFSET_S:
            leads.clear()
            self.went_back.discard(segment)
            return None
        leads.append((batch.t[-1], lead_s))
        values = [lead for _, lead in leads]
        if max(values) - min(values) > OFFSET_SPREAD_S:  # not steady: start again from this one
            del leads[:-1]
            return None
        if leads[-1][0] - leads[0][0] < OFFSET_SPAN_S:
            return None
        step = round(statistics.median(values) * self.rate_hz) / self.rate_hz
        self.offset_s[segment] = self.offset_s.get(segment, 0.0) + step
        leads.clear()
        self.went_back.discard(segment)
        return self.offset_s[segment]
