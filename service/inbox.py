"""The daemon's inbox: messages from Zenoh's threads to the worker, bounded in number.

Under a load the worker cannot keep up with, the oldest messages are dropped first (the newest
are what a control loop needs) and counted per device: beyond ``max_messages`` waiting, and any
that has waited longer than ``max_age_s``, so that memory and the age of what is processed stay
bounded whatever arrives.
"""

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Inbound:
    kind: str  # "imu", "oversized" (counted, payload dropped on arrival) or "calibrate"
    device: str
    segment: str  # the key after ``imu/`` ("" for a calibration request)
    payload: bytes
    received_s: float  # time.perf_counter() on arrival


class Inbox:
    def __init__(self, max_messages: int, max_age_s: float = float("inf")) -> None:
        self._items: deque[Inbound] = deque()
        self._max, self._max_age_s = max_messages, max_age_s
        self._ready = threading.Condition()
        self._closed = False
        self.dropped: Counter[str] = Counter()  # per device
        self._arrived_s: dict[str, float] = {}  # per device, its latest message's arrival

    def put(self, item: Inbound) -> None:
        with self._ready:
            if len(self._items) >= self._max:
                self.dropped[self._items.popleft().device] += 1
            self._items.append(item)
            self._arrived_s[item.device] = item.received_s
            self._ready.notify()

    def take(self, timeout_s: float, max_items: int) -> list[Inbound]:
        """Up to ``max_items`` waiting messages, oldest first, waiting at most ``timeout_s`` for one."""
        with self._ready:
            if not self._items and not self._closed:
                self._ready.wait(timeout_s)
            oldest_s = time.perf_counter() - self._max_age_s
            while self._items and self._items[0].received_s < oldest_s:
                self.dropped[self._items.popleft().device] += 1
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

    def last_arrival_s(self, device: str) -> float:
        with self._ready:
            return self._arrived_s.get(device, -float("inf"))

    def dropped_of(self, device: str) -> int:
        with self._ready:
            return self.dropped[device]
