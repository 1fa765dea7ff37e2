"""The same model on clean joint angles and through the IMU front end, per category.

    python scripts/clean_vs_imu.py ANGLES_REPORT.json IMU_REPORT.json

Both reports are ``kneestream evaluate`` of the same files and weights, ``--input angles`` and
``--input imu``. Prints a Markdown table of knee-flexion RMSE (deg) and the difference.
"""

import json
import sys
from pathlib import Path


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    clean, imu = (json.loads(Path(p).read_text()) for p in sys.argv[1:])
    if clean["weights"]["sha256"] != imu["weights"]["sha256"] or (clean["input"], imu["input"]) != ("angles", "imu"):
        print("give an --input angles and an --input imu report of the same weights", file=sys.stderr)
        return 2
    print(f"Sensors `{clean['sensors']}`, knee-flexion mean RMSE (deg), last-frame protocol.\n")
    print("| category | clean angles | through the IMU front end | difference |")
    print("|---|---:|---:|---:|")
    rows = [(name, scores, imu["categories"][name]) for name, scores in clean["categories"].items()]
    for name, a, b in [*rows, ("**average over categories**", clean["overall"], imu["overall"])]:
        print(f"| {name} | {a['mean_rmse_deg']:.2f} | {b['mean_rmse_deg']:.2f} | "
              f"{b['mean_rmse_deg'] - a['mean_rmse_deg']:+.2f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
