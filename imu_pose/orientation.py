"""Orientation filter front end: VQF (Laidig & Seel, Information Fusion 2023), batch or streaming.

Why VQF: on the BROAD benchmark of real IMU recordings with optical truth it is the most accurate
published filter (2.9 deg average against 4.96 deg for tuned Madgwick), it estimates gyroscope bias
at rest and in motion, rejects magnetic disturbances, and its maintained C++ core runs far faster
than real time from Python. x-io Fusion (imufusion) is the other well-kept choice; it has no
motion bias estimation.

Quaternions here are [w, x, y, z], sensor-to-earth, earth frame ENU (x east, y north, z up), as
VQF and BROAD give them.
"""

from dataclasses import dataclass

import numpy as np
from vqf import VQF

# The bias of a still gyroscope is its mean reading to within its noise over a few seconds.
STILL_BIAS_SIGMA_RAD_S = float(np.radians(0.02))


@dataclass(frozen=True)
class OrientationSettings:
    """VQF parameters kneestream changes; everything else is VQF's default."""

    # Chosen by leave-one-trial-out cross-validation on the shared BROAD trials (issue 26,
    # scripts/broad_cross_validation.py): every fold chose these; VQF's defaults are 3 s and 9 s.
    # tau_acc 6 s (shipped before, tuned on synthetic suits) was no better than 3 s on BROAD.
    tau_acc_s: float = 3.0
    tau_mag_s: float = 18.0
    # After a gap in a sensor's stream its orientation is stale: the filter restarts (VQF's own
    # start averages the first samples, then its time constants apply) and its sensor is read
    # again ``restart_settle_s`` later. Shorter time constants for a while after the restart
    # (0.2 s, tried before) let gait accelerations tilt the filter, and it then rejected the
    # magnetometer for tens of seconds: errors of 50-70 deg on a shank.
    restart_settle_s: float = 0.0
    mag_disturbance_rejection: bool = True
    rest_bias_estimation: bool = True
    motion_bias_estimation: bool = True

    def vqf_params(self) -> dict:
        return {
            "tauAcc": self.tau_acc_s, "tauMag": self.tau_mag_s,
            "magDistRejectionEnabled": self.mag_disturbance_rejection,
            "restBiasEstEnabled": self.rest_bias_estimation, "motionBiasEstEnabled": self.motion_bias_estimation,
        }  # fmt: skip


class OrientationFilter:
    """One sensor's filter state; feed it samples one at a time or in batches, in time order."""

    def __init__(self, rate_hz: float, *, use_mag: bool = True, settings: OrientationSettings | None = None) -> None:
        if not np.isfinite(rate_hz) or rate_hz <= 0:
            raise ValueError(f"sample rate must be positive, got {rate_hz}")
        self.rate_hz = rate_hz
        self.use_mag = use_mag
        self.settings = settings or OrientationSettings()
        self._vqf = VQF(1.0 / rate_hz, **self.settings.vqf_params())

    def _arrays(self, *signals: np.ndarray | None) -> list[np.ndarray]:
        """Contiguous float64 copies of gyroscope, accelerometer and, where used, magnetometer."""
        if self.use_mag and signals[2] is None:
            raise ValueError("this filter uses the magnetometer: give mag samples or use_mag=False")
        used = signals if self.use_mag else signals[:2]
        return [np.ascontiguousarray(s, dtype=np.float64) for s in used]

    def update_batch(self, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
        """(N, 4) orientations after each of N samples; ``mag`` is ignored without ``use_mag``."""
        return self._quats(self._vqf.updateBatch(*self._arrays(gyr_rad_s, acc_m_s2, mag)))

    def _quats(self, out: dict) -> np.ndarray:
        return out["quat9D"] if self.use_mag else out["quat6D"]

    def restart(self) -> None:
        """Forget the orientation (stale after a gap) but keep the gyroscope bias estimate."""
        bias, sigma = self._vqf.getBiasEstimate()
        self._vqf = VQF(1.0 / self.rate_hz, **self.settings.vqf_params())
        self._vqf.setBiasEstimate(np.ascontiguousarray(bias, dtype=np.float64), float(sigma))

    def settle(
        self, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, mag: np.ndarray | None = None, *, passes: int = 4
    ) -> np.ndarray:
        """Converge on samples of a still sensor, as at calibration; returns the (N, 4) orientations
        of the last pass.

        While still, the mean gyroscope reading is the bias, and the pose can be replayed: the
        filter sees the still samples ``passes`` times, so that the calibration reads converged
        orientations and the motion starts with the bias known (through the whole front end this
        lowers the segment error by ~5 %, more for sensors with a large turn-on bias).
        """
        self._vqf.setBiasEstimate(
            np.ascontiguousarray(np.mean(gyr_rad_s, axis=0), dtype=np.float64), STILL_BIAS_SIGMA_RAD_S
        )
        for _ in range(passes):
            out = self.update_batch(gyr_rad_s, acc_m_s2, mag)
        return out

    def update(self, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
        """(4,) orientation after one sample."""
        self._vqf.update(*self._arrays(gyr_rad_s, acc_m_s2, mag))
        return self._vqf.getQuat9D() if self.use_mag else self._vqf.getQuat6D()


def estimate(
    gyr_rad_s: np.ndarray,
    acc_m_s2: np.ndarray,
    mag: np.ndarray | None,
    rate_hz: float,
    *,
    use_mag: bool = True,
    settings: OrientationSettings | None = None,
) -> np.ndarray:
    """(N, 4) sensor-to-earth quaternions [w, x, y, z], ENU, for a whole recording of one sensor."""
    return OrientationFilter(rate_hz, use_mag=use_mag, settings=settings).update_batch(gyr_rad_s, acc_m_s2, mag)
