"""A daemon with a publisher and a subscriber beside it on loopback: fault scenarios end to end.

The fault tests (``tests/test_faults.py``) and ``scripts/fault_recovery.py`` feed a replay's
messages, altered as a fault would alter them, through a real daemon over real Zenoh sessions,
and read the estimates it publishes.
"""

import socket
import time

import zenoh

from aepm.model import AEPM
from fusion.thigh import ThighRegressor
from fusion.variance import SourceCalibrations
from service.daemon import Daemon
from service.messages import KneeEstimate
from service.replay import ReplayMessage
from service.settings import load_settings
from service.zenoh_session import EPHEMERAL_LOOPBACK, open_session

# Replays here outrun real time: what waits in the inbox is not stale.
AS_FAST_AS_POSSIBLE = {"max_queue_age_s": 60.0}


def free_endpoint() -> str:
    """A TCP endpoint on loopback on a port free now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


class LoopbackDaemon:
    """``device``'s daemon, in peer mode on its own port or as a client of the router at ``endpoint``."""

    def __init__(self, model: AEPM, device: str, mode: str = "peer", endpoint: str | None = None,
                 thigh: ThighRegressor | None = None, calibrations: SourceCalibrations | None = None,
                 **settings: object) -> None:  # fmt: skip
        self.device = device
        self.endpoint = endpoint or free_endpoint()
        where = {"listen": [self.endpoint]} if mode == "peer" else {"mode": "client", "connect": [self.endpoint]}
        self.daemon = Daemon(load_settings(device=device, **where, **settings), model, thigh, calibrations)
        self.session = (open_session("peer", [EPHEMERAL_LOOPBACK], [self.endpoint]) if mode == "peer"
                        else open_session("client", [], [self.endpoint]))  # fmt: skip
        self.estimates: list[KneeEstimate] = []
        self.received: list[tuple[float, KneeEstimate]] = []  # with their arrival (perf_counter)
        self.subscriber = self.session.declare_subscriber(f"kneestream/{device}/knee/estimate", self._on_estimate)
        time.sleep(1.0)  # the peers find each other

    def _on_estimate(self, sample: zenoh.Sample) -> None:
        try:
            estimate = KneeEstimate.model_validate_json(sample.payload.to_bytes())
        except ValueError:  # this side's own junk on a wildcard key (kneestream/k1/**) reaches it too
            return
        self.estimates.append(estimate)
        self.received.append((time.perf_counter(), estimate))

    def send(self, messages: list[ReplayMessage], speed: float = 0.0) -> None:
        """Publish the messages as fast as Zenoh takes them (or at ``speed`` times real time), then
        wait until the daemon is done: nothing queued, and its counters (but the heartbeats') still
        for 0.5 s."""
        started, first_s = time.perf_counter(), messages[0].t_s if messages else 0.0
        for message in messages:
            if speed > 0 and (delay := started + (message.t_s - first_s) / speed - time.perf_counter()) > 0:
                time.sleep(delay)
            self.session.put(message.key, message.payload, congestion_control=zenoh.CongestionControl.BLOCK)
        deadline = time.monotonic() + 120
        published, still_since = -1, time.monotonic()  # published: every message and estimate counted
        while time.monotonic() < deadline:
            status = self.daemon.status(self.device)
            count = sum(
                v for k, v in status["counters"].items() if k not in ("published_no_input", "published_calibrating")
            )
            if count != published or status["queued"]:
                published, still_since = count, time.monotonic()
            elif time.monotonic() - still_since >= 0.5 and self.estimates:
                break
            time.sleep(0.05)
        time.sleep(0.2)  # the last estimates reach the subscriber

    def wait_reachable(self, timeout_s: float = 20.0) -> bool:
        """Whether the daemon answers a status query from this side (through a restarted router,
        once both clients have reconnected and declared themselves again)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(r.ok is not None for r in self.session.get(f"kneestream/{self.device}/status", timeout=1.0)):
                return True
            time.sleep(0.1)
        return False

    def close(self) -> dict:
        """Close everything; returns the device's status just before."""
        status = self.daemon.status(self.device)
        self.subscriber.undeclare()
        self.session.close()
        self.daemon.close()
        return status
