"""Per-joint error of IMU-derived against mocap-derived joint angles, through the whole front end.

For every recording: a synthetic suit (noise profile, seed), VQF, calibration on its still pose,
the preset's joint tokens; the error of a token is the angle of the rotation between the two.

    python scripts/front_end_error.py [--preset full] [--noise mems] [--seed 0] [FILES or FOLDERS...]

Default recordings: Human3.6M S5 and CMU subjects 3 and 6 (cmu_bvh/03_*, 06_*).
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from aepm.windows import track_from_file, track_from_imu
from imu_pose.datasets import NO_SHARED_DATA, default_data_root, describe
from imu_pose.noise import NOISE_PROFILES
from imu_pose.presets import PRESETS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--preset", default="full", choices=tuple(PRESETS))
    parser.add_argument("--noise", default="mems", choices=tuple(NOISE_PROFILES))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    root = default_data_root() or sys.exit(NO_SHARED_DATA)
    files = args.files or [
        *sorted((root / "h36m/S5").glob("*.txt.xz")),
        *sorted((root / "cmu_bvh").glob("03_*.bvh.gz")),
        *sorted((root / "cmu_bvh").glob("06_*.bvh.gz")),
    ]
    names = PRESETS[args.preset].token_names[1:-1]
    rows = {}
    for path in files:
        file = describe(path)
        if file is None:
            raise SystemExit(f"{path}: not a shared-data recording")
        imu = track_from_imu(file, args.preset, NOISE_PROFILES[args.noise], args.seed)
        mocap = track_from_file(file, args.preset)
        errors = []
        for token in range(1, len(names) + 1):
            relative = Rotation.from_rotvec(imu.tokens[:, token]).inv() * Rotation.from_rotvec(mocap.tokens[:, token])
            errors.append(float(np.degrees(np.sqrt(np.mean(relative.magnitude() ** 2)))))
        rows[f"{file.dataset}/{path.name.split('.')[0]}"] = errors
    print(f"joint-angle RMSE (deg), IMU vs mocap, preset {args.preset}, noise {args.noise}, seed {args.seed}")
    print(f"{'recording':<28}" + "".join(f"{n.split('<-')[0][:11]:>12}" for n in names))
    for name, errors in rows.items():
        print(f"{name:<28}" + "".join(f"{e:>12.1f}" for e in errors))
    groups = {"mean " + dataset: [e for name, e in rows.items() if name.startswith(dataset)] for dataset in
              sorted({name.split("/")[0] for name in rows})}  # fmt: skip
    for label, errors in [*groups.items(), ("mean, all", list(rows.values()))]:
        print(f"{label:<28}" + "".join(f"{e:>12.2f}" for e in np.mean(errors, axis=0)))


if __name__ == "__main__":
    main()
