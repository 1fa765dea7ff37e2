"""The sensor presets beside the paper's joint-quantity and CMU tables.

    python scripts/preset_tables.py REPORT.json...

Each report is ``kneestream evaluate`` of a shipped model, on Human3.6M S5 or on CMU subjects 3
and 6 (``cmu_bvh/03_01``, ``03_02``, ``06_01``), from either input. Prints Markdown: per report,
the knee's flexion RMSE, euler3 RMSE and the paper code's measure (the frame RMS of the three
Euler errors, averaged over frames), beside the paper's figure for the nearest number of joints
(S5: 15 for ``paper`` and ``full``, 8 for ``sparse8``, 4 for ``legs4``) or for the CMU subject.
Then, per S5 report, the paper code's measure over the actions none of whose files has a copy
among the shared data's other files (``aepm.splits.copies_of_test_files``), beside the paper's
figures for the same actions: for models trained before those copies left the training data.
"""

import json
import sys
from pathlib import Path

import numpy as np

from aepm.paper_results import CMU_MEAN_RMSE_DEG, H36M_S5_MEAN_RMSE_DEG, JOINT_QUANTITY_MEAN_RMSE_DEG
from aepm.splits import copies_of_test_files
from imu_pose.datasets import require_data_root

# The paper's input joints nearest to each preset's tokens (the paper's joint-quantity table):
# `sparse8` holds the paper's 8-joint set (root, hips, left knee, lower back, neck, shoulders)
# and `legs4` its 4-joint set (hips, left knee, lower back: our pelvis carries the last).
NEAREST_PAPER_JOINTS = {"paper": 15, "full": 15, "sparse8": 8, "legs4": 4}
CMU_SUBJECT = {"03": "uneven terrain (subject 3)", "06": "basketball (subject 6)"}
MEASURES = ("mean_rmse_deg", "euler3_rmse_deg", "euler3_frame_rms_deg")


def _cells(scores: dict) -> str:
    return " | ".join("–" if scores.get(m) is None else f"{scores[m]:.2f}" for m in MEASURES)


def _model(report: dict) -> str:
    """The weights' name (a shipped model's is its file's, a run's best its folder's), with the
    preset where they differ."""
    path = Path(report["weights"]["path"])
    name = path.parent.name if path.stem == "best" else path.stem
    return name if name.startswith(report["sensors"]) else f"{name} ({report['sensors']})"


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    try:
        reports = [json.loads(Path(p).read_text()) for p in sys.argv[1:]]
        copied = {Path(path).name for path in copies_of_test_files(require_data_root())}
    except (OSError, ValueError) as error:
        print(f"preset_tables: {error}", file=sys.stderr)
        return 2
    print("Knee error (deg), last-frame protocol. S5: the average over its 13 actions (the paper's over 15).\n")
    print("| model | input | S5 flexion RMSE | euler3 RMSE | euler3 frame RMS | walking flexion RMSE "
          "| euler3 RMSE | euler3 frame RMS | paper (its joints) |")  # fmt: skip
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for report in reports:
        if "walking" not in report["categories"]:
            continue  # not an S5 report
        joints = NEAREST_PAPER_JOINTS[report["sensors"]]
        paper = f"{JOINT_QUANTITY_MEAN_RMSE_DEG[joints]:.2f} ({joints})"
        walking = _cells(report["categories"]["walking"])
        print(f"| {_model(report)} | {report['input']} | {_cells(report['overall'])} | {walking} | {paper} |")
    print("\n| model | input | CMU recording | flexion RMSE | euler3 RMSE | euler3 frame RMS | paper |")
    print("|---|---|---|---:|---:|---:|---:|")
    for report in reports:
        for path, scores in report["files"].items():
            name = Path(path).name.split(".")[0]
            subject = CMU_SUBJECT.get(name.split("_")[0]) if "cmu" in path else None
            if subject is not None:
                paper = CMU_MEAN_RMSE_DEG[subject]
                print(f"| {_model(report)} | {report['input']} | {name} | {_cells(scores)} | {paper:.2f} |")
    _clean_actions(reports, copied)
    return 0


def _clean_actions(reports: list[dict], copied: set[str]) -> None:
    """The paper code's measure over the S5 actions with no copied file, ours beside the paper's."""
    for report in reports:
        if "walking" not in report["categories"]:
            continue
        touched = {report["files"][path]["category"] for path in report["files"] if Path(path).name in copied}
        actions = [a for a in report["categories"] if a in H36M_S5_MEAN_RMSE_DEG and a not in touched]
        ours = [report["categories"][a]["euler3_frame_rms_deg"] for a in actions]
        paper = [H36M_S5_MEAN_RMSE_DEG[a] for a in actions]
        better = sum(o < q for o, q in zip(ours, paper, strict=True))
        print(
            f"\n{_model(report)}, {report['input']}: over the {len(actions)} actions without copies (not "
            f"{', '.join(sorted(touched))}), euler3 frame RMS {np.mean(ours):.2f} against the paper's "
            f"{np.mean(paper):.2f}, lower in {better} of {len(actions)}."
        )


if __name__ == "__main__":
    raise SystemExit(main())
