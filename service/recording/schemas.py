"""The JSON Schema of each kind of message on a device's keys, as MCAP channels carry them.

A channel per Zenoh key, JSON message encoding, and the wire format's schema by name
(``kneestream.ImuBatch/1``...): what Foxglove needs to plot a recording's fields.
"""

import json
from dataclasses import dataclass

from service.messages import CalibrationEvent, ImuBatch, KneeEstimate, TruthMessage

# The status answer is a dictionary the daemon builds (docs/wire-format.md); its schema names the
# fields a plot needs and lets the rest through.
_STATUS_SCHEMA = {
    "title": "kneestream.Status/1",
    "type": "object",
    "properties": {
        "v": {"type": "integer"},
        "device": {"type": "string"},
        "sensors": {"type": "string"},
        "state": {"enum": ["ok", "degraded", "calibrating", "no_input", "estimating"]},
        "counters": {"type": "object", "additionalProperties": {"type": "integer"}},
        "queued": {"type": "integer"},
        "frames_skipped": {"type": "integer"},
        "thigh": {"type": "boolean"},
        "variance_calibrated": {"type": "boolean"},
        "sensor_inputs": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "properties": {"age_s": {"type": ["number", "null"]}, "samples": {"type": "integer"}},
            },
        },
    },
    "additionalProperties": True,
}


@dataclass(frozen=True)
class MessageKind:
    schema_name: str  # the wire format's name; "" for a key of no known kind (a schemaless channel)
    schema: dict


IMU = MessageKind("kneestream.ImuBatch/1", ImuBatch.model_json_schema())
ESTIMATE = MessageKind("kneestream.KneeEstimate/1", KneeEstimate.model_json_schema())
TRUTH = MessageKind("kneestream.Truth/1", TruthMessage.model_json_schema())
CALIBRATION = MessageKind("kneestream.CalibrationEvent/1", CalibrationEvent.model_json_schema())
STATUS = MessageKind("kneestream.Status/1", _STATUS_SCHEMA)
OTHER = MessageKind("", {})


def kind_of(key: str) -> MessageKind:
    """The kind of message on ``kneestream/<device>/...``, by the rest of its key."""
    parts = key.split("/")
    rest = "/".join(parts[2:])
    if len(parts) == 4 and parts[2] == "imu":
        return IMU
    return {"knee/estimate": ESTIMATE, "truth/knee": TRUTH, "calibration": CALIBRATION, "status": STATUS}.get(
        rest, OTHER
    )


def schema_bytes(kind: MessageKind) -> bytes:
    return json.dumps(kind.schema).encode()
