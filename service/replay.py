"""``kneestream replay``: a synthetic sensor suit made from mocap, published as a device would.

Messages block rather than drop when the network or the daemon falls behind (Zenoh's default for
a put is to drop under congestion), so that a replay is the same data at any speed.

Each sensor's samples go out as ``kneestream.ImuBatch/1`` messages of ``samples_per_message``
consecutive samples, when the replay clock (sensor time / ``speed``) reaches the newest; the true
knee flexion goes out on ``truth/knee`` at the model rate, from the recording's first frame.
"""

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from aepm.windows import MODEL_RATE_HZ
from imu_pose.canonical import segment_orientations
from imu_pose.presets import knee_flexion_deg
from imu_pose.recording import Recording
from imu_pose.resample import resample
from imu_pose.synthetic import SyntheticSuit


@dataclass(frozen=True)
class ReplayMessage:
    t_s: float
    key: str
    payload: str | bytes  # bytes: a recorded message, as it came


def replay_messages(
    device: str, suit: SyntheticSuit, recording: Recording, samples_per_message: int = 1
) -> list[ReplayMessage]:
    """Every message of one pass over the suit, in sensor-time order."""
    prefix = f"kneestream/{device}"
    messages = []
    for segment, stream in suit.streams.items():
        for k in range(0, len(stream.t_s), samples_per_message):
            part = slice(k, k + samples_per_message)
            payload = {"v": 1, "t": stream.t_s[part].tolist(), "gyr": stream.gyr_rad_s[part].tolist(),
                       "acc": stream.acc_m_s2[part].tolist(), "mag": stream.mag_ut[part].tolist()}  # fmt: skip
            messages.append(ReplayMessage(float(stream.t_s[part][-1]), f"{prefix}/imu/{segment}", json.dumps(payload)))
    truth = knee_flexion_deg(segment_orientations(resample(recording.motion, MODEL_RATE_HZ), recording.rig))
    for k, angle in enumerate(truth):
        t_s = suit.motion_start_s + k / MODEL_RATE_HZ
        messages.append(
            ReplayMessage(t_s, f"{prefix}/truth/knee", json.dumps({"v": 1, "t": t_s, "angle_deg": float(angle)}))
        )
    return sorted(messages, key=lambda m: m.t_s)


def publish(session: zenoh.Session, messages: list[ReplayMessage], speed: float, stop: threading.Event,
            loop: bool = False) -> int:  # fmt: skip
    """Publish in (scaled) real time; returns the number of messages sent. ``speed`` 0: as fast
    as possible. Looping shifts each pass's times past the previous one's."""
    sent, offset_s = 0, 0.0
    duration_s = messages[-1].t_s + 1.0 / MODEL_RATE_HZ
    started = time.perf_counter()
    while not stop.is_set():
        for message in messages:
            if stop.is_set():
                break
            if speed > 0:
                delay = started + (message.t_s + offset_s) / speed - time.perf_counter()
                if delay > 0:
                    stop.wait(delay)
            payload = message.payload if offset_s == 0.0 else _shifted(message.payload, offset_s)
            session.put(message.key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
            sent += 1
        if not loop:
            break
        offset_s += duration_s
    return sent


def _shifted(payload: str, offset_s: float) -> str:
    message = json.loads(payload)
    message["t"] = (np.asarray(message["t"]) + offset_s).tolist()
    return json.dumps(message)


def retimed(
    messages: list[ReplayMessage], segment: str, from_s: float, retime: Callable[[float], float]
) -> list[ReplayMessage]:
    """The messages, with ``segment``'s time stamps from ``from_s`` on mapped by ``retime`` (a
    function of time): a sensor clock that jumps or drifts."""
    out = []
    for message in messages:
        if message.key.endswith(f"/imu/{segment}") and message.t_s >= from_s:
            body = json.loads(message.payload)
            body["t"] = [float(retime(t)) for t in body["t"]]
            message = replace(message, payload=json.dumps(body))
        out.append(message)
    return out
