"""What arrives on the daemon's keys before the worker sees it: keys parsed, names checked,
everything counted, and calibration requests told from accidents.

Zenoh delivers whatever matches a subscription: ``kneestream/k1/imu`` (no segment), a put on a
wildcard key (``kneestream/**``), device names of any length. Each is counted here, in the
callback, and never queued: a flood of junk costs a counter increment, not a place in the inbox
that the good messages need, and memory does not grow with the names sent (only served devices
have counters of their own; everything else counts on the daemon's).

Every message is counted exactly once (:func:`messages_accounted`): ``received`` on arrival, then
exactly one of ``accepted``, ``rejected_<reason>``, ``dropped_overload``, ``ignored_unused_segment``,
or still waiting (``queued`` in the inbox, ``held_off_clock`` by the clock agreement).
"""

import json
import re
import threading
from collections import Counter

from zenoh import KeyExpr

from service.settings import DEVICE_NAME  # the documented limit: letters, digits, _ and -, up to 64

CALIBRATE_REQUEST = {"v": 1, "request": "calibrate"}  # the payload (or ``?request=calibrate``) a calibration needs


def parse_imu_key(key: str) -> tuple[str, str] | None:
    """(device, segment) of ``kneestream/<device>/imu/<segment...>``, None for any other key."""
    parts = key.split("/", 3)
    if len(parts) != 4 or parts[0] != "kneestream" or parts[2] != "imu" or not parts[3]:
        return None
    return parts[1], parts[3]


def is_device_name(name: str) -> bool:
    return re.fullmatch(DEVICE_NAME, name) is not None


def is_wildcard(key: str) -> bool:
    return "*" in key or "$" in key


def device_of(key: str, leaf: str) -> str | None:
    """The device of an exact ``kneestream/<device>/<leaf>`` key (no wildcard), else None."""
    parts = key.split("/")
    if is_wildcard(key) or len(parts) != 3 or parts[0] != "kneestream" or parts[2] != leaf:
        return None
    return parts[1] if is_device_name(parts[1]) else None


def matches(key: str, query_key: str) -> bool:
    """Whether ``key`` (exact) is among the keys a query's key expression asks for."""
    try:
        return KeyExpr(query_key).intersects(KeyExpr(key))
    except Exception:  # a malformed key expression asks for nothing (zenoh raises its own error type)
        return False


def calibrate_request_error(parameters: str, payload: bytes | None) -> str | None:
    """None if a query is an explicit calibration request, else why not (``no_request``): a
    discovery query or a stray ``get`` must not discard a running calibration."""
    if "request=calibrate" in parameters.split(";") or "request=calibrate" in parameters.split("&"):
        return None
    if payload:
        try:
            body = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return "no_request"
        if isinstance(body, dict) and body.get("v") == 1 and body.get("request") == "calibrate":
            return None
    return "no_request"


class TrafficCounters:
    """Counters the Zenoh callbacks keep (their threads, hence the lock): per served device, and the
    daemon's own for messages no device owns."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._devices: dict[str, Counter[str]] = {}
        self.daemon: Counter[str] = Counter()

    def add_device(self, name: str) -> None:
        with self._lock:
            self._devices.setdefault(name, Counter())

    def release_device(self, name: str) -> None:
        """A device's slot is freed: its counts go on in the daemon's, so that totals still add up."""
        with self._lock:
            self.daemon.update(self._devices.pop(name, Counter()))

    def count(self, device: str | None, name: str, n: int = 1) -> None:
        with self._lock:
            counters = self._devices.get(device) if device is not None else None
            (self.daemon if counters is None else counters)[name] += n

    def of(self, device: str | None) -> dict[str, int]:
        with self._lock:
            return dict(self.daemon if device is None else self._devices.get(device, {}))

    def total(self) -> Counter[str]:
        with self._lock:
            total = Counter(self.daemon)
            for counters in self._devices.values():
                total.update(counters)
            return total


class CalibrateRateLimit:
    """At most one accepted calibration request per device per ``min_interval_s`` (wall time)."""

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = min_interval_s
        self._lock = threading.Lock()
        self._last_s: dict[str, float] = {}

    def allow(self, device: str, now_s: float) -> bool:
        with self._lock:
            if now_s - self._last_s.get(device, -float("inf")) < self.min_interval_s:
                return False
            self._last_s[device] = now_s
            return True

    def forget(self, device: str) -> None:
        with self._lock:
            self._last_s.pop(device, None)


def messages_accounted(counters: dict[str, int]) -> int:
    """Messages the daemon has dealt with, each once: accepted, rejected, dropped or ignored. A batch
    refused on the old clock and then reused to start a new one is counted twice, so it is taken off
    once; clock corrections and restarts are events, not messages. With ``received``, ``queued`` and
    ``held_off_clock``: ``received == messages_accounted + queued + held_off_clock``."""
    rejected = sum(v for k, v in counters.items() if k.startswith("rejected_"))
    return (counters.get("accepted", 0) + rejected + counters.get("dropped_overload", 0)
            + counters.get("ignored_unused_segment", 0) - counters.get("reused_after_clock_restart", 0))  # fmt: skip
