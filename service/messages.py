"""Wire format of DESIGN.md as pydantic models: what the service accepts and what it publishes.

Incoming IMU batches are validated strictly: version, shapes, finite numbers, time stamps strictly
increasing, and physical plausibility: a body-worn IMU's full-scale ranges, ±2000 deg/s and ±16 g
per axis (a saturated reading sits at the range; beyond it, with 1 % of slack, it cannot come
from such a device). A batch that fails is rejected as a whole with a one-line reason, which the
service counts by kind: ``not_json``, ``not_finite`` (NaN or infinity), ``implausible`` (beyond
the sensors' ranges), ``time_not_increasing``, ``too_many_samples`` and ``invalid`` (any other
type or shape).
"""

import math
from itertools import pairwise
from typing import Literal

from pydantic import BaseModel, ConfigDict, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

MAX_GYR_RAD_S = 1.01 * math.radians(2000.0)
MAX_ACC_M_S2 = 1.01 * 16 * 9.81
MAX_SAMPLES_PER_BATCH = 1000

Vector = tuple[float, float, float]
REJECTION_KINDS = ("not_json", "not_finite", "implausible", "time_not_increasing", "too_many_samples", "invalid")


class ImuBatch(BaseModel):
    """``kneestream/<device>/imu/<segment>``: ``kneestream.ImuBatch/1``."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    v: Literal[1]
    t: list[float]
    gyr: list[Vector]
    acc: list[Vector]
    mag: list[Vector] | None = None

    @field_validator("t")
    @classmethod
    def _times(cls, t: list[float]) -> list[float]:
        if not 1 <= len(t) <= MAX_SAMPLES_PER_BATCH:
            raise PydanticCustomError(
                "too_many_samples", f"a batch has 1 to {MAX_SAMPLES_PER_BATCH} samples, not {len(t)}"
            )
        if not all(math.isfinite(x) for x in t):
            raise PydanticCustomError("not_finite", "time stamps must be finite")
        if any(b <= a for a, b in pairwise(t)):
            raise PydanticCustomError("time_not_increasing", "time stamps must increase strictly")
        return t

    @field_validator("gyr", "acc", "mag")
    @classmethod
    def _finite(cls, rows: list[Vector] | None) -> list[Vector] | None:
        if rows is not None and not all(math.isfinite(x) for row in rows for x in row):
            raise PydanticCustomError("not_finite", "samples must be finite numbers")
        return rows

    @model_validator(mode="after")
    def _consistent(self) -> "ImuBatch":
        n = len(self.t)
        if len(self.gyr) != n or len(self.acc) != n or (self.mag is not None and len(self.mag) != n):
            raise ValueError(f"gyr, acc and mag must have one row per time stamp ({n})")
        if any(abs(x) > MAX_GYR_RAD_S for row in self.gyr for x in row):
            raise PydanticCustomError("implausible", "gyroscope reading beyond 2000 deg/s")
        if any(abs(x) > MAX_ACC_M_S2 for row in self.acc for x in row):
            raise PydanticCustomError("implausible", "accelerometer reading beyond 16 g")
        return self


def parse_imu_batch(payload: bytes) -> ImuBatch:
    """The batch, or ValueError with a one-line reason (``kind: detail``)."""
    try:
        return ImuBatch.model_validate_json(payload)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        kind = "not_json" if first["type"] == "json_invalid" else first["type"]
        kind = kind if kind in REJECTION_KINDS else "invalid"
        raise ValueError(f"{kind}: {where}: {first['msg']}") from None


class SourceEstimate(BaseModel):
    mean_deg: float
    var_deg2: float


class KneeEstimate(BaseModel):
    """``kneestream/<device>/knee/estimate``: ``kneestream.KneeEstimate/1``."""

    v: Literal[1] = 1
    t: float
    angle_deg: float
    var_deg2: float
    aepm: SourceEstimate | None
    thigh: SourceEstimate | None
    status: Literal["ok", "degraded", "calibrating", "no_input"]
    latency_ms: float


class TruthMessage(BaseModel):
    """``kneestream/<device>/truth/knee``, published by ``kneestream replay``."""

    v: Literal[1] = 1
    t: float
    angle_deg: float
