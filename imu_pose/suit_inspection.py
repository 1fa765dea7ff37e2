"""What a recorded suit holds (``kneestream inspect --suit``): per sensor its rate, span, gaps and
ranges, and where the stand-walk protocol's still stretch and walk were found (or why not)."""

from dataclasses import dataclass

import numpy as np

from imu_pose.calibration import CalibrationError
from imu_pose.readers.suit_recording import SuitRecording
from imu_pose.stand_walk import StandWalkFinder, StandWalkSpans

GAP_PERIODS = 1.5  # a step over this many sample periods is a gap (a dropped sample or more)


@dataclass(frozen=True)
class SuitSummary:
    sensors: dict[str, dict]
    rate_hz: float
    calibration: str
    spans: StandWalkSpans | None
    protocol_note: str  # where the stretches are, or why they were not found

    def as_dict(self) -> dict:
        spans = None if self.spans is None else {"still_s": list(self.spans.still_s), "walk_s": list(self.spans.walk_s),
                                                 "turn_deg": self.spans.turn_deg}  # fmt: skip
        return {"rate_hz": self.rate_hz, "calibration": self.calibration, "sensors": self.sensors,
                "stand_walk": spans, "protocol": self.protocol_note}  # fmt: skip

    def as_text(self) -> str:
        lines = [f"{len(self.sensors)} sensors at {self.rate_hz:g} Hz, calibration {self.calibration}"]
        for segment, s in self.sensors.items():
            lines.append(
                f"  {segment:12s} {s['rate_hz']:7.2f} Hz  {s['start_s']:7.2f}-{s['end_s']:7.2f} s  {s['samples']:6d} "
                f"samples  {s['gaps']} gaps ({s['missing_samples']} missing, longest {s['longest_gap_s']:.2f} s)  "
                f"|gyr| <= {s['gyro_max_deg_s']:.0f} deg/s  |acc| {s['acc_min_m_s2']:.1f}-{s['acc_max_m_s2']:.1f} "
                f"m/s2  mag {'yes' if s['mag'] else 'no'}  time from {s['clock']}"
            )  # fmt: skip
        lines.append(f"stand-walk: {self.protocol_note}")
        return "\n".join(lines)


def summarise_suit(recording: SuitRecording) -> SuitSummary:
    sensors = {}
    for segment, s in recording.streams.items():
        steps = np.diff(s.t_s)
        period_s = 1.0 / recording.rate_hz
        gaps = steps > GAP_PERIODS * period_s
        sensors[segment] = {
            "file": str(recording.suit.sensors[segment]), "samples": len(s.t_s), "clock": s.clock,
            "rate_hz": float(1.0 / np.median(steps)) if len(steps) else 0.0,
            "start_s": float(s.t_s[0]), "end_s": float(s.t_s[-1]), "gaps": int(gaps.sum()),
            "missing_samples": int(np.sum(np.round(steps[gaps] / period_s) - 1)),
            "longest_gap_s": float(steps[gaps].max()) if gaps.any() else 0.0,
            "gyro_max_deg_s": float(np.degrees(np.linalg.norm(s.gyr_rad_s, axis=1).max())),
            "acc_min_m_s2": float(np.linalg.norm(s.acc_m_s2, axis=1).min()),
            "acc_max_m_s2": float(np.linalg.norm(s.acc_m_s2, axis=1).max()), "mag": s.mag is not None,
        }  # fmt: skip
    spans, note = _stand_walk(recording)
    return SuitSummary(sensors, recording.rate_hz, recording.suit.calibration, spans, note)


def _stand_walk(recording: SuitRecording) -> tuple[StandWalkSpans | None, str]:
    """The stretches the stand-walk calibration would read, from the recording's start."""
    finder = StandWalkFinder(tuple(recording.streams), recording.rate_hz)
    for segment, s in recording.streams.items():
        finder.add(segment, s.t_s, s.gyr_rad_s, s.acc_m_s2, s.mag)
    try:
        spans = finder.find()
    except CalibrationError as error:
        return None, f"refused: {error}"
    if spans is None:
        return None, "not found: the recording ends before a still pose of 2 s and a walk after it"
    return spans, (f"still {spans.still_s[0]:.2f}-{spans.still_s[1]:.2f} s, walk {spans.walk_s[0]:.2f}-"
                   f"{spans.walk_s[1]:.2f} s (the pelvis turned {spans.turn_deg:.0f} deg in it)")  # fmt: skip
