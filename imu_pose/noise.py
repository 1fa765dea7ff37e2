"""IMU noise profiles: what a synthetic sensor adds to the ideal signals.

``mems`` uses figures typical of a current consumer MEMS IMU with magnetometer (data-sheet values
of the Bosch BMI270 and BMM150 class, one sigma):

| quantity | gyroscope | accelerometer | magnetometer |
|---|---|---|---|
| noise density | 0.007 deg/s/sqrt(Hz) | 160 ug/sqrt(Hz) | 0.3 uT rms per sample |
| turn-on bias | 0.5 deg/s | 10 mg | - |
| bias random walk | 0.0005 deg/s/sqrt(s) | 0.0001 m/s^2/sqrt(s) | - |
| scale error | 0.5 % | 0.5 % | - |

plus a timestamp jitter of 50 us rms and a 0.1 % chance that a sample is dropped. Data sheets give
offsets as typical bounds (BMI270: zero-g offset ±20 mg, gyroscope ±0.5 deg/s); we read the
accelerometer's as two sigma. The accelerometer offset is the largest source of error in the
front end: a sensor's tilt error is about its offset in g (10 mg: 0.6 deg), and it changes with
the sensor's orientation, so calibration cannot remove it.
"""

from dataclasses import dataclass

import numpy as np

G_M_S2 = 9.81


@dataclass(frozen=True)
class NoiseProfile:
    name: str
    gyro_noise_density_rad_s_sqrt_hz: float = 0.0
    acc_noise_density_m_s2_sqrt_hz: float = 0.0
    mag_noise_ut: float = 0.0
    gyro_bias_rad_s: float = 0.0
    acc_bias_m_s2: float = 0.0
    gyro_bias_walk_rad_s_sqrt_s: float = 0.0
    acc_bias_walk_m_s2_sqrt_s: float = 0.0
    scale_error: float = 0.0
    time_jitter_s: float = 0.0
    drop_probability: float = 0.0

    def corrupt(
        self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray, rate_hz: float, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy copies of one sensor's ideal (N, 3) signals sampled at ``rate_hz``."""
        n = len(gyr)
        sqrt_rate = np.sqrt(rate_hz)
        dt_sqrt = np.sqrt(1.0 / rate_hz)

        def sensor(ideal: np.ndarray, density: float, bias0: float, walk: float) -> np.ndarray:
            scale = 1.0 + rng.normal(0.0, self.scale_error, 3)
            bias = rng.normal(0.0, bias0, 3) + np.cumsum(rng.normal(0.0, walk * dt_sqrt, (n, 3)), axis=0)
            return ideal * scale + bias + rng.normal(0.0, density * sqrt_rate, (n, 3))

        noisy_gyr = sensor(
            gyr, self.gyro_noise_density_rad_s_sqrt_hz, self.gyro_bias_rad_s, self.gyro_bias_walk_rad_s_sqrt_s
        )
        noisy_acc = sensor(acc, self.acc_noise_density_m_s2_sqrt_hz, self.acc_bias_m_s2, self.acc_bias_walk_m_s2_sqrt_s)
        noisy_mag = mag + rng.normal(0.0, self.mag_noise_ut, (n, 3))
        return noisy_gyr, noisy_acc, noisy_mag


NOISE_PROFILES = {
    "none": NoiseProfile("none"),
    "mems": NoiseProfile(
        "mems",
        gyro_noise_density_rad_s_sqrt_hz=np.radians(0.007),
        acc_noise_density_m_s2_sqrt_hz=160e-6 * G_M_S2,
        mag_noise_ut=0.3,
        gyro_bias_rad_s=np.radians(0.5),
        acc_bias_m_s2=0.010 * G_M_S2,
        gyro_bias_walk_rad_s_sqrt_s=np.radians(0.0005),
        acc_bias_walk_m_s2_sqrt_s=1e-4,
        scale_error=0.005,
        time_jitter_s=50e-6,
        drop_probability=0.001,
    ),
}
