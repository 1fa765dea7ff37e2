"""``kneestream inspect session.mcap``: what a recording holds, channel by channel.

Per channel (Zenoh key): its schema, how many messages, the span of their arrival (log time)
and of their sensor time, the median spacing, and the gaps: arrivals further apart than
``GAP_FACTOR`` times the median spacing and at least ``MIN_GAP_S`` (a sensor that fell silent,
a network outage), the longest first.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from service.recording.reader import Recording

GAP_FACTOR = 5.0
MIN_GAP_S = 0.1
GAPS_LISTED = 5  # per channel, the longest


@dataclass
class _Channel:
    schema_name: str
    log_s: list[float] = field(default_factory=list)
    sensor_s: list[float] = field(default_factory=list)


def summarise(path: Path) -> dict:
    """The summary as a dictionary (``--json``); its times in seconds."""
    recording = Recording(path)
    channels: dict[str, _Channel] = {}
    for message in recording.messages():
        channel = channels.setdefault(message.key, _Channel(message.schema_name))
        channel.log_s.append(message.log_time_ns / 1e9)
        if message.publish_time_ns != message.log_time_ns:
            channel.sensor_s.append(message.publish_time_ns / 1e9)
    all_log = [t for c in channels.values() for t in c.log_s]
    start_s = min(all_log, default=0.0)
    return {
        "file": str(path),
        "complete": recording.complete,  # False: cut short (the recorder was killed), read up to the cut
        "messages": len(all_log),
        "duration_s": (max(all_log) - start_s) if all_log else 0.0,
        "channels": {key: _channel_summary(c, start_s) for key, c in sorted(channels.items())},
    }


def _channel_summary(channel: _Channel, start_s: float) -> dict:
    log_s = np.array(channel.log_s)
    spacing = np.diff(log_s)
    median_s = float(np.median(spacing)) if len(spacing) else 0.0
    threshold_s = max(GAP_FACTOR * median_s, MIN_GAP_S)
    gap_at = np.flatnonzero(spacing > threshold_s)
    longest = gap_at[np.argsort(spacing[gap_at])[::-1][:GAPS_LISTED]]
    summary = {
        "schema": channel.schema_name or None,
        "messages": len(log_s),
        "first_s": float(log_s[0] - start_s),
        "duration_s": float(log_s[-1] - log_s[0]),
        "rate_hz": (len(log_s) - 1) / float(log_s[-1] - log_s[0]) if log_s[-1] > log_s[0] else 0.0,
        "median_spacing_s": median_s,
        "gaps": len(gap_at),
        "longest_gaps": [{"at_s": float(log_s[k] - start_s), "gap_s": float(spacing[k])} for k in sorted(longest)],
    }
    if channel.sensor_s:
        summary["sensor_time_s"] = [min(channel.sensor_s), max(channel.sensor_s)]
    return summary


def as_text(summary: dict) -> str:
    state = "complete" if summary["complete"] else "cut short (no summary: the recorder stopped abruptly)"
    lines = [
        f"{summary['file']}: {summary['messages']} messages over {summary['duration_s']:.1f} s, {state}",
        f"{'channel':<40} {'schema':<30} {'messages':>8} {'from s':>8} {'span s':>8} {'rate Hz':>8} {'gaps':>5}",
    ]
    for key, c in summary["channels"].items():
        lines.append(f"{key:<40} {c['schema'] or '-':<30} {c['messages']:>8} {c['first_s']:>8.2f} "
                     f"{c['duration_s']:>8.2f} {c['rate_hz']:>8.1f} {c['gaps']:>5}")  # fmt: skip
        for gap in c["longest_gaps"]:
            lines.append(f"    gap of {gap['gap_s']:.3f} s at {gap['at_s']:.2f} s")
    return "\n".join(lines)
