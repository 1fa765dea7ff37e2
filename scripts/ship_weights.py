"""Ship a trained run as ``aepm/weights/<preset>.pt`` with its card ``<preset>.json``.

    python scripts/ship_weights.py RUN_DIR PRESET REPORT.json [NAME] [--imu IMU.json] [--cmu ANGLES.json IMU.json]

NAME (default: the preset) ships another model of the preset beside it, as ``NAME.pt``: the
streaming ``full-stream`` (a span model) beside the window model ``full``.

REPORT.json must be ``kneestream evaluate`` of RUN_DIR/best.pt on Human3.6M S5; the weights file is
that file's copy (the model config and state dict only: tensors, loadable with
``weights_only=True``). The card records how the run was made (its settings, i.e. the command's
flags, data, seed), how long it trained, and the evaluation figures of REPORT.json; with ``--imu``,
those of S5 through the IMU front end (``--input imu --noise mems --seed 0``), with ``--cmu``, of
CMU subjects 3 and 6 (``cmu_bvh/03_01``, ``03_02``, ``06_01``) from angles and through the front end.
"""

import argparse
import json
import shutil
import sys
from pathlib import Path

import torch

from aepm.weights import WEIGHTS_DIR, sha256


def main() -> int:
    parser = argparse.ArgumentParser(usage=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("preset")
    parser.add_argument("report", type=Path)
    parser.add_argument("name", nargs="?")
    parser.add_argument("--imu", type=Path)
    parser.add_argument("--cmu", type=Path, nargs=2)
    args = parser.parse_args()
    run_dir, preset, report_path, name = args.run_dir, args.preset, args.report, args.name or args.preset
    best = torch.load(run_dir / "best.pt", weights_only=True)
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    report = json.loads(report_path.read_text())
    settings = checkpoint["settings"]
    if settings["preset"] != preset or report["sensors"] != preset:
        print(f"run or report is not of preset {preset}", file=sys.stderr)
        return 2
    if set(best) != {"config", "model"}:
        print(f"{run_dir / 'best.pt'} is not a plain weights file", file=sys.stderr)
        return 2
    if report["weights"]["sha256"] != sha256(run_dir / "best.pt"):
        print("the report was made with other weights: evaluate the run's best.pt first", file=sys.stderr)
        return 2
    extra = [json.loads(p.read_text()) for p in ([args.imu] if args.imu else []) + list(args.cmu or [])]
    if any(r["weights"]["sha256"] != report["weights"]["sha256"] or r["sensors"] != preset for r in extra):
        print("the --imu and --cmu reports must be evaluations of the same weights and preset", file=sys.stderr)
        return 2
    WEIGHTS_DIR.mkdir(exist_ok=True)
    weights_path = WEIGHTS_DIR / f"{name}.pt"
    shutil.copyfile(run_dir / "best.pt", weights_path)
    flags = {k: v for k, v in settings.items() if k not in ("data_root", "threads", "max_minutes")}
    weights_flag = "" if name == preset else f"--weights aepm/weights/{name}.pt "
    held_out = settings.get("hold_out_calibration", False)
    metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    card = {
        "preset": preset,
        "name": name,
        "command": f"kneestream train --sensors {preset} --seed {settings['seed']}"
        + (" --hold-out-calibration" if held_out else "")
        + " (settings below; resumed across sessions with the same command)",
        "settings": flags,
        "data": "../shared/data, splits in aepm/splits.toml (train split"
        + (" without the calibration subjects" if held_out else "")
        + "; validation for early stopping)",
        "seed": settings["seed"],
        "epochs_trained": checkpoint["state"]["epoch"],
        "best_epoch": checkpoint["state"]["best_epoch"],
        "best_validation_rmse_deg": checkpoint["state"]["best_rmse_deg"],
        "training_wall_s": checkpoint["state"]["wall_s"],
        "windows_per_epoch": settings["windows_per_epoch"],
        "final_training_windows_per_s": metrics[-1]["windows_per_s"],
        "evaluation": {
            "command": f"kneestream evaluate ../shared/data/h36m/S5 --format h36m --sensors {preset} "
            + weights_flag
            + "--report REPORT.json",
            "overall": report["overall"],
            "categories": report["categories"],
        },
        "sha256": sha256(weights_path),
        "size_bytes": weights_path.stat().st_size,
    }
    if args.imu:
        imu = extra.pop(0)
        card["imu_evaluation"] = {
            "command": f"kneestream evaluate ../shared/data/h36m/S5 --format h36m --sensors {preset} {weights_flag}"
            "--input imu --noise mems --seed 0 --report REPORT.json",
            "overall": imu["overall"],
            "categories": imu["categories"],
        }
    if args.cmu:
        card["cmu_evaluation"] = {
            "command": "kneestream evaluate ../shared/data/cmu_bvh/03_01.bvh.gz 03_02.bvh.gz 06_01.bvh.gz --format bvh "
            f"--sensors {preset} {weights_flag}[--input imu --noise mems --seed 0] --report REPORT.json",
            "angles": {Path(k).name: v for k, v in extra[0]["files"].items()},
            "imu": {Path(k).name: v for k, v in extra[1]["files"].items()},
        }
    weights_path.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"{weights_path} ({card['size_bytes']} bytes) and its card")
    return 0


if __name__ == "__main__":
    sys.exit(main())
