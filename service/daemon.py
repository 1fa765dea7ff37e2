"""``kneestream serve``: devices' IMU streams from Zenoh in, knee estimates out.

Zenoh delivers messages on its own threads; the callbacks only put them in a bounded inbox with
their time of arrival (a payload over the size limit is counted and not even read), and one worker
thread validates and processes them in arrival order (the filters and the model keep state).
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
first messages (``service.calibration_store``). A device that was estimating and sends nothing
for ``input_timeout_s`` gets ``no_input`` messages at 10 Hz until it sends again.
"""

import json
import logging
import os
import re
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import torch
import zenoh

from aepm.model import AEPM
from aepm.serving import WindowEstimator
from aepm.windows import MODEL_RATE_HZ
from fusion.calibrated import SourceEstimate as RawEstimate
from fusion.thigh import ThighEstimator, ThighRegressor
from fusion.variance import SourceCalibrations
from imu_pose.calibration import CalibrationError
from imu_pose.presets import PRESETS
from imu_pose.segments import SEGMENTS
from service.calibration_store import CalibrationStore
from service.inbox import Inbound, Inbox
from service.messages import ImuBatch, KneeEstimate, parse_imu_batch
from service.pipeline import (
    DevicePipeline,
    PendingFrame,
    PipelineSettings,
    aepm_samples,
    compile_live_kernels,
    prefixes_wanted,
)
from service.sensor_clock import LEAD_TOLERANCE_S, SensorClockWatch, SensorOffsets
from service.settings import DEVICE_NAME, ServeSettings
from service.zenoh_session import open_session

log = logging.getLogger("kneestream.serve")
CALIBRATING_EVERY_S = 0.1  # sensor time between "calibrating" messages
NO_INPUT_EVERY_S = 0.1  # wall time between "no_input" messages
MEANINGLESS_VAR_DEG2 = 1.0e4  # the variance of a message whose angle means nothing
# A batch further ahead of the device's other sensors than MAX_AHEAD_S, plus what their clock can
# have run since they were last heard at MAX_REPLAY_SPEED (replays run faster than real time), is
# refused as "future": one garbage time stamp must not drag the device's clock (and silence every
# other sensor), but a silence of every sensor (an outage, messages dropped under load) is no fault.
MAX_AHEAD_S = 1.0
MAX_REPLAY_SPEED = 20.0
START_SPAN_S = 0.1  # the sensors' agreement that starts a device's clock ...
RESTART_SPAN_S = 0.5  # ... and that moves a running device to a new one
MAX_MESSAGES_PER_PASS = 256  # bounds how long a frame waits for the messages drained with it
LOG_EVERY_S = 1.0  # at most one log line per rejection reason and device per second


@dataclass
class DeviceState:
    name: str
    clock: SensorClockWatch
    pipeline: DevicePipeline | None = None
    counters: Counter[str] = field(default_factory=Counter)
    last_calibrating_t_s: float = -float("inf")
    last_no_input_s: float = -float("inf")
    last_estimate: KneeEstimate | None = None
    heard_s: dict[str, float] = field(default_factory=dict)  # per sensor, its last accepted batch's arrival
    may_resume: bool = True  # on a kept calibration: at this daemon's first clock only
    kept: DevicePipeline | None = None  # the pipeline whose calibration is kept
    offsets: SensorOffsets | None = None  # per sensor clock corrections, of the current pipeline
    resyncing: set[str] = field(default_factory=set)  # after drops or a silence: not yet heard again
    last_heard_s: float = -float("inf")  # any accepted batch's arrival
    dropped_seen: int = 0  # of the inbox's drops for this device
    logged_s: dict[str, float] = field(default_factory=dict)

    def start_protocol(self, segments: tuple[str, ...]) -> None:
        """No pipeline until the sensors agree on a clock again, then a new calibration protocol,
        never the kept calibration (the wearer asked for a new one, or moved during it)."""
        self.pipeline, self.last_estimate, self.may_resume = None, None, False
        self.clock = SensorClockWatch(segments, START_SPAN_S)

    def state(self, quiet: bool) -> str:
        """``no_input``, ``calibrating``, or the status of the latest estimate (``estimating`` before one)."""
        if self.pipeline is None or quiet:
            return "no_input"
        if self.pipeline.front.calibration is None:
            return "calibrating"
        return "estimating" if self.last_estimate is None else self.last_estimate.status


class Daemon:
    def __init__(
        self,
        settings: ServeSettings,
        model: AEPM,
        thigh: ThighRegressor | None = None,
        calibrations: SourceCalibrations | None = None,
    ) -> None:
        self.settings, self.model, self.thigh, self.calibrations = settings, model, thigh, calibrations
        # The models run in ONNX Runtime, one thread each; torch only exports them, here: one
        # thread, so that no OpenMP team is left spinning against the filters and Zenoh's threads.
        torch.set_num_threads(1)
        self.preset = PRESETS[settings.sensors]
        self.any_device = settings.served == ["*"]
        self.estimator = WindowEstimator(model)  # built once: new calibrations reuse them
        compile_live_kernels()
        self.thigh_estimator = ThighEstimator(thigh) if thigh else None
        self.devices: dict[str, DeviceState] = {}
        self._lock = threading.Lock()  # the worker's state, against status queries
        self.counters: Counter[str] = Counter()  # of messages no device may own
        self._logged_s: dict[str, float] = {}  # when each of those reasons was last logged
        # with magnetometers only: without, each filter's heading starts anywhere
        self.store = (CalibrationStore(settings.state_dir, settings.sensors, settings.calibration_max_age_s)
                      if settings.state_dir and settings.use_mag else None)  # fmt: skip
        self._inbox = Inbox(settings.max_queued_messages, settings.max_queue_age_s)
        self.worker_priority = 0  # the real-time priority the worker runs at (0: none)
        self._worker = threading.Thread(target=self._work, name="kneestream-worker", daemon=True)
        self.session = open_session(settings.mode, settings.listen, settings.connect, settings.zenoh_config)
        self._publishers: dict[str, zenoh.Publisher] = {}
        if not self.any_device:
            for name in settings.served:
                self._device(name)
        keys = ["*"] if self.any_device else settings.served
        self._entities: list = []
        for key in keys:
            self._entities += [
                self.session.declare_subscriber(f"kneestream/{key}/imu/**", self._on_sample),
                self.session.declare_queryable(f"kneestream/{key}/status", self._on_status),
                self.session.declare_queryable(f"kneestream/{key}/calibrate", self._on_calibrate),
            ]
            if key != "*":
                self._entities.append(self.session.liveliness().declare_token(f"kneestream/{key}/alive"))
        self._worker.start()
        started = {"event": "serving", "devices": settings.served, "sensors": settings.sensors,
                   "mode": settings.mode, "listen": settings.listen, "connect": settings.connect}  # fmt: skip
        log.info(json.dumps(started))

    # --- Zenoh's threads: queue and answer, nothing else -----------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        received_s = time.perf_counter()
        _, device, _, segment = str(sample.key_expr).split("/", 3)  # kneestream/<device>/imu/<segment>
        if len(sample.payload) > self.settings.max_payload_bytes:
            self._inbox.put(Inbound("oversized", device, segment, b"", received_s))
        else:
            self._inbox.put(Inbound("imu", device, segment, sample.payload.to_bytes(), received_s))

    def _on_status(self, query: zenoh.Query) -> None:
        device = str(query.key_expr).split("/")[1]
        query.reply(f"kneestream/{device}/status", json.dumps(self.status(device)))

    def _on_calibrate(self, query: zenoh.Query) -> None:
        """A new calibration from the next still T-pose: the protocol restarts at the next message."""
        device = str(query.key_expr).split("/")[1]
        self._inbox.put(Inbound("calibrate", device, "", b"", time.perf_counter()))  # in order with the samples
        query.reply(f"kneestream/{device}/calibrate", json.dumps({"v": 1, "calibration": "restarting"}))

    def status(self, device: str | None = None) -> dict:
        """A device's status (the first served by default); a device not (yet) seen has no input."""
        with self._lock:  # the worker changes what is read here
            name = device or next(iter(self.devices), self.settings.served[0])
            state = self.devices.get(name)
            counters = dict(state.counters) if state else {}
            device_state = state.state(self._quiet(name)) if state else "no_input"
            skipped = state.pipeline.frames_skipped if state and state.pipeline else 0
        if dropped := self._inbox.dropped_of(name):
            counters["dropped_overload"] = counters.get("dropped_overload", 0) + dropped
        return {
            "v": 1, "device": name, "sensors": self.settings.sensors, "state": device_state,
            "counters": counters, "queued": len(self._inbox), "model": self.model.config.as_dict(),
            "thigh": self.thigh is not None, "variance_calibrated": self.calibrations is not None,
            "frames_skipped": skipped, "worker_priority": self.worker_priority,
        }  # fmt: skip

    # --- the worker --------------------------------------------------------------------------------

    def _device(self, name: str) -> DeviceState | None:
        if name not in self.devices:
            if len(self.devices) >= self.settings.max_devices or not _is_device_name(name):
                return None
            self.devices[name] = DeviceState(name, SensorClockWatch(self.preset.segments, START_SPAN_S))
            self._publishers[name] = self.session.declare_publisher(f"kneestream/{name}/knee/estimate")
        return self.devices[name]

    def _stale(self, name: str) -> None:
        if (device := self.devices.get(name)) is not None:
            device.counters["dropped_overload"] += 1
        else:
            self.counters["dropped_overload"] += 1

    def _reject(self, device: DeviceState | None, reason: str, detail: str) -> None:
        counters = device.counters if device else self.counters
        counters[f"rejected_{reason}"] += 1
        logged = device.logged_s if device else self._logged_s
        now = time.monotonic()
        if now - logged.get(reason, -LOG_EVERY_S) >= LOG_EVERY_S:  # a flood must not flood the log
            logged[reason] = now
            name = device.name if device else None
            log.warning(json.dumps({"event": "rejected", "device": name, "reason": reason, "detail": detail[:200]}))

    def _work(self) -> None:
        # Both models run in ONNX Runtime, but torch's thread count is per OpenMP thread: should a
        # torch call reach this thread, one thread, not a team spinning on a core (it once took 73 %).
        torch.set_num_threads(1)
        if self.settings.worker_priority:
            self._raise_priority(self.settings.worker_priority)
        while not self._inbox.closed:
            pending: list[tuple[DeviceState, DevicePipeline, PendingFrame]] = []
            for item in self._inbox.take(NO_INPUT_EVERY_S, MAX_MESSAGES_PER_PASS):
                with self._lock:  # per message: a status query waits for one at most
                    if time.perf_counter() - item.received_s > self.settings.max_queue_age_s:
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
                self._watch_inputs()

    def _raise_priority(self, priority: int) -> None:
        """This thread (the worker) on the real-time scheduler, where the system allows it."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))  # 0: the calling thread
        except (OSError, AttributeError) as error:  # no permission, or no such scheduler (not Linux)
            log.warning(json.dumps({"event": "no_worker_priority", "priority": priority, "reason": str(error)}))
            return
        self.worker_priority = priority

    def _internal_error(self, name: str | None) -> None:
        """An exception no input should cause: the worker must not die of it (a dead worker serves
        nothing while Zenoh goes on queueing), so it is counted, logged with its traceback (at most
        once a second), and the next message is served."""
        device = self.devices.get(name) if name else None
        (device.counters if device else self.counters)["internal_errors"] += 1
        now = time.monotonic()
        if now - self._logged_s.get("internal_error", -LOG_EVERY_S) >= LOG_EVERY_S:
            self._logged_s["internal_error"] = now
            log.exception(json.dumps({"event": "internal_error", "device": name}))

    def _accept(self, item: Inbound) -> list[tuple[DeviceState, DevicePipeline, PendingFrame]]:
        device = self._device(item.device)
        if device is None:
            detail = f"{item.device!r}: no device name, or beyond {self.settings.max_devices} devices"
            self._reject(None, "unknown_device", detail)
            return []
        if item.kind == "calibrate":
            device.start_protocol(self.preset.segments)
            device.counters["calibrations_requested"] += 1
            return []
        if item.kind == "oversized":
            self._reject(device, "oversized", f"over {self.settings.max_payload_bytes} bytes")
            return []
        if item.segment not in SEGMENTS:
            self._reject(device, "unknown_segment", f"{item.segment!r} is no body segment")
            return []
        if item.segment not in self.preset.segments:
            device.counters["ignored_unused_segment"] += 1  # a sensor this preset does without
            return []
        try:
            batch = parse_imu_batch(item.payload)
        except ValueError as error:
            self._reject(device, str(error).split(":", 1)[0], str(error))
            return []
        if device.pipeline is None:  # no clock yet: what the sensors do not agree on is dropped
            watch, discarded = device.clock, device.clock.discarded
            batches = watch.offer(item.segment, batch)
            if watch.discarded > discarded:
                device.counters["rejected_off_clock"] += watch.discarded - discarded
            return self._on_new_clock(device, batches, item.received_s)
        self._check_resync(device, item.received_s)
        batch = device.offsets.corrected(item.segment, batch)  # type: ignore[union-attr]
        if (reason := self._off_clock(device, item.segment, batch, item.received_s)) is not None:
            self._reject(device, reason, f"{item.segment} batch at {batch.t[0]} s")
            if reason == "out_of_order":
                device.offsets.went_back.add(item.segment)  # type: ignore[union-attr]
            self._observe_lead(device, item.segment, batch)
            return self._on_new_clock(device, device.clock.offer(item.segment, batch), item.received_s)
        if item.segment in device.offsets.went_back:  # type: ignore[union-attr]
            self._observe_lead(device, item.segment, batch)  # behind after going back: watched on
        return self._advance(device, item.segment, batch, item.received_s)

    def _check_resync(self, device: DeviceState, received_s: float) -> None:
        """After messages dropped or a silence of the device, every sensor's next batch is taken as
        it comes (no "ahead" check): they come back one after the other, each ahead of the rest."""
        dropped = self._inbox.dropped_of(device.name) + device.counters["dropped_overload"]
        if dropped != device.dropped_seen or received_s - device.last_heard_s > self.settings.input_timeout_s:
            device.resyncing = set(self.preset.segments)
            device.dropped_seen = dropped

    def _observe_lead(self, device: DeviceState, segment: str, batch: ImuBatch) -> None:
        offsets, pipeline = device.offsets, device.pipeline
        assert offsets is not None and pipeline is not None
        lead = offsets.lead_s(segment, batch, pipeline.last_t_s)
        if lead is not None and (offset := offsets.observe(segment, batch, lead)) is not None:
            device.counters["clock_corrections"] += 1
            log.warning(json.dumps({"event": "clock_corrected", "device": device.name, "sensor": segment,
                                    "offset_s": offset}))  # fmt: skip

    def _off_clock(self, device: DeviceState, segment: str, batch: ImuBatch, received_s: float) -> str | None:
        last_t_s = device.pipeline.last_t_s  # type: ignore[union-attr]
        if batch.t[0] <= last_t_s[segment]:
            return "out_of_order"  # a duplicate, or older than the sensor's newest sample
        others = [t + (received_s - device.heard_s[s]) * MAX_REPLAY_SPEED
                  for s, t in last_t_s.items() if s != segment and s in device.heard_s]  # fmt: skip
        if others and batch.t[-1] > max(others) + MAX_AHEAD_S:
            return "future"
        if segment not in device.resyncing:
            lead = SensorOffsets.lead_s(segment, batch, last_t_s)
            if lead is not None and lead > LEAD_TOLERANCE_S:
                return "ahead"
        return None

    def _on_new_clock(self, device: DeviceState, batches: list[tuple[str, ImuBatch]] | None,
                      received_s: float) -> list[tuple[DeviceState, DevicePipeline, PendingFrame]]:  # fmt: skip
        if batches is None:
            return []
        if device.pipeline is not None:  # batches refused on the old clock start the new one
            device.counters["clock_restarts"] += 1
            device.counters["reused_after_clock_restart"] += len(batches)
            log.warning(json.dumps({"event": "clock_restart", "device": device.name, "t": batches[0][1].t[0]}))
        config = self.settings
        # The protocol's clock: the first sample's time on the sample grid (jitter aside, every
        # sensor's first sample then falls on the same instant).
        start_s = round(batches[0][1].t[0] * config.imu_rate_hz) / config.imu_rate_hz
        output_rate_hz = config.imu_rate_hz if config.output_rate == "imu" else MODEL_RATE_HZ
        start = PipelineSettings(
            config.sensors, config.imu_rate_hz, start_s, config.use_mag, output_rate_hz=output_rate_hz
        )
        kept = self.store.load(device.name) if self.store and device.may_resume else None
        if kept is not None:
            device.counters["calibrations_resumed"] += 1
            log.info(json.dumps({"event": "calibration_resumed", "device": device.name}))
        device.may_resume = False
        device.pipeline = DevicePipeline(
            start, self.model, self.thigh_estimator, self.estimator, self.calibrations, kept
        )
        device.kept = device.pipeline if kept is not None else None
        device.last_estimate, device.heard_s, device.last_calibrating_t_s = None, {}, -float("inf")
        device.offsets, device.resyncing = SensorOffsets(config.imu_rate_hz), set()
        device.clock = SensorClockWatch(self.preset.segments, RESTART_SPAN_S)
        pending = []
        for segment, batch in batches:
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
            device.start_protocol(self.preset.segments)  # again, with the next messages
            return []
        except ValueError as error:
            self._reject(device, str(error).split(":", 1)[0], str(error))
            return []
        device.counters["accepted"] += 1
        device.heard_s[segment] = device.last_heard_s = received_s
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
        samples, following = aepm_samples(self.estimator, [frame for _, _, frame in pending])
        thigh_windows = [frame.thigh_window for _, _, frame in pending if frame.thigh_window is not None]
        thighs = iter(self.thigh_estimator.estimate_windows(np.stack(thigh_windows))
                      if self.thigh_estimator and thigh_windows else ())  # fmt: skip
        for k, (device, pipeline, frame) in enumerate(pending):
            aepm = samples.get(k)
            thigh = None if frame.thigh_window is None else RawEstimate(*next(thighs))
            with self._lock:
                estimate = pipeline.finish(frame, aepm, thigh, following.get(k))
                if estimate is None or pipeline is not device.pipeline:
                    continue
                device.counters["published"] += 1
                device.last_estimate = estimate
            self._publishers[device.name].put(estimate.model_dump_json())
        self._prepare_prefixes(list({id(p): p for _, p, _ in pending}.values()))

    def _prepare_prefixes(self, pipelines: list[DevicePipeline]) -> None:
        prefixes = prefixes_wanted(self.estimator, pipelines)  # the model, outside the lock
        with self._lock:
            for pipeline, prefix in prefixes:
                pipeline.set_prefix(prefix)

    def _watch_inputs(self) -> None:
        """``no_input`` for a device that was estimating and has gone quiet (wall time)."""
        now = time.perf_counter()
        for device in self.devices.values():
            last = device.last_estimate
            if last is None or not self._quiet(device.name):
                continue
            if now - device.last_no_input_s >= NO_INPUT_EVERY_S:
                device.last_no_input_s = now
                message = KneeEstimate(t=last.t, angle_deg=last.angle_deg, var_deg2=MEANINGLESS_VAR_DEG2, aepm=None,
                                       thigh=None, status="no_input", latency_ms=0.0)  # fmt: skip
                self._publishers[device.name].put(message.model_dump_json())
                device.counters["published_no_input"] += 1
                if last.status != "no_input":
                    device.last_estimate = message

    def _quiet(self, device: str) -> bool:
        """Whether nothing has arrived for the device (or been queued) for ``input_timeout_s``."""
        return time.perf_counter() - self._inbox.last_arrival_s(device) > self.settings.input_timeout_s

    def _publish_calibrating(self, device: DeviceState, t_s: float, received_s: float) -> None:
        if t_s - device.last_calibrating_t_s < CALIBRATING_EVERY_S:
            return
        device.last_calibrating_t_s = t_s
        message = KneeEstimate(t=t_s, angle_deg=0.0, var_deg2=MEANINGLESS_VAR_DEG2, aepm=None, thigh=None,
                               status="calibrating", latency_ms=(time.perf_counter() - received_s) * 1e3)  # fmt: skip
        self._publishers[device.name].put(message.model_dump_json())

    def close(self) -> None:
        """Finish the queued messages, then undeclare everything and close the session."""
        self._inbox.close()
        self._worker.join(timeout=5.0)
        for entity in (*self._entities, *self._publishers.values()):
            entity.undeclare()
        self.session.close()
        log.info(json.dumps({"event": "stopped", "counters": self.all_counters()}))

    def all_counters(self) -> dict[str, int]:
        """Every device's counters and the daemon's own, summed."""
        with self._lock:
            total = Counter(self.counters)
            for device in self.devices.values():
                total.update(device.counters)
        total["dropped_overload"] += sum(self._inbox.dropped.values())
        return {k: v for k, v in total.items() if v}


def _is_device_name(name: str) -> bool:
    return re.fullmatch(DEVICE_NAME, name) is not None
