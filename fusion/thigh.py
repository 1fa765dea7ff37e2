"""Thigh-only knee estimator: the residual-limb IMU alone, as a prosthesis without a body suit has it.

Per frame, from the right thigh's orientation (canonical frame, from mocap or the IMU front end):
the sagittal angle θ (the thigh's long axis from the downward vertical, about the thigh's own
left-right axis, hip flexion positive), its rate, and the frontal angle ψ (the long axis's lean
along the left-right axis). Heading never enters, so the wearer may face anywhere. A small MLP
reads the last 0.5 s of them and returns the newest frame's knee flexion as a Gaussian, mean and
log-variance, trained by negative log-likelihood; this is the "small learned regressor" of the
thigh-phase literature (Quintero et al., IEEE TRO 2018 use θ and its integral as the gait phase).

Shapes: F frames, W window frames, 3 features per frame.
"""

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np
import torch
from torch import nn

from aepm.kernels import FASTMATH, float32_array, gelu, linear
from imu_pose import quaternions
from imu_pose.live_frame import unwrapped


def thigh_angles_rad(thigh_quats: np.ndarray) -> np.ndarray:
    """(F, 2) sagittal and frontal angle of the thigh's long axis, from (F, 4) [x, y, z, w]
    orientations (world +Y up)."""
    matrix = quaternions.as_matrix(thigh_quats)  # (F, 3, 3)
    axis = -matrix[:, :, 1]  # hip to knee: the segment's -Y
    lateral_x, lateral_z = matrix[:, 0, 0], matrix[:, 2, 0]  # its +X, on the ground plane
    # forward = lateral x up, horizontal, normalised; sideways = up x forward
    norm = np.maximum(np.hypot(lateral_x, lateral_z), 1e-9)
    forward_x, forward_z = -lateral_z / norm, lateral_x / norm
    sagittal = np.arctan2(axis[:, 0] * forward_x + axis[:, 2] * forward_z, -axis[:, 1])
    frontal = np.arcsin(np.clip(axis[:, 0] * forward_z - axis[:, 2] * forward_x, -1.0, 1.0))
    return np.column_stack([sagittal, frontal])


def thigh_features(thigh_quats: np.ndarray, rate_hz: float) -> np.ndarray:
    """(F, 3) float32 [θ rad, θ rate rad/s, ψ rad] of the thigh's (F, 4) orientations at ``rate_hz``."""
    angles = thigh_angles_rad(thigh_quats)
    sagittal = np.unwrap(angles[:, 0])
    rate = np.zeros_like(sagittal)
    rate[1:] = np.diff(sagittal) * rate_hz  # backward difference: causal
    return np.column_stack([sagittal, rate, angles[:, 1]]).astype(np.float32)


def frame_thigh_features(thigh_quats: np.ndarray, rate_hz: float) -> np.ndarray:
    """(3,) float32: ``thigh_features(thigh_quats, rate_hz)[-1]`` of a live frame's (2, 4) thigh
    orientations (the frame before and the frame), compiled: the service's every frame, where
    numpy's two dozen calls cost 0.1-0.2 ms (``imu_pose.live_frame``)."""
    return _frame_thigh_features(np.ascontiguousarray(thigh_quats, dtype=np.float64), rate_hz).astype(np.float32)


@numba.njit(cache=True)
def _thigh_angles(q: np.ndarray) -> tuple[float, float]:
    """``thigh_angles_rad`` of one [x, y, z, w] quaternion, with the matrix's two columns it reads."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    axis_x, axis_y, axis_z = -(2.0 * (x * y - z * w)), -(1.0 - 2.0 * (x * x + z * z)), -(2.0 * (y * z + x * w))
    lateral_x, lateral_z = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * z - y * w)
    norm = max(math.hypot(lateral_x, lateral_z), 1e-9)
    forward_x, forward_z = -lateral_z / norm, lateral_x / norm
    sagittal = math.atan2(axis_x * forward_x + axis_z * forward_z, -axis_y)
    frontal = math.asin(min(max(axis_x * forward_z - axis_z * forward_x, -1.0), 1.0))
    return sagittal, frontal


@numba.njit(cache=True)
def _frame_thigh_features(thigh_quats: np.ndarray, rate_hz: float) -> np.ndarray:
    before, _ = _thigh_angles(thigh_quats[0])
    sagittal, frontal = _thigh_angles(thigh_quats[1])
    sagittal = unwrapped(before, sagittal)
    return np.array([sagittal, (sagittal - before) * rate_hz, frontal])


@dataclass(frozen=True)
class ThighConfig:
    n_frames: int = 25  # 0.5 s at 50 Hz
    n_features: int = 3
    hidden: int = 128

    def as_dict(self) -> dict:
        return asdict(self)


class ThighRegressor(nn.Module):
    """(B, W, 3) raw feature windows -> mean (B,) and log-variance (B,) of knee flexion in degrees."""

    def __init__(self, config: ThighConfig) -> None:
        super().__init__()
        self.config = config
        self.register_buffer("feature_mean", torch.zeros(config.n_features))
        self.register_buffer("feature_std", torch.ones(config.n_features))
        self.register_buffer("knee_mean_deg", torch.zeros(()))
        self.register_buffer("knee_std_deg", torch.ones(()))
        width = config.n_frames * config.n_features
        self.net = nn.Sequential(
            nn.Linear(width, config.hidden), nn.GELU(), nn.Linear(config.hidden, config.hidden), nn.GELU(),
            nn.Linear(config.hidden, 2),
        )  # fmt: skip

    def forward(self, windows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = ((windows - self.feature_mean) / self.feature_std).flatten(1)  # (B, W·3)
        out = self.net(x)  # (B, 2), in the knee's normalised units
        mean = out[:, 0] * self.knee_std_deg + self.knee_mean_deg
        logvar = out[:, 1] + 2.0 * torch.log(self.knee_std_deg)
        return mean, logvar


@numba.njit(cache=True, fastmath=FASTMATH)
def _gaussian(windows: np.ndarray, stem: tuple, layers: tuple) -> tuple[np.ndarray, np.ndarray]:
    """``ThighRegressor`` on (B, W, 3) raw feature windows -> mean (B,) deg, variance (B,) deg²."""
    feature_mean, feature_std, knee_mean_deg, knee_std_deg = stem
    w1, b1, w2, b2, w3, b3 = layers  # the linear layers' weights transposed (in, out)
    n_windows, n_frames, n_features = windows.shape
    x = np.empty((n_windows, n_frames * n_features), dtype=np.float32)
    for b in range(n_windows):
        for f in range(n_frames):
            for c in range(n_features):
                x[b, f * n_features + c] = (windows[b, f, c] - feature_mean[c]) / feature_std[c]
    out = linear(gelu(linear(gelu(linear(x, w1, b1)), w2, b2)), w3, b3)  # (B, 2), the knee's normalised units
    mean = out[:, 0] * knee_std_deg + knee_mean_deg
    var = np.exp(out[:, 1] + 2.0 * math.log(knee_std_deg))
    return mean, var


class ThighEstimator:
    """The thigh estimator's serving path: the regressor compiled (``aepm.kernels``), one thread.
    Torch's eager forward of so small a network is mostly operator overhead (about 0.2 ms a call),
    and so, after the pause between two frames, is ONNX Runtime's (0.16-0.27 ms)."""

    def __init__(self, model: ThighRegressor) -> None:
        self.config = model.config
        linears = [m for m in model.net if isinstance(m, nn.Linear)]
        self._layers = tuple(a for layer in linears for a in (float32_array(layer.weight.T), float32_array(layer.bias)))
        self._stem = (float32_array(model.feature_mean), float32_array(model.feature_std),
                      float(model.knee_mean_deg), float(model.knee_std_deg))  # fmt: skip
        self.estimate_windows(np.zeros((1, self.config.n_frames, self.config.n_features)))  # compiled now

    def estimate_window(self, window: np.ndarray) -> tuple[float, float]:
        """One (W, 3) window of raw features -> knee flexion mean (deg) and variance (deg²)."""
        return self.estimate_windows(window[None])[0]

    def estimate_windows(self, windows: np.ndarray) -> list[tuple[float, float]]:
        """(B, W, 3) windows (several devices') -> B (mean deg, variance deg²), in one pass."""
        mean, var = _gaussian(np.ascontiguousarray(windows, dtype=np.float32), self._stem, self._layers)
        return list(zip(mean.tolist(), var.tolist(), strict=True))


def feature_windows(features: np.ndarray, n_frames: int) -> np.ndarray:
    """(F, 3) -> (F - W + 1, W, 3): the window ending at each frame from the W-th on."""
    return np.lib.stride_tricks.sliding_window_view(features, n_frames, axis=0).transpose(0, 2, 1)
