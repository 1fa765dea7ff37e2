"""Whether the daemon's process stood still: stopped (SIGSTOP, a debugger, a paused VM), not busy.

When the whole process stands still, Zenoh holds what the sensors send meanwhile and hands it
over at once when the process runs again, each message stamped on arrival as if fresh; the
daemon must then judge those frames by the device's clock as it ran before (``Daemon._stalled``).
A worker that is merely slow is no such stall: a burst on a loaded machine makes a pass take
longer than ``max_queue_age_s``, but Zenoh's threads go on receiving and stamping meanwhile, so
the arrival stamps stay true and judge the frames by themselves. Taking a long pass for a stall
once judged the end of a burst by the burst's speed (ten times real time) and skipped the
seconds after it as late.

So a thread of its own wakes every ``tick_s``: a gap between its ticks longer than
``threshold_s`` is the process standing still. The worker asks too (:meth:`StallWatch.check`)
before it publishes, so that a stall is known even when the worker runs before this thread does
after the process resumes.
"""

import threading
import time
from collections.abc import Callable

TICK_S = 0.05  # wall time between the watch's ticks: a stall shows within this of its end


class StallWatch:
    def __init__(self, threshold_s: float, on_stall: Callable[[float, float], None], tick_s: float = TICK_S) -> None:
        """``on_stall(stood_still_from_s, resumed_s)`` (perf_counter) once per stall longer than
        ``threshold_s``; called without this watch's lock held (it may take the caller's)."""
        if not tick_s < threshold_s:
            raise ValueError(f"stall watch: tick {tick_s} s must be shorter than the threshold {threshold_s} s")
        self.threshold_s, self.tick_s, self._on_stall = threshold_s, tick_s, on_stall
        self._lock = threading.Lock()
        self._last_tick_s = time.perf_counter()
        self._closed = threading.Event()
        self.stalls = 0
        self._thread = threading.Thread(target=self._run, name="kneestream-stall-watch", daemon=True)
        self._thread.start()

    def check(self) -> None:
        """Report a stall that ends now if the watch has not ticked for ``threshold_s``."""
        now = time.perf_counter()
        with self._lock:
            stood_still_from_s, self._last_tick_s = self._last_tick_s, now
            stalled = now - stood_still_from_s > self.threshold_s
            self.stalls += stalled
        if stalled:
            self._on_stall(stood_still_from_s, now)

    def _run(self) -> None:
        while not self._closed.wait(self.tick_s):
            self.check()

    def close(self) -> None:
        self._closed.set()
        self._thread.join(timeout=1.0)
