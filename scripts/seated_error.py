"""How much of a fold's knee error is in still, seated postures: a diagnosis on fold people.

Where the thigh is flexed forward and still (a sit), the right knee's angle is where the foot was
put: the shank carries the prosthesis and no sensor, and a still body above it barely says where
the foot is. This splits each Human3.6M recording of a person fold into such frames and the rest.
It prints, per category, the share of frames that are seated and still, the RMSE in each part and
the seated part's share of the squared error, and the mean over categories if the seated frames
were left out. It reads fold people only (``aepm/splits.toml`` person_folds), never a test person.

    python scripts/seated_error.py --weights training/levers/ensembles/point-gait-cycle-f0-s01/ensemble.pt --fold 0
"""

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aepm.fold_score import fold_frame_errors_deg  # noqa: E402
from aepm.left_knee_bias import LeftKneeBias  # noqa: E402
from aepm.weights import load_model  # noqa: E402
from aepm.windows import MODEL_RATE_HZ  # noqa: E402
from fusion.thigh import thigh_features  # noqa: E402

SEATED_THIGH_DEG = 50.0  # the thigh at least this far forward of hanging straight down
STILL_DEG_S = 10.0  # and its sagittal angle moving slower than this, averaged over the last second


def seated_still(thigh_quats: np.ndarray) -> np.ndarray:
    """(F,) bool of a track's frames from its (F + 1, 4) right-thigh orientations."""
    features = thigh_features(thigh_quats, MODEL_RATE_HZ)[1:]  # (F, 3): θ, θ rate, ψ
    sagittal_deg, rate_deg_s = np.degrees(features[:, 0]), np.degrees(np.abs(features[:, 1]))
    second = int(MODEL_RATE_HZ)
    cumulative = np.concatenate([[0.0], np.cumsum(rate_deg_s)])
    start = np.maximum(np.arange(len(rate_deg_s)) + 1 - second, 0)
    mean_rate = (cumulative[1:] - cumulative[start]) / (np.arange(len(rate_deg_s)) + 1 - start)
    return (sagittal_deg >= SEATED_THIGH_DEG) & (mean_rate < STILL_DEG_S)


def _rmse(errors_deg: np.ndarray) -> float:
    return float(np.sqrt(np.mean(errors_deg**2))) if len(errors_deg) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, nargs="+", required=True, help="a fold model, or an ensemble's")
    parser.add_argument("--fold", type=int, required=True, choices=(0, 1, 2))
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    parser.add_argument("--tau-s", type=float, default=10.0, help="the left knee's symmetry time constant")
    args = parser.parse_args()
    models = [load_model(w) for w in args.weights]
    first = max(m.config.n_frames for m in models)
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)  # category -> (errors, seated)
    biases = [LeftKneeBias("symmetry", args.tau_s)] * len(models)
    for file, track, error in fold_frame_errors_deg(models, "full", args.data, args.fold, ("h36m",), biases):
        parts[file.category].append((error, seated_still(track.thigh_quats)[first - 1 :]))
    print(f"Fold {args.fold}, Human3.6M: seated and still = thigh >= {SEATED_THIGH_DEG:.0f} deg forward, "
          f"moving < {STILL_DEG_S:.0f} deg/s over the last second; RMSE deg, each file alike")  # fmt: skip
    print("| category | seated frames | RMSE all | RMSE seated | RMSE rest | seated share of squared error |")
    print("|---|---:|---:|---:|---:|---:|")
    overall, rest_only = [], []
    for category, files in sorted(parts.items()):
        share = np.mean([s.mean() for _, s in files])
        all_deg = np.mean([_rmse(e) for e, _ in files])
        seated_deg = np.nanmean([_rmse(e[s]) for e, s in files]) if share else float("nan")
        rest_deg = np.nanmean([_rmse(e[~s]) for e, s in files])
        squared = np.mean([(e[s] ** 2).sum() / max((e**2).sum(), 1e-9) for e, s in files])
        overall.append(all_deg)
        rest_only.append(rest_deg)
        print(f"| {category} | {share:.0%} | {all_deg:.2f} | {seated_deg:.2f} | {rest_deg:.2f} | {squared:.0%} |")
    print(f"\nMean over categories: {np.mean(overall):.2f} deg; on the frames not seated and still: "
          f"{np.nanmean(rest_only):.2f} deg")  # fmt: skip


if __name__ == "__main__":
    main()
