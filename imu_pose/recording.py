"""Loading a recording in any supported format with its rig mapping, in metres."""

import difflib
from dataclasses import dataclass, replace
from pathlib import Path

from imu_pose.amc_reader import read_amc
from imu_pose.bvh_reader import read_bvh
from imu_pose.errors import MotionFileError
from imu_pose.expmap_reader import read_cmu_expmap, read_h36m
from imu_pose.motion import Motion
from imu_pose.rig import BUILTIN_RIGS, Rig, load_rig
from imu_pose.skeleton import Skeleton

FORMATS = ("h36m", "cmu-expmap", "bvh", "amc")
_EXPMAP_RIG = {"h36m": "h36m", "cmu-expmap": "cmu_expmap"}
# CMU's and HDM05's ASFs name their bones alike: an AMC without a rig gets the CMU mapping.
_AMC_RIGS = ("cmu_asf", "hdm05")
_BVH_RIGS = tuple(r for r in BUILTIN_RIGS if r not in _EXPMAP_RIG.values() and r not in _AMC_RIGS)


@dataclass(frozen=True)
class Recording:
    motion: Motion  # lengths in metres
    rig: Rig
    declared_rate_hz: float  # what the file says; differs from motion.rate_hz where overridden


def load_recording(
    path: str | Path,
    format: str,
    rig: str | Path | None = None,
    rate_hz: float | None = None,
    asf: str | Path | None = None,
) -> Recording:
    """Read ``path`` as ``format``; for BVH and AMC, ``rig`` is a built-in name or a mapping file,
    or ``None`` to pick the built-in rig whose joints the file has. ``rate_hz`` overrides a frame
    rate the file declares wrongly (CMU 16_01 and 16_02 say 30 Hz but are 120 Hz) or, for an AMC,
    which declares none, the 120 Hz assumed. ``asf``: an AMC's skeleton file (default: the ASF
    beside it).
    """
    if format not in FORMATS:
        raise ValueError(f"unknown format {format!r}; choose one of {', '.join(FORMATS)}")
    if format in _EXPMAP_RIG:
        motion = read_h36m(path) if format == "h36m" else read_cmu_expmap(path)
        chosen = load_rig(rig if rig is not None else _EXPMAP_RIG[format])
    elif format == "amc":
        motion = read_amc(path, asf)
        chosen = load_rig(rig) if rig is not None else _detect_rig(path, motion.skeleton, _AMC_RIGS)
    else:
        motion = read_bvh(path)
        chosen = load_rig(rig) if rig is not None else _detect_rig(path, motion.skeleton, _BVH_RIGS)
    missing = chosen.missing_joints(motion.skeleton)
    if missing:
        raise MotionFileError(
            path, f"rig {chosen.name!r} names joints this file lacks: {_with_nearest(missing, motion.skeleton)}"
        )
    if chosen.unit_m != 1.0:
        skeleton = replace(motion.skeleton, offsets_m=motion.skeleton.offsets_m * chosen.unit_m)
        motion = replace(motion, skeleton=skeleton, translations_m=motion.translations_m * chosen.unit_m)
    if chosen.lead_in_frames:
        if motion.n_frames <= chosen.lead_in_frames + 1:
            raise MotionFileError(
                path, f"only {motion.n_frames} frames: its rig drops the first {chosen.lead_in_frames}"
            )
        motion = motion.from_frame(chosen.lead_in_frames)
    declared_rate_hz = motion.rate_hz
    if rate_hz is not None:
        motion = replace(motion, rate_hz=float(rate_hz))
    return Recording(motion, chosen, declared_rate_hz)


def _detect_rig(path: str | Path, skeleton: Skeleton, names: tuple[str, ...]) -> Rig:
    for name in names:
        candidate = load_rig(name)
        if not candidate.missing_joints(skeleton):
            return candidate
    raise MotionFileError(path, f"no built-in rig ({', '.join(names)}) matches its joints; pass --rig MAPPING.toml")


def _with_nearest(missing: list[str], skeleton: Skeleton) -> str:
    """Each missing joint with the file's nearest names (a typo or another naming scheme shows)."""
    lower = {name.lower(): name for name in skeleton.names}
    parts = []
    for name in missing:
        nearest = [lower[n] for n in difflib.get_close_matches(name.lower(), list(lower), n=3, cutoff=0.5)]
        parts.append(f"{name} (nearest in the file: {', '.join(nearest)})" if nearest else name)
    return "; ".join(parts)
