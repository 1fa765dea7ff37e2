"""The daemon's inbox: messages from Zenoh's threads to the worker, bounded in number.

Under a load the worker cannot keep up with, the oldest messages are dropped first (the newest
are what a control loop needs) and counted per device: beyond ``max_messages`` waiting, and any
that has waited longer than ``max_age_s``, so that memory and the age of what is processed stay
bounded whatever arrives. Drops are counted per device only for the devices ``known`` says are
served (the rest on ``""``): memory does not grow with the names that arrive.
"""

import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Inbound:
    kind: str  # "imu" or "calibrate"
    device: str
    segment: str  # the key after ``imu/`` ("" for a calibration request)
    payload: bytes
    received_s: float  # time.perf_counter() on arrival


class Inbox:
    def __init__(self, max_messages: int, max_age_s: float = float("inf"),
                 known: Callable[[str], bool] = lambda device: True) -> None:  # fmt: skip
        self._items: deque[Inbound] = deque()
        self._max, self._max_age_s, self._known = max_messages, max_age_s, known
        self._ready = threading.Condition()
        self._closed = False
        self.dropped: Counter[str] = Counter()  # per known device ("" for the rest)
        # ``dropped`` as the last ``take`` left it: each of these drops came before every message
        # that take returned, and none of the later ones did (they are of newer messages).
        self.dropped_before_taken: Counter[str] = Counter()
        self._dropped_since_take = False  # whether ``dropped`` moved since the last snapshot

    def put(self, item: Inbound) -> None:
        with self._ready:
            if len(self._items) >= self._max:
                self._drop(self._items.popleft())
            self._items.append(item)
            self._ready.notify()

    def _drop(self, item: Inbound) -> None:
        self.dropped[item.device if self._known(item.device) else ""] += 1
        self._dropped_since_take = True

    def release(self, device: str) -> None:
        """A device no longer served: its drops go on the rest's count, so that totals add up."""
        with self._ready:
            self.dropped[""] += self.dropped.pop(device, 0)
            self._dropped_since_take = True

    def take(self, timeout_s: float, max_items: int) -> list[Inbound]:
        """Up to ``max_items`` waiting messages, oldest first, waiting at most ``timeout_s`` for one."""
        with self._ready:
            if not self._items and not self._closed:
                self._ready.wait(timeout_s)
            oldest_s = time.perf_counter() - self._max_age_s
            while self._items and self._items[0].received_s < oldest_s:
                self._drop(self._items.popleft())
            # Copied only when it moved: a pass without drops (the common case) copies nothing.
            if self._dropped_since_take:
                self.dropped_before_taken = self.dropped.copy()
                self._dropped_since_take = False
            return [self._items.popleft() for _ in range(min(max_items, len(self._items)))]

    def close(self) -> None:
        """No more messages: ``take`` returns what is left, then nothing, without waiting."""
        with self._ready:
            self._closed = True
            self._ready.notify_all()

    @property
    def closed(self) -> bool:
        with self._ready:
            return self._closed and not self._items

    def __len__(self) -> int:
        with self._ready:
            return len(self._items)

    def dropped_before_taken_of(self, device: str) -> int:
        """A device's drops that came before the messages of the last ``take`` (the worker's pass):
        what lies behind the messages it now reads, not the drops among newer ones since."""
        with self._ready:
            return self.dropped_before_taken[device]

    def dropped_of(self, device: str) -> int:
        with self._ready:
            return self.dropped[device]
