"""Front-end accuracy on BROAD (Laidig et al., Data 2021): real IMU recordings with optical truth.

The error of an orientation estimate ``q_imu`` against the truth ``q_opt`` (both sensor-to-earth,
ENU) is the rotation ``q_imu * conj(q_opt)`` in the earth frame, split into heading (its twist
about the vertical) and inclination (the rest); RMSEs are taken over the motion phases
(``movement`` = 1) where the optical truth exists.
"""

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.io
from scipy.spatial.transform import Rotation
from vqf import VQF

from imu_pose.errors import MotionFileError
from imu_pose.orientation import OrientationSettings, estimate

# ahrs' Madgwick filter estimates against North-West-Up; this turn takes its earth frame to ENU.
_NWU_TO_ENU = Rotation.from_euler("z", 90, degrees=True)
MADGWICK_GAIN = 0.041  # the ahrs default for gyroscope, accelerometer and magnetometer


@dataclass(frozen=True)
class BroadTrial:
    name: str
    rate_hz: float
    gyr_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    mag: np.ndarray
    truth_wxyz: np.ndarray
    scored: np.ndarray  # (N,) bool: motion phase with optical truth


@dataclass(frozen=True)
class OrientationError:
    total_deg: float
    heading_deg: float
    inclination_deg: float


def load_trial(path: str | Path) -> BroadTrial:
    path = Path(path)
    try:
        data = scipy.io.loadmat(path)
        gyr, acc, mag = (np.ascontiguousarray(data[k], dtype=float) for k in ("imu_gyr", "imu_acc", "imu_mag"))
        truth = np.asarray(data["opt_quat"], dtype=float)
        movement = np.asarray(data["movement"]).ravel() == 1
        rate_hz = float(np.asarray(data["sampling_rate"]).ravel()[0])
    except FileNotFoundError:
        raise MotionFileError(path, "no such file") from None
    except (ValueError, KeyError, TypeError, OSError) as error:
        raise MotionFileError(path, f"not a BROAD trial ({error})") from None
    n = len(gyr)
    if not (acc.shape == mag.shape == gyr.shape == (n, 3) and truth.shape == (n, 4) and len(movement) == n):
        raise MotionFileError(path, "IMU, truth and movement arrays differ in length or width")
    valid = np.all(np.isfinite(truth), axis=1) & (np.linalg.norm(np.nan_to_num(truth), axis=1) > 0.5)
    truth = np.where(valid[:, None], truth, [1.0, 0.0, 0.0, 0.0])
    return BroadTrial(path.stem, rate_hz, gyr, acc, mag, truth, movement & valid)


def orientation_error(estimate_wxyz: np.ndarray, trial: BroadTrial) -> OrientationError:
    wxyz = estimate_wxyz[trial.scored]
    truth = trial.truth_wxyz[trial.scored]
    error = Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]) * Rotation.from_quat(truth[:, [1, 2, 3, 0]]).inv()
    quats = error.as_quat()  # [x, y, z, w]
    heading = 2.0 * np.arctan2(quats[:, 2], quats[:, 3])
    heading = (heading + np.pi) % (2 * np.pi) - np.pi
    inclination = (Rotation.from_euler("z", -heading[:, None]) * error).magnitude()

    def rmse(angles: np.ndarray) -> float:
        return float(np.degrees(np.sqrt(np.mean(angles**2))))

    return OrientationError(rmse(error.magnitude()), rmse(heading), rmse(inclination))


def madgwick_wxyz(trial: BroadTrial) -> np.ndarray:
    """ahrs' Madgwick filter with its fixed default gain, in ENU."""
    from ahrs.filters import Madgwick  # a benchmark baseline only, not a runtime dependency

    q = Madgwick(gyr=trial.gyr_rad_s, acc=trial.acc_m_s2, mag=trial.mag, frequency=trial.rate_hz, gain=MADGWICK_GAIN).Q
    enu = (_NWU_TO_ENU * Rotation.from_quat(q[:, [1, 2, 3, 0]])).as_quat()
    return enu[:, [3, 0, 1, 2]]


def vqf_defaults_wxyz(trial: BroadTrial) -> np.ndarray:
    """The VQF library with every parameter at its default, whatever kneestream's settings."""
    return VQF(1.0 / trial.rate_hz).updateBatch(trial.gyr_rad_s, trial.acc_m_s2, trial.mag)["quat9D"]


def benchmark(paths: list[Path], settings: OrientationSettings) -> dict:
    """Per trial and on average: ours, VQF with its defaults and Madgwick, 9-axis."""
    filters = {
        "kneestream": lambda t: estimate(t.gyr_rad_s, t.acc_m_s2, t.mag, t.rate_hz, settings=settings),
        "vqf_defaults": vqf_defaults_wxyz,
        "madgwick": madgwick_wxyz,
    }
    trials: dict[str, dict] = {}
    for path in paths:
        trial = load_trial(path)
        trials[trial.name] = {name: asdict(orientation_error(run(trial), trial)) for name, run in filters.items()}
    average = {
        name: {
            key: float(np.mean([t[name][key] for t in trials.values()])) for key in asdict(OrientationError(0, 0, 0))
        }
        for name in filters
    }
    return {"settings": asdict(settings), "trials": trials, "average": average}


def table(report: dict) -> str:
    names = list(report["average"])
    header = "trial".ljust(40) + "".join(f"{n:>30}" for n in names)
    lines = [header, " " * 40 + "".join(f"{'total  heading  inclin.':>30}" for _ in names)]
    for trial, row in [*report["trials"].items(), ("average", report["average"])]:
        cells = "".join(
            f"{row[n]['total_deg']:>14.2f}{row[n]['heading_deg']:>8.2f}{row[n]['inclination_deg']:>8.2f}" for n in names
        )
        lines.append(trial[:40].ljust(40) + cells)
    return "\n".join(lines)


# Leave-one-trial-out selection of the filter's settings (issue 26). The grid covers every VQF
# parameter kneestream sets, in the order VQF's defaults first, then the tau_acc 6 s kneestream
# shipped before: a tie in a fold's training mean goes to the earlier entry.
VQF_DEFAULTS = OrientationSettings(tau_acc_s=3.0, tau_mag_s=9.0)
TAU_ACC_6 = OrientationSettings(tau_acc_s=6.0, tau_mag_s=9.0)
TAU_ACC_GRID_S = (1.5, 3.0, 4.5, 6.0, 9.0)
TAU_MAG_GRID_S = (4.5, 9.0, 18.0)


def settings_grid() -> list[OrientationSettings]:
    """VQF's defaults, tau_acc 6 s, then tau_acc x tau_mag x the three switches (on/off each)."""
    grid = [VQF_DEFAULTS, TAU_ACC_6]
    for tau_acc in TAU_ACC_GRID_S:
        for tau_mag in TAU_MAG_GRID_S:
            for switches in np.ndindex(2, 2, 2):
                rest, motion, mag = (not bool(s) for s in switches)
                settings = OrientationSettings(
                    tau_acc_s=tau_acc, tau_mag_s=tau_mag, rest_bias_estimation=rest,
                    motion_bias_estimation=motion, mag_disturbance_rejection=mag,
                )  # fmt: skip
                if settings not in grid:
                    grid.append(settings)
    return grid


def settings_label(settings: OrientationSettings) -> str:
    """Short name: tau_acc/tau_mag, then the switches that are off."""
    off = [
        name
        for name, on in (
            ("-restbias", settings.rest_bias_estimation),
            ("-motionbias", settings.motion_bias_estimation),
            ("-magrej", settings.mag_disturbance_rejection),
        )
        if not on
    ]
    return f"acc{settings.tau_acc_s:g}/mag{settings.tau_mag_s:g}" + "".join(off)


def error_table(trials: list[BroadTrial], grid: list[OrientationSettings]) -> np.ndarray:
    """(settings, trials, 3) errors in deg: total, heading, inclination."""
    errors = np.empty((len(grid), len(trials), 3))
    for i, settings in enumerate(grid):
        for j, trial in enumerate(trials):
            q = estimate(trial.gyr_rad_s, trial.acc_m_s2, trial.mag, trial.rate_hz, settings=settings)
            errors[i, j] = list(asdict(orientation_error(q, trial)).values())
    return errors


def leave_one_trial_out(total_deg: np.ndarray) -> np.ndarray:
    """For each left-out trial j, the settings index with the lowest mean total error over the
    other trials (ties: the earlier index). ``total_deg`` is (settings, trials)."""
    n_trials = total_deg.shape[1]
    if n_trials < 2:
        raise ValueError("leave-one-trial-out needs at least two trials")
    training_mean = (total_deg.sum(axis=1, keepdims=True) - total_deg) / (n_trials - 1)
    return np.argmin(training_mean, axis=0)


def shipped_choice(chosen: np.ndarray, cv_mean_deg: float, defaults_mean_deg: float, margin_deg: float) -> int:
    """The rule fixed before the figure: the settings chosen by the most folds (ties: the earlier
    index) if the cross-validated mean beats VQF's defaults' (index 0) by more than
    ``margin_deg``, else VQF's defaults."""
    counts = np.bincount(chosen)
    return int(np.argmax(counts)) if cv_mean_deg < defaults_mean_deg - margin_deg else 0
