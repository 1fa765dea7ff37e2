"""The S5 tables of the three estimators side by side, from ``kneestream evaluate`` reports.

    python scripts/fusion_tables.py AEPM.json THIGH.json FUSED.json

The three reports must be of the same files, sensors and input, with ``--estimator aepm``,
``thigh`` and ``fused``. Prints, per category, each estimator's flexion RMSE, ±1σ and ±2σ coverage,
NLL and mean z², and the fused RMSE's difference from AEPM's.
"""

import json
import sys
from pathlib import Path

ESTIMATORS = ("aepm", "thigh", "fused")


def main() -> int:
    if len(sys.argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    reports = [json.loads(Path(p).read_text()) for p in sys.argv[1:]]
    if tuple(r["estimator"] for r in reports) != ESTIMATORS or len({(r["sensors"], r["input"]) for r in reports}) != 1:
        print("give the aepm, thigh and fused reports of one sensor preset and input, in that order", file=sys.stderr)
        return 2
    print(f"Sensors `{reports[0]['sensors']}`, input `{reports[0]['input']}`, last-frame protocol; "
          "per estimator: flexion RMSE (deg) / ±1σ / ±2σ / NLL / z².\n")  # fmt: skip
    print("| category | " + " | ".join(ESTIMATORS) + " | fused − aepm |")
    print("|---|---|---|---|---:|")
    rows = [(name, [r["categories"][name] for r in reports]) for name in reports[0]["categories"]]
    for name, scores in [*rows, ("**overall**", [r["overall"] for r in reports])]:
        cells = [f"{s['mean_rmse_deg']:.2f} / {s['coverage_1sigma']:.2f} / {s['coverage_2sigma']:.2f} / "
                 f"{s['nll']:.2f} / {s['mean_z2']:.2f}" for s in scores]  # fmt: skip
        difference = scores[2]["mean_rmse_deg"] - scores[0]["mean_rmse_deg"]
        print(f"| {name} | " + " | ".join(cells) + f" | {difference:+.2f} |")
    if "mean_nis" in reports[2]:
        print(f"\nMean NIS of the filter (average over files): {reports[2]['mean_nis']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
