"""Opening Zenoh sessions the way kneestream's defaults require: multicast scouting always off,
explicit listen and connect endpoints (loopback unless configured otherwise)."""

import json

import zenoh

# Zenoh peers do not relay for each other: a replay's truth reaches a listener only over a direct
# link. Every kneestream process other than the daemon listens on a port of the OS's choosing on
# loopback, and peers learn of it from the daemon they all connect to (gossip).
EPHEMERAL_LOOPBACK = "tcp/127.0.0.1:0"


def open_session(mode: str, listen: list[str], connect: list[str]) -> zenoh.Session:
    """A Zenoh session; close it explicitly (an open session with callbacks hangs at exit)."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("scouting/multicast/enabled", "false")
    if mode != "client":  # a client reaches the network through its router only
        config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(config)
