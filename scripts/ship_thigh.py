"""Ship a thigh-only estimator run as ``fusion/weights/thigh.pt`` with its card ``thigh.json``.

    python scripts/ship_thigh.py RUN_DIR REPORT.json

RUN_DIR is a ``kneestream train-thigh`` run (``thigh.pt`` and ``thigh.json``); REPORT.json must be
``kneestream evaluate --estimator thigh`` of that file on Human3.6M S5. The card records the
command, data, seed, training time, the validation figure and the S5 figures per category.
"""

import json
import shutil
import sys
from pathlib import Path

from aepm.weights import sha256
from fusion.weights import WEIGHTS_DIR


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    run_dir, report_path = Path(sys.argv[1]), Path(sys.argv[2])
    run = json.loads((run_dir / "thigh.json").read_text())
    report = json.loads(report_path.read_text())
    if report["estimator"] != "thigh" or report["thigh_weights"]["sha256"] != sha256(run_dir / "thigh.pt"):
        print(f"{report_path} is not an evaluation of {run_dir / 'thigh.pt'} as the thigh estimator", file=sys.stderr)
        return 2
    WEIGHTS_DIR.mkdir(exist_ok=True)
    shutil.copyfile(run_dir / "thigh.pt", WEIGHTS_DIR / "thigh.pt")
    settings = run["settings"]
    card = {
        "command": f"kneestream train-thigh --steps {settings['steps']} --seed {settings['seed']}"
        + (" --hold-out-calibration" if settings.get("hold_out_calibration") else ""),
        "data": {"datasets": settings["datasets"], "split": "train (validation picks the step)"},
        "settings": {k: v for k, v in settings.items() if k not in ("data_root", "run_dir")},
        "seed": settings["seed"],
        "best_validation": run["best_validation"],
        "wall_s": round(run["wall_s"], 1),
        "sha256": sha256(WEIGHTS_DIR / "thigh.pt"),
        "evaluation": {
            "command": f"kneestream evaluate ../shared/data/h36m/S5 --format h36m --sensors {report['sensors']} "
            f"--input {report['input']} --estimator thigh",
            # The file's name only: a report records where it lay on the machine that ran it.
            "variance_calibration": Path(report["variance"]["calibration"] or "none").name,
            "categories": report["categories"],
            "overall": report["overall"],
        },
    }
    (WEIGHTS_DIR / "thigh.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"shipped {WEIGHTS_DIR.name}/thigh.pt ({(WEIGHTS_DIR / 'thigh.pt').stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
