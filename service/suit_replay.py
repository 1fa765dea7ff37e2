"""A recorded suit (``imu_pose.readers.suit_recording``) as the messages a live suit would send.

Each sensor's samples go out as ``kneestream.ImuBatch/1`` batches of ``samples_per_message``
consecutive samples with their own time stamps (the recording's clock), ``mag`` null for a
sensor without one; a batch never spans a gap (a live sensor sends what it has). With a truth
CSV, its knee angles go out on ``truth/knee`` too, so that ``kneestream listen --truth`` scores.
The offline evaluation (``service.suit_evaluation``) reads these same messages.
"""

import json

import numpy as np

from imu_pose.readers.suit_recording import SuitRecording
from service.replay import ReplayMessage

GAP_S = 0.1  # the front end's: a longer silence between samples is a gap


def suit_messages(device: str, recording: SuitRecording, samples_per_message: int = 1,
                  truth: tuple[np.ndarray, np.ndarray] | None = None) -> list[ReplayMessage]:  # fmt: skip
    """Every message of one pass over the recording, in time order (by each batch's newest sample).
    ``truth``: (t_s, flexion_deg) to publish on ``truth/knee``."""
    prefix = f"kneestream/{device}"
    messages = []
    for segment, stream in recording.streams.items():
        starts = np.flatnonzero(np.diff(stream.t_s) > GAP_S) + 1
        for begin, end in zip(np.r_[0, starts], np.r_[starts, len(stream.t_s)], strict=True):
            for k in range(int(begin), int(end), samples_per_message):
                part = slice(k, min(k + samples_per_message, int(end)))
                mag = None if stream.mag is None else stream.mag[part].tolist()
                payload = {"v": 1, "t": stream.t_s[part].tolist(), "gyr": stream.gyr_rad_s[part].tolist(),
                           "acc": stream.acc_m_s2[part].tolist(), "mag": mag}  # fmt: skip
                messages.append(ReplayMessage(float(stream.t_s[part][-1]), f"{prefix}/imu/{segment}",
                                              json.dumps(payload)))  # fmt: skip
    if truth is not None:
        for t_s, angle in zip(*truth, strict=True):
            body = json.dumps({"v": 1, "t": float(t_s), "angle_deg": float(angle)})
            messages.append(ReplayMessage(float(t_s), f"{prefix}/truth/knee", body))
    return sorted(messages, key=lambda m: m.t_s)
