"""Where a stream's still N-pose and walk are (``imu_pose.stand_walk_protocol``), from the raw samples.

The streams are read on one grid at the IMU rate, from the protocol's start. A grid time is
still when every sensor's gyroscope rms and accelerometer spread over the ``window_s`` before it
are those of a still sensor (``CalibrationSettings``' limits, as the still pose's check); a still
stretch is a run of them at least ``min_still_s`` long (plus the margins), ended by movement. The
walk is the first ``walk_s`` after a still stretch in which every leg sensor turns at a walking
rms at least; the wearer must not turn in it (the pelvis' rotation about the still pose's
vertical, bias removed, stays within ``max_turn_deg``). A later still stretch before the walk
replaces the earlier one: the protocol is the last stand before the walk.

Each answer depends only on samples up to the end of the walk found (or, for a refusal, the time
limit passed), never on how the samples were batched or in which order the sensors arrived: the
live daemon and an offline evaluation find the same stretches.
"""

from dataclasses import dataclass

import numpy as np

from imu_pose.calibration import CalibrationError, CalibrationSettings

LEG_SEGMENTS = ("l_thigh", "r_thigh", "l_shank", "r_shank")
GAP_S = 0.1  # a longer silence between a sensor's samples is no evidence of stillness or walking


@dataclass(frozen=True)
class StandWalkSettings:
    window_s: float = 0.25  # stillness is judged over this much of each sensor's samples
    margin_s: float = 0.05  # left out at either end of the still stretch (the movement's onset)
    walk_s: float = 2.0  # walking read for the heading
    min_walk_gyro_rms_rad_s: float = 1.0  # every leg sensor, over walk_s (walking: 2-4 rad/s rms)
    max_turn_deg: float = 30.0  # the pelvis' heading range over walk_s (a straight walk sways ±5-8)
    max_still_wait_s: float = 30.0  # no still stretch by then: refused
    max_walk_wait_s: float = 10.0  # no walk this long after the still stretch: refused
    max_buffer_s: float = 60.0  # samples kept while looking (older ones cannot be needed)


@dataclass(frozen=True)
class StandWalkSpans:
    still_s: tuple[float, float]  # the still stretch read for the mountings, margins removed
    walk_s: tuple[float, float]  # the walk read for the heading
    turn_deg: float  # the pelvis' heading range during the walk


class StandWalkFinder:
    """Raw samples per sensor in, the protocol's stretches out once the streams have passed them."""

    def __init__(self, segments: tuple[str, ...], rate_hz: float, start_s: float = 0.0,
                 settings: StandWalkSettings | None = None,
                 still_settings: CalibrationSettings | None = None) -> None:  # fmt: skip
        self.segments, self.rate_hz, self.start_s = segments, rate_hz, start_s
        self.settings = settings or StandWalkSettings()
        self.still_settings = still_settings or CalibrationSettings()
        self.samples: dict[str, list[tuple[np.ndarray, ...]]] = {s: [] for s in segments}
        self._checked_s = -np.inf

    def add(self, segment: str, t_s: np.ndarray, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray,
            mag: np.ndarray | None) -> None:  # fmt: skip
        self.samples[segment].append((t_s, gyr_rad_s, acc_m_s2, mag))

    def joined(self, segment: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """A sensor's samples so far as (N,) times, (N, 3) gyroscope, accelerometer, magnetometer."""
        parts = self.samples[segment]
        if len(parts) > 1:
            mags = [p[3] for p in parts]
            mag = None if any(m is None for m in mags) else np.concatenate(mags)  # type: ignore[arg-type]
            parts[:] = [(*(np.concatenate([p[i] for p in parts]) for i in range(3)), mag)]
        return parts[0]  # type: ignore[return-value]

    def horizon_s(self) -> float:
        """Up to when every sensor has sent samples."""
        return min((p[-1][0][-1] if p else -np.inf) for p in self.samples.values())

    def find(self, check_every_s: float = 0.1) -> StandWalkSpans | None:
        """The stretches once found; None while the streams have not passed them (looked at again
        each ``check_every_s`` of the streams). :class:`CalibrationError` when a time limit passed."""
        horizon = self.horizon_s()
        if not np.isfinite(horizon) or horizon < self._checked_s + check_every_s:
            return None
        self._checked_s = horizon
        found = self._search(horizon)
        if found is None:  # what is older than this can no longer be part of the protocol
            self._forget_before(horizon - self.settings.max_buffer_s)
        return found

    def _forget_before(self, t_s: float) -> None:
        for segment in self.segments:
            if self.samples[segment]:
                t, *signals = self.joined(segment)
                keep = t >= t_s
                if not keep.all():
                    self.samples[segment][:] = [(t[keep], *(None if x is None else x[keep] for x in signals))]

    def _search(self, horizon: float) -> StandWalkSpans | None:
        s, rate = self.settings, self.rate_hz
        first = max(self.start_s, min(self.joined(g)[0][0] for g in self.segments))
        grid = self.start_s + np.arange(np.ceil((first - self.start_s) * rate), np.floor((horizon - self.start_s)
                                        * rate) + 1) / rate  # fmt: skip
        window = max(round(s.window_s * rate), 2)
        if len(grid) <= window:
            return None
        gyr, acc, gap = self._on_grid(grid)  # (S, G, 3), (S, G, 3), (S, G)
        still = self._still(gyr, acc, gap, window)  # (G,) the window ending at each grid time is still
        n_still = round(self.still_settings.min_still_s * rate) + round(2 * s.margin_s * rate) + 2
        ends = _runs(still, window)
        n_walk, n_wait = round(s.walk_s * rate), round(s.max_walk_wait_s * rate)
        for k, (begin, end) in enumerate(ends):
            if end - begin < n_still:
                continue
            next_still = next((b for b, e in ends[k + 1 :] if e - b >= n_still), None)
            bias = gyr[:, begin:end].mean(axis=1)  # (S, 3) each sensor's reading at rest
            last_start = end + n_wait if next_still is None else min(end + n_wait, next_still)
            walk = self._walk(gyr - bias[:, None], gap, end, last_start, n_walk)
            if walk is None and next_still is not None:
                continue  # a later stand: the protocol starts there
            if walk is None and end + n_wait + n_walk <= len(grid):
                raise CalibrationError(f"no walking within {s.max_walk_wait_s:g} s after the still pose")
            if walk is None:
                return None  # the walk may yet come
            up = acc[:, begin:end].mean(axis=1)  # (S, 3) gravity up in each sensor's frame at rest
            turn_deg = self._turn_deg(gyr - bias[:, None], up, walk, n_walk)
            if turn_deg > s.max_turn_deg:
                raise CalibrationError(
                    f"turning while walking: the pelvis turned {turn_deg:.0f} deg in the first "
                    f"{s.walk_s:g} s of the walk (at most {s.max_turn_deg:g})"
                )
            still_s = (float(grid[begin]) + s.margin_s, float(grid[end - 1]) - s.margin_s)
            return StandWalkSpans(still_s, (float(grid[walk]), float(grid[walk]) + s.walk_s), turn_deg)
        standing = bool(still[-1])  # a stand still going on: the walk may follow it
        if not standing and grid[-1] - self.start_s >= s.max_still_wait_s:
            raise CalibrationError(
                f"no still standing pose of {self.still_settings.min_still_s:g} s within the first "
                f"{s.max_still_wait_s:g} s"
            )
        return None

    def _on_grid(self, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        gyr, acc, gap = [], [], []
        for segment in self.segments:
            t, g, a, _ = self.joined(segment)
            gyr.append(np.column_stack([np.interp(grid, t, g[:, i]) for i in range(3)]))
            acc.append(np.column_stack([np.interp(grid, t, a[:, i]) for i in range(3)]))
            after = np.clip(np.searchsorted(t, grid), 1, len(t) - 1)
            gap.append((t[after] - t[after - 1] > GAP_S) | (grid < t[0]))
        return np.stack(gyr), np.stack(acc), np.stack(gap)

    def _still(self, gyr: np.ndarray, acc: np.ndarray, gap: np.ndarray, window: int) -> np.ndarray:
        """(G,) whether the ``window`` grid samples ending at each grid time are still in every sensor
        (False for the first ``window - 1``)."""
        gyro_rms = np.sqrt(_trailing_mean(np.sum(gyr**2, axis=-1), window))  # (S, G)
        acc_var = _trailing_mean(np.sum(acc**2, axis=-1), window) - np.sum(_trailing_mean(acc, window) ** 2, axis=-1)
        in_gap = _trailing_mean(gap.astype(float), window) > 0
        limits = self.still_settings
        still = (gyro_rms < limits.max_gyro_rms_rad_s) & (np.sqrt(np.maximum(acc_var, 0.0)) < limits.max_acc_std_m_s2)
        still = np.all(still & ~in_gap, axis=0)
        still[: window - 1] = False  # no whole window yet
        return still

    def _walk(self, gyr: np.ndarray, gap: np.ndarray, begin: int, end: int, n_walk: int) -> int | None:
        """The first grid index in [begin, end) from which every leg sensor walks for ``n_walk``."""
        legs = [i for i, s in enumerate(self.segments) if s in LEG_SEGMENTS] or list(range(len(self.segments)))
        squared = np.sum(gyr[legs] ** 2, axis=-1)  # (L, G)
        if squared.shape[1] < n_walk:
            return None
        rms = np.sqrt(_trailing_mean(squared, n_walk))[:, n_walk - 1 :]  # windows by their first index
        in_gap = _trailing_mean(gap[legs].astype(float), n_walk)[:, n_walk - 1 :] > 0
        walking = np.all((rms >= self.settings.min_walk_gyro_rms_rad_s) & ~in_gap, axis=0)
        found = np.flatnonzero(walking[begin:end])
        return int(begin + found[0]) if len(found) else None

    def _turn_deg(self, gyr: np.ndarray, up: np.ndarray, walk: int, n_walk: int) -> float:
        pelvis = self.segments.index("pelvis") if "pelvis" in self.segments else 0
        vertical = up[pelvis] / np.linalg.norm(up[pelvis])
        heading = np.cumsum(gyr[pelvis, walk : walk + n_walk] @ vertical) / self.rate_hz
        return float(np.degrees(np.ptp(heading)))


def _trailing_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of the ``n`` values up to each one along the second axis (those before the n-th: 0...)."""
    sums = np.cumsum(x, axis=1)
    out = np.zeros_like(sums)
    out[:, n - 1] = sums[:, n - 1]
    out[:, n:] = sums[:, n:] - sums[:, :-n]
    return out / n


def _runs(still: np.ndarray, window: int) -> list[tuple[int, int]]:
    """The still stretches ``[begin, end)`` in grid samples: a run of still windows from the first
    window's first sample to the last window's last; only runs that ended (movement followed)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    return [(int(b) - window + 1, int(e)) for b, e in zip(edges[::2], edges[1::2], strict=True) if e < len(still)]
