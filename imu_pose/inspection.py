"""What a recording holds, as a user needs to know before using it (``kneestream inspect``)."""

from dataclasses import asdict, dataclass

import numpy as np

from imu_pose.canonical import segment_orientations
from imu_pose.presets import PRESETS, knee_flexion_deg
from imu_pose.recording import Recording
from imu_pose.segments import SEGMENTS


@dataclass(frozen=True)
class PresetCoverage:
    preset: str
    usable: bool
    missing_segments: list[str]


@dataclass(frozen=True)
class RecordingSummary:
    source: str
    format: str
    rig: str
    rate_hz: float
    declared_rate_hz: float
    n_frames: int
    duration_s: float
    n_joints: int
    segments_found: list[str]
    segments_missing: list[str]
    presets: list[PresetCoverage]
    knee_flexion_deg: dict[str, float] | None  # min, max, mean; None without both right-leg segments
    root_travel_m: float

    def as_dict(self) -> dict:
        return asdict(self)

    def as_text(self) -> str:
        lines = [
            f"file:      {self.source}",
            f"format:    {self.format} (rig {self.rig})",
            f"rate:      {self.rate_hz:g} Hz, {self.n_frames} frames, {self.duration_s:.2f} s"
            + (
                f" (the file declares {self.declared_rate_hz:g} Hz, corrected by the dataset index)"
                if not np.isclose(self.rate_hz, self.declared_rate_hz)
                else ""
            ),
            f"skeleton:  {self.n_joints} joints",
            f"segments:  {len(self.segments_found)} of {len(SEGMENTS)} mapped"
            + (f"; missing {', '.join(self.segments_missing)}" if self.segments_missing else ""),
            "presets:",
        ]
        for coverage in self.presets:
            state = "ok" if coverage.usable else "unusable, missing " + ", ".join(coverage.missing_segments)
            lines.append(f"  {coverage.preset:<8} {state}")
        if self.knee_flexion_deg:
            k = self.knee_flexion_deg
            lines.append(f"right knee flexion: {k['min']:.1f} to {k['max']:.1f} deg (mean {k['mean']:.1f})")
        else:
            lines.append("right knee flexion: not available (right thigh or shank not mapped)")
        lines.append(f"root travel: {self.root_travel_m:.2f} m")
        return "\n".join(lines)


def summarise(recording: Recording) -> RecordingSummary:
    motion = recording.motion
    orientations = segment_orientations(motion, recording.rig)
    found = list(orientations.segments)
    missing = [s for s in SEGMENTS if s not in found]
    presets = []
    if motion.format == "h36m":
        presets.append(PresetCoverage("paper", True, []))
    for name, preset in PRESETS.items():
        lacking = [s for s in (*preset.segments, "r_shank") if s not in found]
        presets.append(PresetCoverage(name, not lacking, lacking))
    knee = None
    if "r_thigh" in found and "r_shank" in found:
        flexion = knee_flexion_deg(orientations)
        knee = {"min": float(flexion.min()), "max": float(flexion.max()), "mean": float(flexion.mean())}
    pelvis = recording.rig.segments.get("pelvis")
    root_joint = motion.skeleton.index(pelvis.joint) if pelvis else 0
    root = motion.global_pose().positions_m[:, root_joint]
    travel = float(np.linalg.norm(np.diff(root, axis=0), axis=1).sum()) if motion.n_frames > 1 else 0.0
    return RecordingSummary(
        source=motion.source,
        format=motion.format,
        rig=recording.rig.name,
        rate_hz=motion.rate_hz,
        declared_rate_hz=recording.declared_rate_hz,
        n_frames=motion.n_frames,
        duration_s=motion.duration_s,
        n_joints=motion.skeleton.n_joints,
        segments_found=found,
        segments_missing=missing,
        presets=presets,
        knee_flexion_deg=knee,
        root_travel_m=travel,
    )
