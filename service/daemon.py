"""``kneestream serve``: devices' IMU streams from Zenoh in, knee estimates out.

Zenoh delivers messages on its own threads; the callbacks count every message, refuse what no
device may own (a key without a segment, a bad or unserved device name, a payload over the size
limit: ``service.traffic``) and put the rest in a bounded inbox with their time of arrival; one
worker thread validates and processes them in arrival order (the filters and the model keep state).
Every rejected message is counted by reason, per device, and logged (rate-limited), and never
reaches the output. Each pass of the worker runs AEPM once on the windows of every device whose
frames completed, then publishes their estimates.

A device's sensor clock is the one most of its sensors agree on (``service.sensor_clock``): a
pipeline starts on it, with the calibration protocol; a batch off it is refused (``out_of_order``,
``future``, ``ahead``), and if most sensors move to a new clock together (a restarted sensor hub
or replay), the pipeline starts again on that one; one sensor whose clock jumped is shifted back
onto the others' once its offset has held (``SensorOffsets``). A calibration refused (someone moved) is counted and the
protocol restarts with the next messages, as a query on ``kneestream/<device>/calibrate`` does.
With a ``state_dir``, each calibration is kept, and a restarted daemon resumes on it with its
first messages (``service.calibration_store``). A device that was estimating and has had nothing
*accepted* for ``input_timeout_s`` gets ``no_input`` messages at 10 Hz until it sends again
(``service.device_state``: only accepted batches are signs of life), and a device waiting for its
sensors' clock after a new calibration was asked for gets ``calibrating`` at 10 Hz.

A calibration restarts only on an explicit request on the exact key, at most once per
``calibrate_min_interval_s``; a clock restart needs most sensors on the new clock for
``RESTART_SPAN_S`` of wall time with samples enough for the rate, while the old clock has lost
its majority; every batch's time stamps are checked against the IMU rate
(``service.sample_timing``); and after the daemon's process stood still (``service.stall_watch``:
stopped, not merely busy), frames older than ``max_queue_age_s`` are skipped, not published late
(``_stalled``).
"""

import json
import logging
import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict

import numpy as np
import torch
import zenoh

from aepm.ensemble import AEPMEnsemble
from aepm.model import AEPM
from aepm.serving import serving_estimator
from aepm.windows import MODEL_RATE_HZ
from fusion.calibrated import SourceEstimate as RawEstimate
from fusion.thigh import ThighEstimator, ThighRegressor
from fusion.variance import SourceCalibrations, served_left_knee_bias
from imu_pose.calibration import CalibrationError
from imu_pose.presets import PRESETS
from imu_pose.segments import SEGMENTS
from service.calibration_store import CalibrationStore
from service.clock_agreement import (
    RESTART_SPAN_S,
    START_SPAN_S,
    check_resync,
    may_restart,
    observe_lead,
    off_clock,
)
from service.device_state import DeviceState
from service.inbox import Inbound, Inbox
from service.messages import CalibrationEvent, ImuBatch, KneeEstimate, parse_imu_batch
from service.pipeline import (
    DevicePipeline,
    PendingFrame,
    PipelineSettings,
    aepm_samples,
    compile_live_kernels,
    prefixes_wanted,
)
from service.sample_timing import SampleTiming
from service.sensor_clock import SensorClockWatch, SensorOffsets
from service.settings import ServeSettings
from service.stall_watch import StallWatch
from service.traffic import (
    CalibrateRateLimit,
    TrafficCounters,
    calibrate_request_error,
    device_of,
    is_device_name,
    is_wildcard,
    matches,
    parse_imu_key,
)
from service.zenoh_session import open_session

log = logging.getLogger("kneestream.serve")
QueryHandler = Callable[[zenoh.Query, str | None], None]  # a query, and the device its queryable is for (None: "*")
CALIBRATING_EVERY_S = 0.1  # sensor time between "calibrating" messages
NO_INPUT_EVERY_S = 0.1  # wall time between "no_input" messages
MEANINGLESS_VAR_DEG2 = 1.0e4  # the variance of a message whose angle means nothing
ZENOH_HEADROOM_BYTES = 65_536  # Zenoh's limit on a reassembled message: the payload's, plus key and headers
STALL_TICK_S = 0.05  # the stall watch's tick (service.stall_watch)
STALL_RECKONING_S = 2.0  # after a stall, frames are judged by the device's clock for its length and this
MAX_MESSAGES_PER_PASS = 256  # bounds how long a frame waits for the messages drained with it
LOG_EVERY_S = 1.0  # at most one log line per rejection reason and device per second


class Daemon:
    def __init__(
        self,
        settings: ServeSettings,
        model: AEPM | AEPMEnsemble,
        thigh: ThighRegressor | None = None,
        calibrations: SourceCalibrations | None = None,
    ) -> None:
        self.settings, self.model, self.thigh, self.calibrations = settings, model, thigh, calibrations
        self.left_knee_bias = served_left_knee_bias(settings.left_knee_bias, settings.left_knee_bias_tau_s,
                                                    calibrations)  # fmt: skip
        if calibrations is not None and self.left_knee_bias != calibrations.left_knee_bias:
            log.warning(json.dumps({"event": "left_knee_bias_not_as_calibrated",
                                    "served": None if self.left_knee_bias is None else asdict(self.left_knee_bias),
                                    "calibrated": (None if calibrations.left_knee_bias is None
                                                   else asdict(calibrations.left_knee_bias))}))  # fmt: skip
        # The models run in ONNX Runtime, one thread each; torch only exports them, here: one
        # thread, so that no OpenMP team is left spinning against the filters and Zenoh's threads.
        torch.set_num_threads(1)
        self.preset = PRESETS[settings.sensors]
        self.any_device = settings.served == ["*"]
        self.estimator = serving_estimator(model)  # built once: new calibrations reuse them
        compile_live_kernels()
        self.thigh_estimator = ThighEstimator(thigh) if thigh else None
        self.devices: dict[str, DeviceState] = {}
        self._lock = threading.Lock()  # the worker's state, against status queries
        self.counters: Counter[str] = Counter()  # the worker's counts of messages no device may own
        self.traffic = TrafficCounters()  # the Zenoh callbacks' counts
        self._calibrate_limit = CalibrateRateLimit(settings.calibrate_min_interval_s)
        self._log_lock = threading.Lock()  # rate-limited logging, from the callbacks and the worker
        self._logged_s: dict[str, float] = {}  # when each of the daemon's own reasons was last logged
        # with magnetometers only: without, each filter's heading starts anywhere
        self.store = (CalibrationStore(settings.state_dir, settings.sensors, settings.calibration_max_age_s)
                      if settings.state_dir and settings.use_mag else None)  # fmt: skip
        self._inbox = Inbox(settings.max_queued_messages, settings.max_queue_age_s, known=self.devices.__contains__)
        self.worker_priority = 0  # the real-time priority the worker runs at (0: none)
        self._worker = threading.Thread(target=self._work, name="kneestream-worker", daemon=True)
        self.session = open_session(settings.mode, settings.listen, settings.connect, settings.zenoh_config,
                                    max_message_bytes=settings.max_payload_bytes + ZENOH_HEADROOM_BYTES)  # fmt: skip
        self.zid = str(self.session.info.zid())
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._event_publishers: dict[str, zenoh.Publisher] = {}  # calibration events, per device
        self.other_daemons: dict[str, set[str]] = {}  # per device: other daemons serving it (their Zenoh ids)
        if not self.any_device:
            for name in settings.served:
                self._add_device(name)
        self._entities: list = []
        for key in ["*"] if self.any_device else settings.served:
            served = None if key == "*" else key
            self._entities += [
                self.session.declare_subscriber(f"kneestream/{key}/imu/**", self._on_sample),
                self.session.declare_queryable(f"kneestream/{key}/status",
                                               lambda q, served=served: self._answer(q, self._on_status, served)),
                self.session.declare_queryable(f"kneestream/{key}/calibrate",
                                               lambda q, served=served: self._answer(q, self._on_calibrate, served)),
                # a readiness sign for replays and controllers; "*" stands for any device
                self.session.liveliness().declare_token(f"kneestream/{key}/alive"),
                # and this daemon's own, by which two daemons serving one device see each other
                self.session.liveliness().declare_token(f"kneestream/{key}/daemon/{self.zid}"),
                self.session.liveliness().declare_subscriber(f"kneestream/{key}/daemon/*", self._on_daemon,
                                                             history=True),
            ]  # fmt: skip
        # A stop of half the queue age is a stall: what Zenoh held meanwhile is at most that late.
        stall_s = settings.max_queue_age_s / 2
        self._stall_watch = StallWatch(stall_s, self._stalled, tick_s=min(STALL_TICK_S, stall_s / 2))
        self._worker.start()
        started = {"event": "serving", "devices": settings.served, "sensors": settings.sensors,
                   "mode": settings.mode, "listen": settings.listen, "connect": settings.connect}  # fmt: skip
        log.info(json.dumps(started))

    # --- Zenoh's threads: count, refuse what no device may own, queue, answer ----------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            received_s = time.perf_counter()
            self.traffic.count(None, "received")
            key = str(sample.key_expr)
            parsed = parse_imu_key(key)
            if parsed is None:  # kneestream/k1/imu, a put on kneestream/**: no sensor's
                self._refuse(None, "bad_key", f"{key[:80]!r} is no kneestream/<device>/imu/<segment> key")
                return
            device, segment = parsed
            if device not in self.devices:  # only with "*": a device not (yet) served
                if not is_device_name(device):
                    self._refuse(None, "bad_device_name", f"{device[:80]!r}: letters, digits, _ and -, up to 64")
                    return
                if len(self.devices) >= self.settings.max_devices:
                    self._refuse(None, "unknown_device", self._no_slot(device))
                    return
            if len(sample.payload) > self.settings.max_payload_bytes:  # not even read
                owner = device if device in self.devices else None
                self._refuse(owner, "oversized", f"over {self.settings.max_payload_bytes} bytes")
                return
            self._inbox.put(Inbound("imu", device, segment, sample.payload.to_bytes(), received_s))
        except Exception:  # a defect: counted and logged, and Zenoh's thread goes on
            self._internal_error(None)

    def _no_slot(self, device: str) -> str:
        return f"{device!r}: every one of {self.settings.max_devices} device slots is taken"

    def _refuse(self, device: str | None, reason: str, detail: str) -> None:
        """A message refused on arrival (Zenoh's threads), counted on its device or the daemon's."""
        self.traffic.count(device, f"rejected_{reason}")
        self._log_rejection(device, reason, detail, self._logged_s)

    def _answer(self, query: zenoh.Query, handler: QueryHandler, served: str | None) -> None:
        try:
            handler(query, served)
        except Exception:
            self._internal_error(None)

    def _on_status(self, query: zenoh.Query, served: str | None) -> None:
        """A status query on an exact key answers for that device; a wildcard query (discovery:
        ``kneestream/*/status``, ``kneestream/**``) for every real device it covers, and only them."""
        key = str(query.key_expr)
        self.traffic.count(None, "queries_status")
        if not is_wildcard(key):
            name = device_of(key, "status")
            if name is not None and (served is None or name == served):
                query.reply(key, json.dumps(self.status(name)))
            return
        names = [served] if served is not None else list(self.devices)
        for name in names:
            if matches(f"kneestream/{name}/status", key):
                query.reply(f"kneestream/{name}/status", json.dumps(self.status(name)))

    def _on_calibrate(self, query: zenoh.Query, served: str | None) -> None:
        """A new calibration from the next still T-pose, on an explicit request on the exact key
        only (``?request=calibrate`` or the payload ``{"v": 1, "request": "calibrate"}``), at most
        once per ``calibrate_min_interval_s``: the protocol restarts at the next message."""
        key = str(query.key_expr)
        name = device_of(key, "calibrate")
        if name is None or (served is not None and name != served):
            self.traffic.count(None, "calibrate_refused_wildcard")  # a discovery query: no effect, no answer
            return
        if name not in self.devices:
            self.traffic.count(None, "calibrate_refused_unknown_device")
            query.reply_err(json.dumps({"v": 1, "calibration": "refused", "reason": "unknown_device"}))
            return
        payload = query.payload.to_bytes() if query.payload is not None else None
        reason = calibrate_request_error(str(query.parameters), payload)
        if reason is None and not self._calibrate_limit.allow(name, time.perf_counter()):
            reason = "rate_limited"
        if reason is not None:
            self.traffic.count(name, f"calibrate_refused_{reason}")
            query.reply_err(json.dumps({"v": 1, "calibration": "refused", "reason": reason}))
            return
        self._inbox.put(Inbound("calibrate", name, "", b"", time.perf_counter()))  # in order with the samples
        query.reply(key, json.dumps({"v": 1, "calibration": "restarting"}))

    def _on_daemon(self, sample: zenoh.Sample) -> None:
        """Another daemon's token on a device this one serves: both say so in their status."""
        try:
            _, device, _, zid = str(sample.key_expr).split("/", 3)
            if zid == self.zid:
                return
            with self._lock:
                others = self.other_daemons.setdefault(device, set())
                if sample.kind == zenoh.SampleKind.PUT:
                    others.add(zid)
                else:
                    others.discard(zid)
            if sample.kind == zenoh.SampleKind.PUT:
                log.warning(json.dumps({"event": "duplicate_daemon", "device": device, "other": zid,
                                        "this": self.zid}))  # fmt: skip
        except Exception:
            self._internal_error(None)

    def status(self, device: str | None = None) -> dict:
        """A device's status (the first served by default); a device not (yet) seen has no input."""
        now = time.perf_counter()
        with self._lock:  # the worker changes what is read here
            name = device or next(iter(self.devices), self.settings.served[0])
            state = self.devices.get(name)
            counters = Counter(state.counters) if state else Counter()
            timeout_s = self.settings.input_timeout_s
            device_state = state.state(self.preset.segments, now, timeout_s) if state else "no_input"
            pipeline = state.pipeline if state else None
            skipped = counters["frames_skipped_late"] + (pipeline.frames_skipped if pipeline else 0)
            held = state.clock.n_batches if state and state.pipeline is None else 0
            others = sorted(self.other_daemons.get(name, set()) | self.other_daemons.get("*", set()))
            inputs = _sensor_inputs(state, self.preset.segments, now) if state else {}
            daemon_counts = self.counters + Counter(self.traffic.of(None))
        counters.update(self.traffic.of(name) if state else {})
        if dropped := self._inbox.dropped_of(name):
            counters["dropped_overload"] += dropped
        if held:
            counters["held_off_clock"] = held
        status = {
            "v": 1, "device": name, "sensors": self.settings.sensors, "state": device_state,
            "calibration_protocol": self.settings.protocol_of(name), "use_mag": self.settings.use_mag,
            "counters": dict(counters), "queued": len(self._inbox), "model": self.model.config.as_dict(),
            "thigh": self.thigh is not None, "variance_calibrated": self.calibrations is not None,
            "left_knee_bias": None if self.left_knee_bias is None else asdict(self.left_knee_bias),
            "frames_skipped": skipped, "worker_priority": self.worker_priority, "sensor_inputs": inputs,
            "daemon": {"zid": self.zid, "other_daemons": others,
                       "counters": dict(daemon_counts),
                       "devices": {"used": len(self.devices), "max": self.settings.max_devices}},
        }  # fmt: skip
        if others:
            status["warning"] = f"{len(others)} other daemon(s) serve this device: estimates come from each"
        return status

    # --- the worker --------------------------------------------------------------------------------

    def _add_device(self, name: str) -> DeviceState:
        rate_hz = self.settings.imu_rate_hz
        device = DeviceState(name, SensorClockWatch(self.preset.segments, START_SPAN_S, rate_hz), SampleTiming(rate_hz))
        self.traffic.add_device(name)
        self._publishers[name] = self.session.declare_publisher(f"kneestream/{name}/knee/estimate")
        self._event_publishers[name] = self.session.declare_publisher(f"kneestream/{name}/calibration")
        self.devices[name] = device
        return device

    def _release_device(self, name: str) -> None:
        """A device of "*" silent for ``device_release_s``: its slot, publisher and state go; its
        counts stay in the daemon's totals."""
        device = self.devices.pop(name)
        self.counters.update(device.counters)
        if device.pipeline is None:  # batches it sent that never agreed on a clock: off it, for good
            self.counters["rejected_off_clock"] += device.clock.n_batches
        self.traffic.release_device(name)
        self._inbox.release(name)
        self._calibrate_limit.forget(name)
        self._publishers.pop(name).undeclare()
        self._event_publishers.pop(name).undeclare()
        log.info(json.dumps({"event": "device_released", "device": name}))

    def _stale(self, name: str) -> None:
        if (device := self.devices.get(name)) is not None:
            device.counters["dropped_overload"] += 1
        else:
            self.counters["dropped_overload"] += 1

    def _log_rejection(self, device: str | None, reason: str, detail: str, logged: dict[str, float]) -> None:
        now = time.monotonic()
        with self._log_lock:
            if now - logged.get(reason, -LOG_EVERY_S) < LOG_EVERY_S:  # a flood must not flood the log
                return
            logged[reason] = now
        log.warning(json.dumps({"event": "rejected", "device": device, "reason": reason, "detail": detail[:200]}))

    def _reject(self, device: DeviceState | None, reason: str, detail: str) -> None:
        (device.counters if device else self.counters)[f"rejected_{reason}"] += 1
        logged = device.logged_s if device else self._logged_s
        self._log_rejection(device.name if device else None, reason, detail, logged)

    def _work(self) -> None:
        # Both models run in ONNX Runtime, but torch's thread count is per OpenMP thread: should a
        # torch call reach this thread, one thread, not a team spinning on a core (it once took 73 %).
        torch.set_num_threads(1)
        if self.settings.worker_priority:
            self._raise_priority(self.settings.worker_priority)
        max_age_s = self.settings.max_queue_age_s
        while not self._inbox.closed:
            pending: list[tuple[DeviceState, DevicePipeline, PendingFrame]] = []
            items = self._inbox.take(NO_INPUT_EVERY_S, MAX_MESSAGES_PER_PASS)
            self._stall_watch.check()  # the process may have stood still since: known before these are judged
            for item in items:
                with self._lock:  # per message: a status query waits for one at most
                    if time.perf_counter() - item.received_s > max_age_s:
                        self._stale(item.device)  # it waited in this pass: as in the inbox, dropped
                        continue
                    try:
                        pending += self._accept(item)
                    except Exception:  # a defect, not bad input: logged and counted; the worker goes on
                        self._internal_error(item.device)
            try:
                self._estimate(pending)
            except Exception:
                self._internal_error(None)
            with self._lock:
                try:
                    self._watch_inputs()
                except Exception:
                    self._internal_error(None)

    def _raise_priority(self, priority: int) -> None:
        """This thread (the worker) on the real-time scheduler, where the system allows it."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: the calling thread
        except (OSError, AttributeError) as error:  # no permission, or no such scheduler (not Linux)
            log.warning(json.dumps({"event": "no_worker_priority", "priority": priority, "reason": str(error)}))
            return
        self.worker_priority = priority

    def _internal_error(self, name: str | None) -> None:
        """An exception no input should cause: the worker (or a Zenoh callback) must not die of it
        (a dead worker serves nothing while Zenoh goes on queueing), so it is counted, logged with
        its traceback (at most once a second), and the next message is served."""
        device = self.devices.get(name) if name else None
        if device is not None:
            device.counters["internal_errors"] += 1
        else:
            self.traffic.count(None, "internal_errors")
        now = time.monotonic()
        with self._log_lock:
            if now - self._logged_s.get("internal_error", -LOG_EVERY_S) < LOG_EVERY_S:
                return
            self._logged_s["internal_error"] = now
        log.exception(json.dumps({"event": "internal_error", "device": name}))

    def _stalled(self, stalled_from_s: float, resumed_s: float) -> None:
        """The process stood still from ``stalled_from_s`` to ``resumed_s`` (wall): what Zenoh held
        meanwhile arrives at once, stamped as fresh. Until that backlog is worked off, each
        device's frames are judged by its own clock as it ran before (``DeviceState.stall_anchor``):
        those over ``max_queue_age_s`` late are skipped and counted, never published."""
        with self._lock:
            for device in self.devices.values():
                if device.stall_anchor is None:  # a stall within a stall: the first one's clock holds
                    device.stall_anchor = device.flow.present_after_stall(stalled_from_s)
                # the backlog of a stall holds its length of samples: worked off well within this
                device.stall_reckoning_until_s = resumed_s + (resumed_s - stalled_from_s) + STALL_RECKONING_S
        log.warning(json.dumps({"event": "stalled", "seconds": round(resumed_s - stalled_from_s, 3)}))

    def _accept(self, item: Inbound) -> list[tuple[DeviceState, DevicePipeline, PendingFrame]]:
        device = self.devices.get(item.device)
        if item.kind == "calibrate":
            if device is not None:
                device.start_protocol(self.preset.segments, self.settings.imu_rate_hz, START_SPAN_S)
                device.counters["calibrations_requested"] += 1
                self._calibration_event(device, "requested", device.last_published_t_s)
            return []
        if item.segment not in SEGMENTS:
            self._reject(device, "unknown_segment", f"{item.segment!r} is no body segment")
            return []
        if item.segment not in self.preset.segments:
            # a sensor the preset does without
            (device.counters if device else self.counters)["ignored_unused_segment"] += 1
            return []
        try:
            batch = parse_imu_batch(item.payload)
        except ValueError as error:
            self._reject(device, str(error).split(":", 1)[0], str(error))
            return []
        if device is None:  # "*": a slot is taken by a valid batch of a sensor the preset uses, no less
            if (wrong := SampleTiming(self.settings.imu_rate_hz).check(item.segment, batch.t)) is not None:
                self._reject(None, "wrong_rate", f"{item.device!r} {item.segment}: {wrong}")  # no slot for it
                return []
            if len(self.devices) >= self.settings.max_devices:
                self._reject(None, "unknown_device", self._no_slot(item.device))
                return []
            device = self._add_device(item.device)
        if (wrong := device.timing.check(item.segment, batch.t)) is not None:
            self._reject(device, "wrong_rate", f"{item.segment}: {wrong}")
            if item.segment not in device.wrong_rate_warned:  # once per sensor: the cause, in plain words
                device.wrong_rate_warned.add(item.segment)
                log.warning(json.dumps({"event": "wrong_rate", "device": device.name, "sensor": item.segment,
                                        "detail": wrong, "imu_rate_hz": self.settings.imu_rate_hz,
                                        "note": "no resampling: set imu_rate_hz to the suit's rate"}))  # fmt: skip
            return []
        if device.pipeline is None:  # no clock yet: what the sensors do not agree on is dropped
            watch, discarded = device.clock, device.clock.discarded
            device.timing.accepted(item.segment, batch.t)
            device.last_offered_s = item.received_s
            batches = watch.offer(item.segment, batch, item.received_s)
            if watch.discarded > discarded:
                device.counters["rejected_off_clock"] += watch.discarded - discarded
            return self._on_new_clock(device, batches, item.received_s)
        # The drops behind this message (those of newer messages, counted while this pass runs, come
        # after it: a resync begun on them would be spent on the batches before the gap).
        dropped = self._inbox.dropped_before_taken_of(device.name) + device.counters["dropped_overload"]
        check_resync(device, item.received_s, dropped, self.preset.segments, self.settings.input_timeout_s)
        batch = device.offsets.corrected(item.segment, batch)  # type: ignore[union-attr]
        if (reason := off_clock(device, item.segment, batch, item.received_s)) is not None:
            self._reject(device, reason, f"{item.segment} batch at {batch.t[0]} s")
            if reason == "out_of_order":
                device.offsets.went_back.add(item.segment)  # type: ignore[union-attr]
            observe_lead(device, item.segment, batch)
            agreed = device.clock.offer(item.segment, batch, item.received_s)
            return self._on_new_clock(device, agreed, item.received_s) if may_restart(device, agreed) else []
        if item.segment in device.offsets.went_back:  # type: ignore[union-attr]
            observe_lead(device, item.segment, batch)  # behind after going back: watched on
        return self._advance(device, item.segment, batch, item.received_s)

    def _on_new_clock(self, device: DeviceState, batches: list[tuple[str, ImuBatch]] | None,
                      received_s: float) -> list[tuple[DeviceState, DevicePipeline, PendingFrame]]:  # fmt: skip
        if batches is None:
            return []
        if device.pipeline is not None:  # batches refused on the old clock start the new one
            device.counters["clock_restarts"] += 1
            device.counters["reused_after_clock_restart"] += len(batches)
        config = self.settings
        # The protocol's clock: the first sample's time on the sample grid (jitter aside, every
        # sensor's first sample then falls on the same instant).
        start_s = round(batches[0][1].t[0] * config.imu_rate_hz) / config.imu_rate_hz
        output_rate_hz = config.imu_rate_hz if config.output_rate == "imu" else MODEL_RATE_HZ
        start = PipelineSettings(
            config.sensors,
            config.imu_rate_hz,
            start_s,
            config.protocol_of(device.name),
            config.use_mag,
            output_rate_hz=output_rate_hz,
            left_knee_bias=self.left_knee_bias,
        )
        kept = self.store.load(device.name) if self.store and device.may_resume else None
        if kept is not None:
            device.counters["calibrations_resumed"] += 1
            log.info(json.dumps({"event": "calibration_resumed", "device": device.name}))
        device.may_resume = False
        self._calibration_event(device, "resumed" if kept is not None else "started", start_s)
        device.pipeline = DevicePipeline(
            start, self.model, self.thigh_estimator, self.estimator, self.calibrations, kept
        )
        device.kept = device.pipeline if kept is not None else None
        device.last_estimate, device.heard_s, device.last_calibrating_t_s = None, {}, -math.inf
        device.offsets, device.resyncing = SensorOffsets(config.imu_rate_hz), set()
        device.flow.points.clear()
        device.stall_anchor = None
        # A running device moves to another clock only on wall-time evidence (``clock_agreement.may_restart``).
        device.clock = SensorClockWatch(self.preset.segments, RESTART_SPAN_S, config.imu_rate_hz, RESTART_SPAN_S)
        pending = []
        for k, (segment, batch) in enumerate(batches):
            if device.pipeline is None:
                # An earlier batch's calibration was refused (``_advance``): the rest of the batches
                # handed on with it were part of it, and the protocol starts again with the next messages.
                device.counters["rejected_calibration_refused"] += len(batches) - k
                break
            pending += self._advance(device, segment, batch, received_s)
        return pending

    def _advance(self, device: DeviceState, segment: str, batch: ImuBatch,
                 received_s: float) -> list[tuple[DeviceState, DevicePipeline, PendingFrame]]:  # fmt: skip
        pipeline = device.pipeline
        assert pipeline is not None
        try:
            frames = pipeline.advance(segment, batch, received_s)
        except CalibrationError as error:  # a ValueError too: first
            self._reject(device, "calibration_refused", str(error))
            self._calibration_event(device, "refused", batch.t[-1], str(error))
            # again, with the next messages
            device.start_protocol(self.preset.segments, self.settings.imu_rate_hz, START_SPAN_S)
            return []
        except ValueError as error:
            self._reject(device, str(error).split(":", 1)[0], str(error))
            return []
        device.counters["accepted"] += 1
        device.heard_s[segment] = device.last_heard_s = received_s
        device.samples_accepted[segment] += len(batch.t)
        if pipeline.front.calibration is not None and device.calibration_told is not pipeline:
            device.calibration_told = pipeline
            self._calibration_event(device, "calibrated", batch.t[-1])
        device.timing.accepted(segment, batch.t)
        device.flow.add(received_s, batch.t[-1])
        device.resyncing.discard(segment)
        if self.store and pipeline.front.calibration is not None and device.kept is not pipeline:
            self.store.save(device.name, pipeline.front.calibration)
            device.kept = pipeline
        if not frames and pipeline.front.calibration is None:
            self._publish_calibrating(device, batch.t[-1], received_s)
        return [(device, pipeline, frame) for frame in frames]

    def _estimate(self, pending: list[tuple[DeviceState, DevicePipeline, PendingFrame]]) -> None:
        """AEPM and the thigh estimator once on every window of the pass, then each frame's fusion
        and publication in order; then AEPM's work on the next windows' first frames, so that the
        next frame, when it comes, waits for its own part alone. (The model in a thread of its own,
        overlapping the next pass's filters, was slower: 12 against 9 ms p99 for one device, 40
        against 25 for two; the hand-over and the interpreter lock cost more than the overlap gave.)"""
        samples, following = aepm_samples(
            self.estimator, [frame for _, _, frame in pending], [id(pipeline) for _, pipeline, _ in pending]
        )
        thigh_windows = [frame.thigh_window for _, _, frame in pending if frame.thigh_window is not None]
        thighs = iter(self.thigh_estimator.estimate_windows(np.stack(thigh_windows))
                      if self.thigh_estimator and thigh_windows else ())  # fmt: skip
        timeout_s, max_age_s = self.settings.input_timeout_s, self.settings.max_queue_age_s
        self._stall_watch.check()  # a stop during the model's run: its frames judged as a stall's
        for k, (device, pipeline, frame) in enumerate(pending):
            aepm = samples.get(k)
            thigh = None if frame.thigh_window is None else RawEstimate(*next(thighs))
            with self._lock:
                now = time.perf_counter()
                if now - frame.received_s > max_age_s or device.late_after_stall(frame.t_s, now, max_age_s):
                    device.counters["frames_skipped_late"] += 1  # late is wrong: never published, even as ok
                    pipeline.hand_on(frame, following.get(k))  # the stream goes on past it
                    continue
                estimate = pipeline.finish(frame, aepm, thigh, following.get(k))
                if estimate is None or pipeline is not device.pipeline:
                    continue
                if estimate.latency_ms > 1e3 * max_age_s:  # it came late in the fusion: the stamp it carries decides
                    device.counters["frames_skipped_late"] += 1
                    continue
                if estimate.status == "ok" and not device.all_heard_since(
                    self.preset.segments, frame.received_s - timeout_s
                ):
                    estimate = estimate.model_copy(update={"status": "degraded"})  # a sensor not heard of late
                    device.counters["downgraded_stale_sensor"] += 1
                payload = estimate.model_dump_json()
                # Once more, just before it goes: a stop (SIGSTOP, a swapped-out page) during the
                # fusion above would otherwise send a fresh-looking estimate seconds late.
                if time.perf_counter() - frame.received_s > max_age_s:
                    device.counters["frames_skipped_late"] += 1
                    continue
                device.counters["published"] += 1
                device.last_estimate, device.last_published_t_s, device.announced = estimate, estimate.t, True
            self._publishers[device.name].put(payload)
        self._prepare_prefixes(list({id(p): p for _, p, _ in pending}.values()))

    def _prepare_prefixes(self, pipelines: list[DevicePipeline]) -> None:
        prefixes = prefixes_wanted(self.estimator, pipelines)  # the model, outside the lock
        with self._lock:
            for pipeline, prefix in prefixes:
                pipeline.set_prefix(prefix)

    def _watch_inputs(self) -> None:
        """Heartbeats at 10 Hz (wall time) for a device that has published before: ``no_input`` while
        nothing of it is accepted, ``calibrating`` while it waits for its sensors' clock (after a
        calibration was asked for); and with "*", the slots of devices silent for ``device_release_s``."""
        now = time.perf_counter()
        timeout_s = self.settings.input_timeout_s
        for device in list(self.devices.values()):
            if self.any_device and now - device.active_s() > self.settings.device_release_s:
                self._release_device(device.name)
                continue
            if not device.announced:
                continue
            last = device.last_estimate
            if device.quiet(now, timeout_s):
                if now - device.last_no_input_s >= NO_INPUT_EVERY_S:
                    device.last_no_input_s = now
                    t_s, angle_deg = (last.t, last.angle_deg) if last else (device.last_published_t_s, 0.0)
                    self._heartbeat(device, "no_input", t_s, angle_deg)
                    device.counters["published_no_input"] += 1
            elif device.pipeline is None and now - device.last_calibrating_s >= CALIBRATING_EVERY_S:
                device.last_calibrating_s = now
                self._heartbeat(device, "calibrating", device.last_published_t_s, 0.0)
                device.counters["published_calibrating"] += 1

    def _heartbeat(self, device: DeviceState, status: str, t_s: float, angle_deg: float) -> None:
        message = KneeEstimate(t=t_s, angle_deg=angle_deg, var_deg2=MEANINGLESS_VAR_DEG2, aepm=None, thigh=None,
                               status=status, latency_ms=0.0)  # fmt: skip
        self._publishers[device.name].put(message.model_dump_json())
        if status == "no_input" and device.last_estimate is not None:
            device.last_estimate = message

    def _publish_calibrating(self, device: DeviceState, t_s: float, received_s: float) -> None:
        if t_s - device.last_calibrating_t_s < CALIBRATING_EVERY_S:
            return
        device.last_calibrating_t_s = t_s
        device.last_calibrating_s, device.last_published_t_s, device.announced = time.perf_counter(), t_s, True
        message = KneeEstimate(t=t_s, angle_deg=0.0, var_deg2=MEANINGLESS_VAR_DEG2, aepm=None, thigh=None,
                               status="calibrating", latency_ms=(time.perf_counter() - received_s) * 1e3)  # fmt: skip
        self._publishers[device.name].put(message.model_dump_json())

    def _calibration_event(self, device: DeviceState, event: str, t_s: float, detail: str | None = None) -> None:
        """A change of the device's calibration, on ``kneestream/<device>/calibration`` (rare: off the
        per-frame path)."""
        message = CalibrationEvent(t=t_s, event=event, detail=detail)  # type: ignore[arg-type]
        self._event_publishers[device.name].put(message.model_dump_json())

    def close(self) -> None:
        """Finish the queued messages, then undeclare everything and close the session."""
        self._inbox.close()
        self._worker.join(timeout=5.0)
        self._stall_watch.close()
        for entity in (*self._entities, *self._publishers.values(), *self._event_publishers.values()):
            entity.undeclare()
        self.session.close()
        log.info(json.dumps({"event": "stopped", "counters": self.all_counters()}))

    def all_counters(self) -> dict[str, int]:
        """Every device's counters and the daemon's own (the worker's and the callbacks'), summed;
        with ``queued`` and ``held_off_clock``, what waits: ``service.traffic.messages_accounted``."""
        with self._lock:
            total = Counter(self.counters)
            for device in self.devices.values():
                total.update(device.counters)
                if device.pipeline is None:
                    total["held_off_clock"] += device.clock.n_batches
        total.update(self.traffic.total())
        total["dropped_overload"] += sum(self._inbox.dropped.values())
        total["queued"] += len(self._inbox)
        return {k: v for k, v in total.items() if v}


def _sensor_inputs(device: DeviceState, segments: tuple[str, ...], now_s: float) -> dict[str, dict]:
    """Per sensor of the preset: seconds since its last accepted batch (None: not heard on this
    clock) and its samples accepted so far, whose change over time is its rate."""
    return {
        segment: {
            "age_s": round(now_s - device.heard_s[segment], 4) if segment in device.heard_s else None,
            "samples": device.samples_accepted[segment],
        }
        for segment in segments
    }
