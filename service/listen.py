"""``kneestream listen``: estimates as JSON lines; with the truth, the running RMSE beside them."""

import json
import math
import threading
from collections.abc import Callable

import zenoh

from aepm.windows import MODEL_RATE_HZ


class Listener:
    """Collects a device's estimates (and truth); ``on_line`` receives each printable line."""

    def __init__(self, session: zenoh.Session, device: str, truth: bool, on_line: Callable[[str], None]) -> None:
        self.on_line, self.truth_deg, self.squared, self.scored = on_line, {}, 0.0, 0
        self.lock = threading.Lock()
        self.estimates: list[dict] = []
        prefix = f"kneestream/{device}"
        self.subscribers = [session.declare_subscriber(f"{prefix}/knee/estimate", self._on_estimate)]
        if truth:
            self.subscribers.append(session.declare_subscriber(f"{prefix}/truth/knee", self._on_truth))

    @staticmethod
    def _frame(t_s: float) -> int:
        return round(t_s * MODEL_RATE_HZ)

    def _on_truth(self, sample: zenoh.Sample) -> None:
        message = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.truth_deg[self._frame(message["t"])] = message["angle_deg"]

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        estimate = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.estimates.append(estimate)
            truth = self.truth_deg.get(self._frame(estimate["t"]))
            if truth is not None and estimate["status"] in ("ok", "degraded"):
                self.squared += (estimate["angle_deg"] - truth) ** 2
                self.scored += 1
                estimate = {**estimate, "truth_deg": truth, "running_rmse_deg": self.rmse_deg}
        self.on_line(json.dumps(estimate))

    @property
    def rmse_deg(self) -> float:
        return math.sqrt(self.squared / self.scored) if self.scored else math.nan

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()
