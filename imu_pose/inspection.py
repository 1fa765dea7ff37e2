"""What a recording holds, as a user needs to know before using it (``kneestream inspect``)."""

from dataclasses import asdict, dataclass

import numpy as np

from imu_pose.canonical import segment_orientations
from imu_pose.motion import Motion
from imu_pose.posture_check import PostureCheck, check_posture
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
    n_joints: int  # joints that can move; End Sites (where a chain ends) counted apart
    n_end_sites: int
    segments_found: list[str]
    segments_missing: list[str]
    presets: list[PresetCoverage]
    knee_flexion_deg: dict[str, float] | None  # min, max, mean; None without both right-leg segments
    root_travel_m: float
    posture: PostureCheck

    @property
    def warnings(self) -> list[str]:
        return self.posture.warnings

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
            f"skeleton:  {self.n_joints} joints"
            + (f" and {self.n_end_sites} end site{'s' * (self.n_end_sites != 1)}" if self.n_end_sites else ""),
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
        posture = self.posture
        if posture.pointing:
            lines.append(f"posture over {posture.n_upright_frames} upright frames (pelvis within 30 deg of vertical):")
            for p in posture.pointing:
                lines.append(
                    f"  {p.segment:<12} points {p.points:<8} {p.off_expected_deg:5.0f} deg from {_EXPECTED[p.segment]}"
                )
        if posture.knee_upright_deg:
            k = posture.knee_upright_deg
            lines.append(
                f"right knee in upright frames: flexion {k['min']:.1f} to {k['max']:.1f} deg, "
                f"ab/adduction {k['abduction_mean']:.1f} deg on average"
            )
        lines += [f"warning: {w}" for w in posture.warnings]
        return "\n".join(lines)


_EXPECTED = {
    **dict.fromkeys(("pelvis", "sternum", "head"), "up"),
    **dict.fromkeys(("l_thigh", "r_thigh", "l_shank", "r_shank"), "down"),
    **dict.fromkeys(("l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm"), "down (hanging)"),
    **dict.fromkeys(("l_shoulder", "r_shoulder"), "its own side"),
}


def end_sites(motion: Motion) -> list[int]:
    """Joints that only mark where a chain ends: no children and no rotation in any frame (BVH
    End Sites; the tip joints of exp-map skeletons)."""
    parents = set(motion.skeleton.parents)
    still = np.all(np.abs(motion.local_quats[..., :3]) < 1e-9, axis=(0, 2))
    return [j for j in range(motion.skeleton.n_joints) if j not in parents and still[j]]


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
    n_end_sites = len(end_sites(motion))
    return RecordingSummary(
        source=motion.source,
        format=motion.format,
        rig=recording.rig.name,
        rate_hz=motion.rate_hz,
        declared_rate_hz=recording.declared_rate_hz,
        n_frames=motion.n_frames,
        duration_s=motion.duration_s,
        n_joints=motion.skeleton.n_joints - n_end_sites,
        n_end_sites=n_end_sites,
        segments_found=found,
        segments_missing=missing,
        presets=presets,
        knee_flexion_deg=knee,
        root_travel_m=travel,
        posture=check_posture(orientations, travel),
    )
