"""Which sensor clock a device is on: the one most of its sensors agree on.

A device's sensors share one clock, but a message may carry any time stamp: a replay restarted
from zero, a sensor hub that rebooted, a duplicate, garbage far in the future. A batch that fits
no clock yet (before the first, or off the current one) goes into a per-sensor track of batches
that follow each other; once tracks of at least ``quorum`` sensors, each spanning ``min_span_s``,
end within ``agree_s`` of each other, their clock is the device's: the daemon starts a pipeline on
it (a new calibration protocol) and feeds it the tracks' batches, so nothing of the new stream is
lost. Scattered bad time stamps never make such tracks; they are counted and dropped.
"""

import math
from dataclasses import dataclass, field

from service.messages import ImuBatch

GAP_S = 0.5  # a batch further than this after a track's end starts a track of its own
MAX_TRACKS_PER_SENSOR = 3  # the least recently extended goes first: scattered stamps never extend
MAX_BATCHES_PER_TRACK = 1000


@dataclass
class _Track:
    batches: list[ImuBatch] = field(default_factory=list)
    extended: int = 0  # when it was last extended, in batches offered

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


class SensorClockWatch:
    def __init__(self, segments: tuple[str, ...], min_span_s: float, agree_s: float = 0.5) -> None:
        self.quorum = math.ceil(len(segments) / 2)
        self.min_span_s, self.agree_s = min_span_s, agree_s
        self.tracks: dict[str, list[_Track]] = {s: [] for s in segments}
        self.offered = 0
        self.discarded = 0  # batches dropped: tracks evicted or not agreed on, or beyond a track's length

    def offer(self, segment: str, batch: ImuBatch) -> list[tuple[str, ImuBatch]] | None:
        """Take a batch that fits no clock; returns, once the sensors agree on a clock, the batches
        of the agreeing tracks in time order (and forgets every track), else None."""
        self.offered += 1
        tracks = self.tracks[segment]
        track = next((t for t in tracks if t.continues(batch)), None)
        if track is None:
            if len(tracks) == MAX_TRACKS_PER_SENSOR:
                evicted = min(tracks, key=lambda t: t.extended)
                tracks.remove(evicted)
                self.discarded += len(evicted.batches)
            track = _Track()
            tracks.append(track)
        track.batches.append(batch)
        track.extended = self.offered
        self.discarded += max(len(track.batches) - MAX_BATCHES_PER_TRACK, 0)
        del track.batches[:-MAX_BATCHES_PER_TRACK]
        return self._agreed()

    def _agreed(self) -> list[tuple[str, ImuBatch]] | None:
        long = sorted((t.last_s, s) for s, tracks in self.tracks.items() for t in tracks if t.span_s >= self.min_span_s)
        for i, (end_s, _) in enumerate(long):
            agreeing = {s for last_s, s in long[i:] if last_s <= end_s + self.agree_s}
            if len(agreeing) >= self.quorum:
                return self._take(end_s - self.agree_s, end_s + 2 * self.agree_s)
        return None

    def _take(self, from_s: float, to_s: float) -> list[tuple[str, ImuBatch]]:
        """Each sensor's longest track that ends within [from_s, to_s], merged in time order."""
        batches = []
        for segment, tracks in self.tracks.items():
            inside = [t for t in tracks if from_s <= t.last_s <= to_s]
            if inside:
                batches.extend((segment, b) for b in max(inside, key=lambda t: t.span_s).batches)
        self.discarded += self.n_batches - len(batches)
        self.clear()
        return sorted(batches, key=lambda sb: sb[1].t[-1])

    def clear(self) -> None:
        for tracks in self.tracks.values():
            tracks.clear()

    @property
    def n_batches(self) -> int:
        return sum(len(t.batches) for tracks in self.tracks.values() for t in tracks)
