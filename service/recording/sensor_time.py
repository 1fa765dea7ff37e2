"""A message's own sensor time, read without decoding the whole payload.

An IMU batch of 5 samples is about 1.5 kB of JSON, and a recorder writes hundreds a second per
device: only the time stamps are read, the newest one being the batch's time (as a replay's).
"""

import json


def sensor_time_s(payload: bytes) -> float | None:
    """The newest of ``"t"``, a number or a list of them; None when there is none to read."""
    start = payload.find(b'"t"')
    if start < 0:
        return None
    colon = payload.find(b":", start + 3)
    if colon < 0:
        return None
    rest = payload[colon + 1 :].lstrip()
    try:
        if rest.startswith(b"["):
            values = json.loads(rest[: rest.index(b"]") + 1])
            value = values[-1] if values else None
        else:
            value = json.loads(rest[: _number_end(rest)])
    except (ValueError, IndexError):
        return None
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _number_end(text: bytes) -> int:
    for k, byte in enumerate(text):
        if byte in b",} \n\r\t":
            return k
    return len(text)
