"""``kneestream serve``: one device's IMU streams from Zenoh in, knee estimates out.

Zenoh delivers messages on its own threads; the callbacks only queue them with their time of
receipt, and one worker thread validates and processes them in arrival order (the filters and the
model keep state). Every rejected message is counted by reason and logged, and never reaches the
output. The protocol's clock starts at the first accepted sample; a calibration refused (someone
moved) is counted and restarts the protocol at the next message, as a query on
``kneestream/<device>/calibrate`` does.
"""

import json
import logging
import queue
import threading
import time
from collections import Counter

import zenoh

from aepm.model import AEPM
from aepm.serving import WindowEstimator
from fusion.thigh import ThighRegressor
from fusion.variance import SourceCalibrations
from imu_pose.calibration import CalibrationError
from service.messages import KneeEstimate, parse_imu_batch
from service.pipeline import DevicePipeline, PipelineSettings
from service.settings import ServeSettings
from service.zenoh_session import open_session

log = logging.getLogger("kneestream.serve")
CALIBRATING_EVERY_S = 0.1  # sensor time between "calibrating" messages


class Daemon:
    def __init__(
        self,
        settings: ServeSettings,
        model: AEPM,
        thigh: ThighRegressor | None = None,
        calibrations: SourceCalibrations | None = None,
    ) -> None:
        self.settings, self.model, self.thigh, self.calibrations = settings, model, thigh, calibrations
        self.estimator = WindowEstimator(model)  # built once: a new calibration reuses it
        self.prefix = f"kneestream/{settings.device}"
        self.counters: Counter[str] = Counter()
        self.pipeline: DevicePipeline | None = None
        self.last_calibrating_t_s = -float("inf")
        self._queue: queue.Queue[tuple[str, bytes, float] | None] = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="kneestream-worker", daemon=True)
        self.session = open_session(settings.mode, settings.listen, settings.connect)
        self._publisher = self.session.declare_publisher(f"{self.prefix}/knee/estimate")
        self._subscriber = self.session.declare_subscriber(f"{self.prefix}/imu/*", self._on_sample)
        self._queryable = self.session.declare_queryable(f"{self.prefix}/status", self._on_status)
        self._calibrate = self.session.declare_queryable(f"{self.prefix}/calibrate", self._on_calibrate)
        self._token = self.session.liveliness().declare_token(f"{self.prefix}/alive")
        self._worker.start()
        started = {"event": "serving", "device": settings.device, "sensors": settings.sensors,
                   "mode": settings.mode, "listen": settings.listen, "connect": settings.connect}  # fmt: skip
        log.info(json.dumps(started))

    def _on_sample(self, sample: zenoh.Sample) -> None:  # on a Zenoh thread
        segment = str(sample.key_expr).rsplit("/", 1)[-1]
        self._queue.put((segment, sample.payload.to_bytes(), time.perf_counter()))

    def _on_status(self, query: zenoh.Query) -> None:
        query.reply(f"{self.prefix}/status", json.dumps(self.status()))

    def _on_calibrate(self, query: zenoh.Query) -> None:
        """A new calibration from the next still T-pose: the protocol restarts at the next message."""
        self._queue.put(("", b"", -1.0))  # in order with the samples before it
        query.reply(f"{self.prefix}/calibrate", json.dumps({"v": 1, "calibration": "restarting"}))

    def status(self) -> dict:
        calibrated = self.pipeline is not None and self.pipeline.front.calibration is not None
        return {
            "v": 1, "device": self.settings.device, "sensors": self.settings.sensors,
            "state": "estimating" if calibrated else ("calibrating" if self.pipeline else "no_input"),
            "counters": dict(self.counters), "queued": self._queue.qsize(),
            "model": self.model.config.as_dict(), "thigh": self.thigh is not None,
            "variance_calibrated": self.calibrations is not None,
        }  # fmt: skip

    def _reject(self, reason: str, detail: str) -> None:
        self.counters[f"rejected_{reason}"] += 1
        log.warning(json.dumps({"event": "rejected", "reason": reason, "detail": detail}))

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            segment, payload, received_s = item
            if received_s < 0:  # a calibration query
                self.pipeline = None
                self.counters["calibrations_requested"] += 1
                continue
            try:
                batch = parse_imu_batch(payload)
            except ValueError as error:
                self._reject(str(error).split(":", 1)[0], str(error))
                continue
            if self.pipeline is None:
                config = self.settings
                # The protocol's clock: the first sample's time on the sample grid (jitter aside,
                # every sensor's first sample then falls on the same instant).
                start_s = round(batch.t[0] * config.imu_rate_hz) / config.imu_rate_hz
                start = PipelineSettings(config.sensors, config.imu_rate_hz, start_s, config.use_mag)
                self.pipeline = DevicePipeline(start, self.model, self.thigh, self.estimator, self.calibrations)
            try:
                estimates = self.pipeline.push(segment, batch)
            except ValueError as error:
                self._reject(str(error).split(":", 1)[0], str(error))
                continue
            except CalibrationError as error:
                self._reject("calibration_refused", str(error))
                self.pipeline = None  # the protocol starts again with the next message
                continue
            self.counters["accepted"] += 1
            if not estimates and self.pipeline.front.calibration is None:
                self._publish_calibrating(batch.t[-1], received_s)
            for estimate in estimates:
                self._publisher.put(estimate.model_dump_json())
                self.counters["published"] += 1

    def _publish_calibrating(self, t_s: float, received_s: float) -> None:
        if t_s - self.last_calibrating_t_s < CALIBRATING_EVERY_S:
            return
        self.last_calibrating_t_s = t_s
        message = KneeEstimate(t=t_s, angle_deg=0.0, var_deg2=1.0e4, aepm=None, thigh=None, status="calibrating",
                               latency_ms=(time.perf_counter() - received_s) * 1e3)  # fmt: skip
        self._publisher.put(message.model_dump_json())

    def close(self) -> None:
        """Finish the queued messages, then undeclare everything and close the session."""
        self._queue.put(None)
        self._worker.join(timeout=5.0)
        for entity in (self._token, self._calibrate, self._queryable, self._subscriber, self._publisher):
            entity.undeclare()
        self.session.close()
        log.info(json.dumps({"event": "stopped", "counters": dict(self.counters)}))
