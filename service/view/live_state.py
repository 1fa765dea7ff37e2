"""What the live view shows, gathered from Zenoh: each device's estimates, truth, status answers
and calibration events, as the daemon publishes them.

The view asks for status ``STATUS_EVERY_S`` (a wildcard query finds every device a daemon serves),
and keeps what arrived in a short numbered log per device, from which each page takes what it
has not seen (``since``). Each sensor's rate is the change of its accepted samples over the last
``RATE_SPAN_S`` of status answers.
"""

import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import zenoh

STATUS_EVERY_S = 0.1
RATE_SPAN_S = 1.0
KEPT_ITEMS = 4000  # per device: some 20 s of estimates and truth at 50 Hz each
STATUS_CODES = {"ok": 0, "degraded": 1, "calibrating": 2, "no_input": 3, "estimating": 4}


@dataclass
class DeviceView:
    items: deque = field(default_factory=lambda: deque(maxlen=KEPT_ITEMS))  # (seq, kind, row)
    status: dict | None = None
    status_wall_s: float = 0.0
    calibration: dict | None = None  # the last calibration event
    samples: deque = field(default_factory=deque)  # (wall_s, {sensor: samples accepted})


class LiveState:
    def __init__(self, session: zenoh.Session, devices: list[str]) -> None:
        self.session, self.devices = session, devices
        self.views: dict[str, DeviceView] = {}
        self.seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._subscribers = []
        for device in devices:
            for leaf, handler in (("knee/estimate", self._on_estimate), ("truth/knee", self._on_truth),
                                  ("calibration", self._on_calibration)):  # fmt: skip
                self._subscribers.append(session.declare_subscriber(f"kneestream/{device}/{leaf}", handler))
        self._poller = threading.Thread(target=self._poll, name="kneestream-view-status", daemon=True)
        self._poller.start()

    def _view(self, key: str) -> DeviceView:
        return self.views.setdefault(key.split("/")[1], DeviceView())

    def _add(self, key: str, kind: str, row: list) -> None:
        with self._lock:
            self.seq += 1
            self._view(key).items.append((self.seq, kind, row))

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        try:
            e = json.loads(sample.payload.to_bytes())
            row = [e["t"], e["angle_deg"], e["var_deg2"], STATUS_CODES.get(e["status"], 3)]
        except (ValueError, KeyError, TypeError):
            return  # not the daemon's: nothing to show
        self._add(str(sample.key_expr), "estimate", row)

    def _on_truth(self, sample: zenoh.Sample) -> None:
        try:
            truth = json.loads(sample.payload.to_bytes())
            row = [truth["t"], truth["angle_deg"]]
        except (ValueError, KeyError, TypeError):
            return
        self._add(str(sample.key_expr), "truth", row)

    def _on_calibration(self, sample: zenoh.Sample) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self._view(str(sample.key_expr)).calibration = {**event, "wall_s": time.time()}

    def _poll(self) -> None:
        while not self._stop.wait(STATUS_EVERY_S):
            for device in self.devices:
                try:
                    replies = list(self.session.get(f"kneestream/{device}/status", timeout=0.5))
                except zenoh.ZError:  # the session is closing
                    return
                for reply in replies:
                    if reply.ok is not None:
                        try:
                            self._on_status(str(reply.ok.key_expr), json.loads(reply.ok.payload.to_bytes()))
                        except (ValueError, KeyError, TypeError):
                            continue

    def _on_status(self, key: str, status: dict) -> None:
        now = time.time()
        with self._lock:
            view = self._view(key)
            view.status, view.status_wall_s = status, now
            inputs = status.get("sensor_inputs", {})
            view.samples.append((now, {s: i["samples"] for s, i in inputs.items()}))
            while len(view.samples) > 2 and now - view.samples[1][0] >= RATE_SPAN_S:
                view.samples.popleft()

    def _rates_hz(self, view: DeviceView) -> dict[str, float]:
        if len(view.samples) < 2:
            return {}
        (t0, first), (t1, last) = view.samples[0], view.samples[-1]
        if t1 <= t0:
            return {}
        return {s: (n - first.get(s, n)) / (t1 - t0) for s, n in last.items()}

    def snapshot(self, since: int) -> tuple[int, dict]:
        """What arrived after ``since`` per device, with its latest status: (the newest number, the update)."""
        now = time.time()
        with self._lock:
            devices = {}
            for name, view in sorted(self.views.items()):
                fresh = [(kind, row) for seq, kind, row in view.items if seq > since]
                status = view.status or {}
                rates_hz, since_answer_s = self._rates_hz(view), now - view.status_wall_s
                inputs = status.get("sensor_inputs", {})
                sensors = {s: {"age_s": None if i["age_s"] is None else i["age_s"] + since_answer_s,
                               "rate_hz": rates_hz.get(s)} for s, i in inputs.items()}  # fmt: skip
                devices[name] = {
                    "estimates": [row for kind, row in fresh if kind == "estimate"],
                    "truth": [row for kind, row in fresh if kind == "truth"],
                    "state": status.get("state"),
                    "status_age_s": since_answer_s if view.status else None,
                    "sensors": sensors,
                    "counters": status.get("counters", {}),
                    "queued": status.get("queued"),
                    "frames_skipped": status.get("frames_skipped"),
                    "calibration": view.calibration,
                }
            return self.seq, {"wall_s": now, "devices": devices}

    def close(self) -> None:
        self._stop.set()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._poller.join(timeout=5.0)
