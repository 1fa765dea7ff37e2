"""Whose recordings are the test subject's nearest poses in? A check that hashing cannot make.

    python scripts/nearest_recordings.py [--every 10] [--control S9]

For every Human3.6M S5 recording that is not a byte copy of another file
(``aepm.splits.copies_of_test_files``), each ``--every``-th frame's joint angles (the exp-map
rotations, root excluded) are matched to the nearest frame of every other subject's recordings
(every 2nd frame). Prints, per S5 recording and over all of them, the share of those nearest
frames that lie in the copies' originals (the other subjects' files that S5 files copy) beside
those files' share of all frames. A share far above the frame share says the originals are the
same person as S5 (the same body, the same habits of posture), not only the same bytes. For
comparison, the same share for a ``--control`` subject's recordings (matched to the subjects other
than it and S5).
"""

import argparse
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from aepm.splits import copies_of_test_files
from imu_pose.datasets import require_data_root
from imu_pose.expmap_reader import read_h36m


def _joint_angles(path: Path, every: int) -> np.ndarray:
    """(frames, 3·joints) exp-map rotations of one file, root position and orientation dropped."""
    raw = np.asarray(read_h36m(path).raw_expmap, np.float32)
    return raw.reshape(len(raw), -1)[::every, 6:]


def _nearest(queries: np.ndarray, bank: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Index into ``bank`` (M, K) of each query's (N, K) nearest row (Euclidean)."""
    bank_norms = (bank**2).sum(axis=1)
    found = [
        np.argmin(bank_norms[None] - 2.0 * queries[i : i + chunk] @ bank.T, axis=1)
        for i in range(0, len(queries), chunk)
    ]
    return np.concatenate(found)


def _share(labels: Iterable[bool]) -> float:
    values = np.fromiter(labels, bool)
    return float(values.mean()) if len(values) else float("nan")


def _nearest_share(root: Path, subject: str, originals: set[Path], excluded: set[Path], every: int) -> float:
    """Share of the nearest frames of ``subject``'s recordings (``excluded`` left out) that lie in
    ``originals``, matched to every subject's recordings but this one's and S5's; prints the
    originals' share of those frames and each recording's share."""
    others = sorted(p.resolve() for p in root.glob("S*/*.txt.xz") if p.parent.name not in (subject, "S5"))
    frames = [_joint_angles(p, 2) for p in others]
    bank = np.concatenate(frames)
    in_original = np.concatenate([np.full(len(f), p in originals) for p, f in zip(others, frames, strict=True)])
    print(f"{subject}: the originals hold {in_original.mean():.3f} of the frames it is matched to")
    hits = []
    for path in sorted(p.resolve() for p in (root / subject).glob("*.txt.xz")):
        if path in excluded:
            continue
        nearest_in_original = in_original[_nearest(_joint_angles(path, every), bank)]
        hits.append(nearest_in_original)
        print(f"  {path.name:28} {_share(nearest_in_original):.3f} of its nearest frames in the originals")
    return _share(np.concatenate(hits))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=10, help="query frames: every k-th")
    parser.add_argument("--control", default="S9", help="a training subject to compare with")
    args = parser.parse_args()
    root = require_data_root() / "h36m"
    copies = copies_of_test_files(root.parent, ("h36m",))  # test file -> the other files with its bytes
    originals = {Path(p).resolve() for others in copies.values() for p in others}
    copied = {Path(p).resolve() for p in copies}
    test_share = _nearest_share(root, "S5", originals, copied, args.every)
    control_share = _nearest_share(root, args.control, originals, copied, args.every)
    label = "nearest frames in the originals: S5 (recordings without copies)"
    print(f"{label} {test_share:.3f}, {args.control} {control_share:.3f}")


if __name__ == "__main__":
    main()
