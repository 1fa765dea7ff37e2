"""One device's recording: MCAP files, a channel per key, rotated by size or duration.

Messages go into zstd-compressed chunks; every chunk is closed, written and synced at least once
a second (``flush``), so that a recorder killed at any instant leaves a file whose every message
up to the last flush reads back (the summary at the end is written only on a clean close).
"""

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from service.recording.schemas import kind_of, schema_bytes
from service.recording.sensor_time import sensor_time_s

PROFILE = "kneestream"  # MCAP's profile field: no ROS profile, JSON messages


@dataclass(frozen=True)
class Rotation:
    max_bytes: int = 512 * 2**20  # a file this large is closed and the next one begun
    max_duration_s: float = 3600.0  # ... and one this old (wall time)


class SessionFile:
    """``first``: the first file's path; the next ones are ``<stem>-0001.mcap``, ``-0002``..."""

    def __init__(self, first: Path, rotation: Rotation) -> None:
        self.first, self.rotation = first, rotation
        self.paths: list[Path] = []
        self.messages = 0
        self._stream: BinaryIO | None = None
        self._open()

    def _open(self) -> None:
        path = self.first if not self.paths else self.first.with_name(f"{self.first.stem}-{len(self.paths):04d}.mcap")
        self._stream = open(path, "wb")  # noqa: SIM115 - it lives until rotation or close
        self.paths.append(path)
        # a chunk is closed once a second by ``flush`` anyway; the size bounds it under a flood
        self._writer = Writer(self._stream, chunk_size=4 * 2**20, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="kneestream")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._opened_s = time.monotonic()

    def write(self, key: str, payload: bytes, log_time_ns: int) -> None:
        """One message as received: its log time the arrival (ns since the epoch), its publish
        time its own sensor time where it has one (ns; the arrival where not)."""
        channel = self._channels.get(key)
        if channel is None:
            channel = self._channels[key] = self._channel(key)
        t_s = sensor_time_s(payload)
        publish_ns = round(t_s * 1e9) if t_s is not None and 0.0 <= t_s < 2**63 / 1e9 else log_time_ns
        self._writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=publish_ns)
        self.messages += 1

    def _channel(self, key: str) -> int:
        kind = kind_of(key)
        schema = 0  # schemaless: a key of no known kind
        if kind.schema_name:
            if kind.schema_name not in self._schemas:
                self._schemas[kind.schema_name] = self._writer.register_schema(
                    kind.schema_name, "jsonschema", schema_bytes(kind)
                )
            schema = self._schemas[kind.schema_name]
        return self._writer.register_channel(key, "json", schema)

    def flush(self) -> None:
        """Close the chunk, write it out and sync it; then rotate if the file is due."""
        assert self._stream is not None
        self._writer.flush()
        os.fsync(self._stream.fileno())
        due = self._stream.tell() >= self.rotation.max_bytes or (
            time.monotonic() - self._opened_s >= self.rotation.max_duration_s
        )
        if due:
            self._finish()
            self._open()

    def _finish(self) -> None:
        assert self._stream is not None
        try:
            self._writer.finish()
            self._stream.flush()
            os.fsync(self._stream.fileno())
        finally:
            self._stream.close()
            self._stream = None

    def close(self) -> None:
        if self._stream is not None:
            self._finish()
