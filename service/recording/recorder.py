"""``kneestream record`` and ``serve --record``: every message on a device's keys, into MCAP.

Zenoh's callbacks only stamp each message with its arrival and queue it; a writer thread of its
own encodes and writes (``SessionFile``), so a daemon that records in its own process does no
file work on its threads. Status answers are asked for once a second (``kneestream/<device>/status``)
and recorded beside the rest. Calibration events come on ``kneestream/<device>/calibration``.

A recording that cannot be written (a full disk, a folder that is none or not writable) is logged
in one line and stops for that device; what serves the device goes on.
"""

import contextlib
import json
import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import zenoh

from service.recording.session_file import Rotation, SessionFile

log = logging.getLogger("kneestream.record")
FLUSH_EVERY_S = 0.5  # chunks closed and synced at least this often: a crash loses at most this much
STATUS_EVERY_S = 1.0
MAX_QUEUED = 200_000  # messages waiting for the writer at most (about 40 s of 8 devices)


@dataclass(frozen=True)
class Destination:
    """Where a device's recording goes: a file (``out``) for one device, or a folder with one file
    per device and session, ``<device>-<UTC start>.mcap``."""

    out: Path | None = None
    folder: Path | None = None

    def first_file(self, device: str) -> Path:
        if self.out is not None:
            return self.out
        assert self.folder is not None
        return self.folder / f"{device}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.mcap"


class Recorder:
    """Records ``devices`` ("*": any that sends) from ``session`` until :meth:`close`."""

    def __init__(self, session: zenoh.Session, devices: list[str], destination: Destination,
                 rotation: Rotation | None = None) -> None:  # fmt: skip
        self.session, self.destination, self.rotation = session, destination, rotation or Rotation()
        self.devices = devices
        self.files: dict[str, SessionFile] = {}
        self.failed: dict[str, str] = {}  # device: the error that stopped its recording
        self.counters: Counter[str] = Counter()
        self._queue: queue.Queue[tuple[str, bytes, int] | None] = queue.Queue(MAX_QUEUED)
        self._stop = threading.Event()
        if destination.folder is not None:
            try:
                destination.folder.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                self._fail("*", error)
        self._writer = threading.Thread(target=self._write_all, name="kneestream-recorder", daemon=True)
        self._writer.start()
        self._subscribers = [session.declare_subscriber(f"kneestream/{d}/**", self._on_sample) for d in devices]
        self._poller = threading.Thread(target=self._poll_status, name="kneestream-recorder-status", daemon=True)
        self._poller.start()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._enqueue(str(sample.key_expr), sample.payload.to_bytes())

    def _enqueue(self, key: str, payload: bytes) -> None:
        try:
            self._queue.put_nowait((key, payload, time.time_ns()))
        except queue.Full:  # the disk cannot keep up: what does not fit is lost, and counted
            self.counters["dropped_queue_full"] += 1

    def _poll_status(self) -> None:
        while not self._stop.wait(STATUS_EVERY_S):
            for device in self.devices:
                try:
                    replies = self.session.get(f"kneestream/{device}/status", timeout=STATUS_EVERY_S)
                    for reply in replies:
                        if reply.ok is not None:
                            self._enqueue(str(reply.ok.key_expr), reply.ok.payload.to_bytes())
                except zenoh.ZError:  # the session is closing
                    return

    def _write_all(self) -> None:
        flushed = time.monotonic()
        while True:
            try:
                item = self._queue.get(timeout=FLUSH_EVERY_S / 2)
            except queue.Empty:
                item = ()  # type: ignore[assignment]
            if item is None:
                break
            if item:
                self._write(*item)
            if time.monotonic() - flushed >= FLUSH_EVERY_S:
                self._flush_all()
                flushed = time.monotonic()
        self._flush_all()
        for device, file in list(self.files.items()):
            self._guarded(device, file.close)

    def _write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        device = key.split("/")[1] if key.count("/") >= 2 else ""
        if device in self.failed or "*" in self.failed or not device:
            return
        file = self.files.get(device)
        if file is None:
            try:
                file = self.files[device] = SessionFile(self.destination.first_file(device), self.rotation)
            except OSError as error:
                self._fail(device, error)
                return
            log.info(json.dumps({"event": "recording", "device": device, "file": str(file.first)}))
        self._guarded(device, lambda: file.write(key, payload, log_time_ns))
        self.counters["recorded"] += 1

    def _flush_all(self) -> None:
        for device, file in list(self.files.items()):
            self._guarded(device, file.flush)

    def _guarded(self, device: str, action: Callable[[], None]) -> None:
        try:
            action()
        except OSError as error:
            self._fail(device, error)
            file = self.files.pop(device, None)
            if file is not None:
                with contextlib.suppress(OSError):  # already told: the file is as far as it got
                    file.close()

    def _fail(self, device: str, error: OSError) -> None:
        if device in self.failed:
            return
        self.failed[device] = f"{error.strerror or error}: {error.filename or ''}".rstrip(": ")
        log.error(json.dumps({"event": "recording_failed", "device": device, "error": self.failed[device],
                              "note": "the device is served on, unrecorded"}))  # fmt: skip

    def paths(self, device: str) -> list[Path]:
        file = self.files.get(device)
        return file.paths if file else []

    def close(self) -> None:
        """Stop listening, write what is queued, close every file (with its summary)."""
        self._stop.set()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._poller.join(timeout=5.0)
        self._queue.put(None)
        self._writer.join(timeout=30.0)
