"""Noticing that the daemon itself stood still (SIGSTOP, a long GC pause, a starved VM).

While the process stands still, the suit goes on sending; on waking, Zenoh hands over everything
its sockets held at once, each message stamped with the time it is handed over. Those stamps say
the messages are fresh, and the frames they complete would be published as ``ok`` seconds late.
A thread that does nothing but tick sees the stall as a gap between its ticks; the worker then
skips (and counts) the frames that are older than ``max_queue_age_s`` by the device's own clock
(``service.device_state.Flow``).
"""

import threading
import time

TICK_S = 0.02


class StallWatch:
    def __init__(self, min_gap_s: float) -> None:
        self.min_gap_s = min_gap_s
        self._lock = threading.Lock()
        self._stalls: list[tuple[float, float]] = []  # (last tick before, first tick after), perf_counter
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, name="kneestream-stall-watch", daemon=True)
        self._thread.start()

    def _tick(self) -> None:
        before = time.perf_counter()
        while not self._stop.wait(TICK_S):
            now = time.perf_counter()
            if now - before > self.min_gap_s:
                with self._lock:
                    self._stalls.append((before, now))
            before = now

    def take(self) -> list[tuple[float, float]]:
        """The stalls seen since the last call, oldest first."""
        with self._lock:
            stalls, self._stalls = self._stalls, []
            return stalls

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
