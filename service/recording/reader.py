"""Reading a recording back, front to back, as far as it goes.

A recorder that was killed leaves no summary or footer, and its last chunk may be cut short:
the file is read without seeking, record by record, and reading stops at the first record that
does not come whole (what the recorder had not flushed). ``complete`` says whether the file
ended as a closed one does.
"""

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader


@dataclass(frozen=True)
class RecordedMessage:
    key: str  # the Zenoh key it came on (the channel's topic)
    schema_name: str  # "" on a schemaless channel
    log_time_ns: int  # its arrival
    publish_time_ns: int  # its own sensor time (the arrival where it has none)
    payload: bytes


class Recording:
    """The messages of one MCAP file, in the order they were written (their arrival)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.complete = False

    def messages(self) -> Iterator[RecordedMessage]:
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        self.complete = False
        with open(self.path, "rb") as stream:
            try:
                for record in StreamReader(stream, record_size_limit=2**31).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                    elif isinstance(record, Channel):
                        channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                    elif isinstance(record, Message) and record.channel_id in channels:
                        key, schema_name = channels[record.channel_id]
                        yield RecordedMessage(key, schema_name, record.log_time, record.publish_time, record.data)
                    elif isinstance(record, Footer):
                        self.complete = True
            except (McapError, struct.error, zstandard.ZstdError, zlib.error, EOFError, ValueError):
                return  # a cut-short tail: everything before it was read
