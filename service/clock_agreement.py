"""Holding a running device's batches to its sensors' clock, and when to leave it for another.

A device's clock is the one most of its sensors agree on (``service.sensor_clock``). Once a
pipeline runs on it, each batch is checked against it: one that goes back (``out_of_order``), one
far ahead of every other sensor (``future``) or ahead of their median (``ahead``) is refused and
shown to the sensor's offset watch, which puts a sensor whose clock jumped back on the others'
(``SensorOffsets``). Refused batches also go to the device's restart watch; a new clock replaces
the running one, discarding its calibration, only on wall-time evidence (:func:`may_restart`).
"""

import json
import logging
import time

from service.device_state import DeviceState
from service.messages import ImuBatch
from service.sensor_clock import LEAD_TOLERANCE_S, SensorOffsets

log = logging.getLogger("kneestream.serve")
# A batch further ahead of the device's other sensors than MAX_AHEAD_S, plus what their clock can
# have run since they were last heard at MAX_REPLAY_SPEED (replays run faster than real time), is
# refused as "future": one garbage time stamp must not drag the device's clock (and silence every
# other sensor), but a silence of every sensor (an outage, messages dropped under load) is no fault.
MAX_AHEAD_S = 1.0
MAX_REPLAY_SPEED = 20.0
START_SPAN_S = 0.1  # the sensors' agreement that starts a device's clock ...
RESTART_SPAN_S = 0.5  # ... and that moves a running device to a new one (sensor and wall time)


def off_clock(device: DeviceState, segment: str, batch: ImuBatch, received_s: float) -> str | None:
    """Why a batch does not fit the running clock (``out_of_order``, ``future``, ``ahead``), or None."""
    last_t_s = device.pipeline.last_t_s  # type: ignore[union-attr]
    if batch.t[0] <= last_t_s[segment]:
        return "out_of_order"  # a duplicate, or older than the sensor's newest sample
    others = [t + (received_s - device.heard_s[s]) * MAX_REPLAY_SPEED
              for s, t in last_t_s.items() if s != segment and s in device.heard_s]  # fmt: skip
    if others and batch.t[-1] > max(others) + MAX_AHEAD_S:
        return "future"
    if segment not in device.resyncing:
        # The sensors not heard again since the drops or the silence are no reference: their newest
        # samples are from before the gap, and a sensor back first would be "ahead" of them all.
        heard_again = (
            last_t_s if not device.resyncing else {s: t for s, t in last_t_s.items() if s not in device.resyncing}
        )  # (no copy on the common path: every batch of a running device comes here)
        lead = SensorOffsets.lead_s(segment, batch, heard_again)
        if lead is not None and lead > LEAD_TOLERANCE_S:
            return "ahead"
    return None


def check_resync(device: DeviceState, received_s: float, dropped: int, segments: tuple[str, ...],
                 input_timeout_s: float) -> None:  # fmt: skip
    """After messages dropped (``dropped``: the device's drops so far) or a silence of the device,
    every sensor's next batch is taken as it comes (no "ahead" check), and a sensor is held to
    the others' clock only by those heard again since: they come back one after the other, each
    ahead of the rest, and the first back may send several batches before the next is."""
    if dropped != device.dropped_seen or received_s - device.last_heard_s > input_timeout_s:
        device.resyncing = set(segments)
        device.dropped_seen = dropped


def observe_lead(device: DeviceState, segment: str, batch: ImuBatch) -> None:
    """Show a sensor's batch to its offset watch; a steady lead puts its clock back (counted, logged)."""
    offsets, pipeline = device.offsets, device.pipeline
    assert offsets is not None and pipeline is not None
    lead = offsets.lead_s(segment, batch, pipeline.last_t_s)
    if lead is not None and (offset := offsets.observe(segment, batch, lead)) is not None:
        device.counters["clock_corrections"] += 1
        log.warning(json.dumps({"event": "clock_corrected", "device": device.name, "sensor": segment,
                                "offset_s": offset}))  # fmt: skip


def may_restart(device: DeviceState, agreed: list[tuple[str, ImuBatch]] | None) -> bool:
    """Whether a new clock that most sensors agree on (``device.clock``: for ``RESTART_SPAN_S`` of
    wall time, samples enough for the rate) may replace the running one, discarding its
    calibration: only when the running clock has lost its majority (a hub or replay restarted
    stops sending on the old clock). Forged batches beside a walking wearer never restart it.
    Either way it is logged with the evidence."""
    if agreed is None:
        return False
    since_s = time.perf_counter() - RESTART_SPAN_S
    still = sorted(s for s, heard_s in device.heard_s.items() if heard_s >= since_s)
    evidence = {"device": device.name, "new_clock": device.clock.evidence, "old_clock_sensors_heard": still}
    if len(still) >= device.clock.quorum:
        device.counters["clock_restarts_refused"] += 1
        log.warning(json.dumps({"event": "clock_restart_refused", **evidence}))
        return False
    log.warning(json.dumps({"event": "clock_restart", **evidence}))
    return True
