"""Opening Zenoh sessions the way kneestream's defaults require: multicast scouting always off,
explicit listen and connect endpoints (loopback unless configured otherwise)."""

import json
from pathlib import Path

import zenoh

# Zenoh peers do not relay for each other: a replay's truth reaches a listener only over a direct
# link. Every kneestream process other than the daemon listens on a port of the OS's choosing on
# loopback, and peers learn of it from the daemon they all connect to (gossip).
EPHEMERAL_LOOPBACK = "tcp/127.0.0.1:0"


def open_session(mode: str, listen: list[str], connect: list[str], config_file: Path | None = None,
                 max_message_bytes: int | None = None) -> zenoh.Session:  # fmt: skip
    """A Zenoh session; close it explicitly (an open session with callbacks hangs at exit)."""
    return zenoh.open(session_config(mode, listen, connect, config_file, max_message_bytes))


def session_config(mode: str, listen: list[str], connect: list[str], config_file: Path | None = None,
                   max_message_bytes: int | None = None) -> zenoh.Config:  # fmt: skip
    """``config_file``: a Zenoh JSON5 configuration for what kneestream does not set itself (TLS
    certificates, access control, authentication); mode, endpoints and scouting are set over it,
    so multicast scouting stays off whatever the file says. ``max_message_bytes``: Zenoh's own
    limit on a message it reassembles from fragments (``transport/link/rx/max_message_size``), so
    that a huge payload is dropped before it is held in memory whole. (Zenoh 1.10.2 applies it
    unevenly: over a 100 KB limit, 150 KB and 64 MB messages were dropped here, 0.5-2 MB ones
    delivered; the daemon's own ``max_payload_bytes`` check refuses those unread.)"""
    try:
        config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except zenoh.ZError as error:
        raise ValueError(f"{config_file}: not a Zenoh configuration: {_one_line(str(error))}") from None
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if mode != "client":  # a client reaches the network through its router only
        config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    if max_message_bytes is not None:
        config.insert_json5("transport/link/rx/max_message_size", json.dumps(max_message_bytes))
    return config


def _one_line(zenoh_error: str) -> str:
    """Zenoh's parse errors span lines (a caret under the place) and end with the source file of
    the Zenoh build that raised them: the position and the reason, on one line."""
    text = zenoh_error.split(" at /")[0]
    lines = [line.strip() for line in text.splitlines()]
    where = next((line.removeprefix("-->").strip() for line in lines if line.startswith("-->")), "")
    reason = next((line.removeprefix("=").strip() for line in lines if line.startswith("=")), lines[0] if lines else "")
    return f"{reason} (line:column {where})" if where else reason
