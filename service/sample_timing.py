"""Whether a sensor's time stamps fit the IMU rate the daemon is configured for.

The orientation filters integrate the gyroscope over the nominal sample period: a sensor at
another rate (a suit set to 200 Hz sent to a 100 Hz daemon) or a batch of samples squeezed into a
few milliseconds turns the filter's orientation by tens of degrees while every other check passes.
So each batch is checked before it reaches the filters or the clock agreement:

- no two samples closer than ``MIN_SPACING_PERIODS`` of the nominal period (a batch that breaks
  this is refused whole: its time stamps cannot be the sensor's);
- the median of the sensor's recent spacings (this batch's, and those before it, across batch
  boundaries) within ``RATE_TOLERANCE`` of the period. The median is indifferent to jitter and to
  the occasional dropped sample (one dropped sample makes one spacing of two periods); spacings
  over ``GAP_PERIODS`` are dropouts, no evidence of the rate at all.

A refused batch is counted as ``wrong_rate``; it never reaches the filters, so a sensor at the
wrong rate is silent to the pipeline and its estimate is never ``ok``. kneestream does not
resample: a suit at another nominal rate is refused from its first messages with this reason (and
one warning naming the rate measured), rather than failing later in the calibration.
"""

import statistics
from collections import deque
from itertools import pairwise

MIN_SPACING_PERIODS = 0.6  # closer samples than this cannot come from a sensor at the nominal rate
RATE_TOLERANCE = 0.2  # the median spacing may be 20 % off the nominal period (clock error, jitter)
GAP_PERIODS = 5.0  # longer spacings are dropouts, not evidence of the rate
RECENT_SPACINGS = 50  # per sensor: half a second at 100 Hz


class SampleTiming:
    """Per sensor: the spacings of its accepted samples, and the check of each new batch."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self._last_t_s: dict[str, float] = {}
        self._spacings_s: dict[str, deque[float]] = {}

    def check(self, segment: str, t_s: list[float]) -> str | None:
        """None if the batch's time stamps fit the rate, else the one-line reason (the batch is then
        refused and nothing is remembered of it)."""
        spacings = [b - a for a, b in pairwise(t_s)]
        last = self._last_t_s.get(segment)
        if last is not None and t_s[0] > last:
            spacings.insert(0, t_s[0] - last)
        if spacings and min(spacings) < MIN_SPACING_PERIODS * self.period_s:
            return (f"samples {min(spacings) * 1e3:.3g} ms apart, closer than the configured rate allows "
                    f"({self.period_s * 1e3:.3g} ms)")  # fmt: skip
        evidence = [s for s in spacings if s <= GAP_PERIODS * self.period_s]
        recent = [*self._spacings_s.get(segment, ()), *evidence]
        if recent:
            median_s = statistics.median(recent[-RECENT_SPACINGS:])
            if abs(median_s / self.period_s - 1.0) > RATE_TOLERANCE:
                return f"{1.0 / median_s:.4g} Hz, not the configured {1.0 / self.period_s:.4g} Hz"
        return None

    def accepted(self, segment: str, t_s: list[float]) -> None:
        """Remember a batch the daemon took (after :meth:`check` passed it)."""
        spacings = self._spacings_s.setdefault(segment, deque(maxlen=RECENT_SPACINGS))
        last = self._last_t_s.get(segment)
        times = t_s if last is None or t_s[0] <= last else [last, *t_s]
        spacings.extend(s for a, b in pairwise(times)
                        if (s := b - a) <= GAP_PERIODS * self.period_s)  # fmt: skip
        self._last_t_s[segment] = t_s[-1]

    def forget(self) -> None:
        """A new clock: what came before says nothing of the spacing to the next sample."""
        self._last_t_s.clear()
        self._spacings_s.clear()
