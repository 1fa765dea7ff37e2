"""Variance recalibration: what a source says about its spread, mapped to what its errors show.

AEPM's samples spread far less than its errors (best-of-N training rewards a tight cloud near the
truth), a thigh regressor fit by likelihood on its own training subjects is over-confident on new
ones, and a Kalman filter fed estimates whose errors are correlated over many frames believes it
averages them away. Each (the two sources, and the filter's output) gets a variance log-linear in
its own and in D, the mean squared disagreement of the two sources over the last second: when
AEPM and the thigh estimator have long disagreed, one of them is wrong whatever each claims (on
validation, the strongest sign of a large error), and the one more often wrong then should count
for less in the filter. Fitted on held-out recordings (never test data): the likelihood of the
errors there chooses the parameters, then a common factor brings the interval coverages close to
a Gaussian's (see ``fit_variance``).
"""

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from aepm.left_knee_bias import LeftKneeBias

SOURCES = ("aepm", "thigh", "fused")
OPTIONAL_SOURCES = ("left",)  # fitted only where asked (fusion/left_stride.py); absent: the source is off
# What an honest Gaussian variance gives, and the tolerance the system is held to (DESIGN.md).
NOMINAL = {"coverage_1sigma": 0.683, "coverage_2sigma": 0.954, "mean_z2": 1.0}
TOLERANCE = {"coverage_1sigma": 0.05, "coverage_2sigma": 0.03, "mean_z2": 0.25}


# The posture term reads the source's own estimate over this range (deg): a wrong one far outside
# it (a diverged filter) must not blow the variance up or down without bound.
FLEXION_RANGE_DEG = (0.0, 120.0)


@dataclass(frozen=True)
class VarianceModel:
    """var' = exp(log_scale + flexion_gain · F / 100 + out_of_gait_gain · G) · var^var_power ·
    (D + 1)^d_power (deg²), with D the sources' mean squared disagreement (deg²) over the last
    second, F the source's own estimate (deg, clipped to ``FLEXION_RANGE_DEG``) and G 1 where the
    thigh does not move as in gait, else 0. The default returns var itself; the two posture gains
    are 0 unless the fit was asked for them (``fit_variance``'s ``posture``)."""

    log_scale: float = 0.0
    var_power: float = 1.0
    d_power: float = 0.0
    missing_d_deg2: float = 0.0  # D when no frame of the last second had both sources
    flexion_gain: float = 0.0
    out_of_gait_gain: float = 0.0

    def apply(
        self,
        var_deg2: np.ndarray | float,
        disagreement_deg2: np.ndarray | float,
        flexion_deg: np.ndarray | float,
        out_of_gait: np.ndarray | bool,
    ) -> np.ndarray | float:
        d = np.where(np.isfinite(disagreement_deg2), disagreement_deg2, self.missing_d_deg2)
        log_posture = self.flexion_gain * np.clip(flexion_deg, *FLEXION_RANGE_DEG) / 100.0 + (
            self.out_of_gait_gain * np.asarray(out_of_gait, float)
        )
        return (np.exp(self.log_scale + log_posture) * np.power(var_deg2, self.var_power)
                * np.power(d + 1.0, self.d_power))  # fmt: skip


def _weights(n: int, weights: np.ndarray | None) -> np.ndarray:
    return np.full(n, 1.0 / n) if weights is None else np.asarray(weights, float) / np.sum(weights)


def coverage_distance(figures: dict) -> float:
    """How far ``calibration_figures`` lie from a Gaussian's: the squared distances of the ±1σ, ±2σ
    coverage and mean z², each in units of its tolerance."""
    return sum(((figures[k] - NOMINAL[k]) / TOLERANCE[k]) ** 2 for k in NOMINAL)


def _coverage_factor(error_deg: np.ndarray, var_deg2: np.ndarray, w: np.ndarray) -> float:
    """The factor on ``var_deg2`` whose ±1σ, ±2σ coverage and mean z² lie closest to a Gaussian's,
    each in units of its tolerance."""

    def distance(factor: float) -> float:
        return coverage_distance(calibration_figures(error_deg, factor * var_deg2, w))

    factors = np.exp(np.linspace(np.log(0.5), np.log(2.0), 141))
    return float(factors[np.argmin([distance(f) for f in factors])])


@dataclass(frozen=True)
class Posture:
    """What a variance model may read of the posture and the activity, per frame."""

    flexion_deg: np.ndarray  # (N,) the source's own estimate
    out_of_gait: np.ndarray  # (N,) bool: the thigh does not move as in gait


def fit_variance(
    error_deg: np.ndarray,
    var_deg2: np.ndarray,
    disagreement_deg2: np.ndarray,
    weights: np.ndarray | None = None,
    posture: Posture | None = None,
) -> VarianceModel:
    """The model of a source's (or the filter's) variance from its errors where it claims ``var_deg2``.

    The weighted Gaussian NLL, convex in the log-linear parameters, chooses them. Errors of a pose
    estimator are heavier-tailed than a Gaussian (most frames close, some activities far off), so
    the NLL optimum over-covers at ±1σ; a common factor then brings the ±1σ, ±2σ coverages and the
    mean z² closest to a Gaussian's, each in units of its tolerance (``TOLERANCE``). ``weights``:
    per frame, e.g. one over the recording's length so that every recording counts alike, as the
    evaluation's averages do. ``disagreement_deg2`` is NaN where the last second had no frame with
    both sources; those frames read the weighted mean of the others. With ``posture`` the model
    reads the source's own estimate and the gait flag too (``VarianceModel``); without, their gains
    stay 0.
    """
    w = _weights(len(var_deg2), weights)
    error2 = np.asarray(error_deg, float) ** 2
    known = np.isfinite(disagreement_deg2)
    missing = float(np.sum(w[known] * disagreement_deg2[known]) / np.sum(w[known])) if known.any() else 0.0
    d = np.where(known, disagreement_deg2, missing)
    columns = [np.ones(len(d)), np.log(var_deg2), np.log(d + 1.0)]
    if posture is not None:
        columns += [np.clip(posture.flexion_deg, *FLEXION_RANGE_DEG) / 100.0, np.asarray(posture.out_of_gait, float)]
    features = np.column_stack(columns)  # (N, 3), or (N, 5) with the posture

    def nll(params: np.ndarray) -> float:
        log_var = features @ params
        return float(np.sum(w * (log_var + error2 * np.exp(-log_var))))

    start = np.zeros(features.shape[1])
    start[1] = 1.0  # var itself
    params = minimize(nll, start, method="BFGS").x
    factor = _coverage_factor(error_deg, np.exp(features @ params), w)
    gains = (float(params[3]), float(params[4])) if posture is not None else (0.0, 0.0)
    return VarianceModel(float(params[0] + np.log(factor)), float(params[1]), float(params[2]), missing, *gains)


def calibration_figures(error_deg: np.ndarray, var_deg2: np.ndarray, weights: np.ndarray | None = None) -> dict:
    """Coverage of the ±1σ and ±2σ intervals, mean z² and mean NLL of errors under variances
    (weighted means where ``weights`` are given)."""
    var = np.asarray(var_deg2, float)
    z2 = np.asarray(error_deg, float) ** 2 / var
    w = _weights(len(z2), weights)
    return {
        "n_frames": len(z2),
        "coverage_1sigma": float(np.sum(w * (z2 <= 1.0))),
        "coverage_2sigma": float(np.sum(w * (z2 <= 4.0))),
        "mean_z2": float(np.sum(w * z2)),
        "nll": float(np.sum(w * (0.5 * np.log(2 * np.pi * var) + 0.5 * z2))),
    }


@dataclass(frozen=True)
class SourceCalibrations:
    """One calibration per source and the fused variance model, as shipped beside a preset's weights."""

    aepm: VarianceModel = VarianceModel()
    thigh: VarianceModel = VarianceModel()
    fused: VarianceModel = VarianceModel()
    # The left knee half a stride earlier (fusion/left_stride.py): None, the source is not used.
    left: VarianceModel | None = None
    # The correction of AEPM's mean the fit saw (aepm/left_knee_bias.py; None: none). The variances
    # hold for the estimate with it, so whoever applies them applies it too (served_left_knee_bias).
    left_knee_bias: LeftKneeBias | None = None

    def of(self, source: str) -> VarianceModel:
        model = getattr(self, source)
        if model is None:
            raise ValueError(f"no variance model of the {source} source: it is not used with this calibration")
        return model


def save_calibrations(calibrations: SourceCalibrations, record: dict, path: str | Path) -> None:
    """The calibrations plus ``record`` (how they were fitted, and the validation figures)."""
    bias = calibrations.left_knee_bias
    payload = {**record, "left_knee_bias": None if bias is None else asdict(bias),
               "calibrations": {s: asdict(getattr(calibrations, s)) for s in SOURCES + OPTIONAL_SOURCES
                                if getattr(calibrations, s) is not None}}  # fmt: skip
    Path(path).write_text(json.dumps(payload, indent=2, ensure_ascii=False) + "\n")


def load_calibrations(path: str | Path) -> SourceCalibrations:
    try:
        payload = json.loads(Path(path).read_text())
        saved, bias = payload["calibrations"], payload.get("left_knee_bias")
        optional = {s: VarianceModel(**saved[s]) for s in OPTIONAL_SOURCES if s in saved}
        return SourceCalibrations(**{s: VarianceModel(**saved[s]) for s in SOURCES}, **optional,
                                  left_knee_bias=None if bias is None else LeftKneeBias(**bias))  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: not a variance calibration file ({error})") from None


BIAS_CHOICES = ("as-calibrated", "symmetry", "none")
DEFAULT_BIAS_TAU_S = 10.0


def served_left_knee_bias(
    mode: str, tau_s: float | None, calibrations: SourceCalibrations | None
) -> LeftKneeBias | None:
    """The correction to serve: ``as-calibrated`` the one the variance calibration was fitted with
    (none without a calibration, or with one fitted without), ``none``, or ``symmetry`` as asked.
    ``tau_s`` (None: the calibration's, else 10 s) sets its time constant."""
    if mode not in BIAS_CHOICES:
        raise ValueError(f"left-knee bias {mode!r}: choose {', '.join(BIAS_CHOICES)}")
    if mode == "none":
        return None
    if mode == "as-calibrated":
        fitted = calibrations.left_knee_bias if calibrations is not None else None
        return fitted if fitted is None or tau_s is None else replace(fitted, tau_s=tau_s)
    return LeftKneeBias(mode, DEFAULT_BIAS_TAU_S if tau_s is None else tau_s)
