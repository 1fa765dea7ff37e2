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
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

MAX_GYR_RAD_S = 1.01 * math.radians(2000.0)
MAX_ACC_M_S2 = 1.01 * 16 * 9.81
MAX_SAMPLES_PER_BATCH = 1000

# Finite numbers and the sensors' ranges are checked in pydantic's core as the JSON is read (a
# third of the time Python validators took, per message, of which the service reads hundreds a
# second per device); the reasons are named in ``parse_imu_batch``.
Finite = Annotated[float, Field(allow_inf_nan=False)]
GyrAxis = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_GYR_RAD_S, le=MAX_GYR_RAD_S)]
AccAxis = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_ACC_M_S2, le=MAX_ACC_M_S2)]
REJECTION_KINDS = ("not_json", "not_finite", "implausible", "time_not_increasing", "too_many_samples", "invalid")
_OUT_OF_RANGE = {"gyr": "gyroscope reading beyond 2000 deg/s", "acc": "accelerometer reading beyond 16 g"}


class ImuBatch(BaseModel):
    """``kneestream/<device>/imu/<segment>``: ``kneestream.ImuBatch/1``. Strict, as the wire format
    says: numbers are JSON numbers (``"12.3"`` or ``true`` is no time stamp), ``v`` the integer 1."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    v: Annotated[StrictInt, Field(ge=1, le=1)]
    t: list[Finite]
    gyr: list[tuple[GyrAxis, GyrAxis, GyrAxis]]
    acc: list[tuple[AccAxis, AccAxis, AccAxis]]
    mag: list[tuple[Finite, Finite, Finite]] | None = None

    @field_validator("t")
    @classmethod
    def _times(cls, t: list[float]) -> list[float]:
        if not 1 <= len(t) <= MAX_SAMPLES_PER_BATCH:
            raise PydanticCustomError(
                "too_many_samples", f"a batch has 1 to {MAX_SAMPLES_PER_BATCH} samples, not {len(t)}"
            )
        if any(b <= a for a, b in pairwise(t)):
            raise PydanticCustomError("time_not_increasing", "time stamps must increase strictly")
        return t

    @model_validator(mode="after")
    def _consistent(self) -> "ImuBatch":
        n = len(self.t)
        if len(self.gyr) != n or len(self.acc) != n or (self.mag is not None and len(self.mag) != n):
            raise ValueError(f"gyr, acc and mag must have one row per time stamp ({n})")
        return self


def parse_imu_batch(payload: bytes) -> ImuBatch:
    """The batch, or ValueError with a one-line reason (``kind: detail``)."""
    try:
        return ImuBatch.model_validate_json(payload, strict=True)  # JSON numbers only, as the wire says
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        kind, message = first["type"], first["msg"]
        if kind == "finite_number":
            kind, message = "not_finite", "samples and time stamps must be finite numbers"
        elif kind in ("less_than_equal", "greater_than_equal") and first["loc"][0] in _OUT_OF_RANGE:
            kind, message = "implausible", _OUT_OF_RANGE[str(first["loc"][0])]
        elif kind == "json_invalid":
            kind = "not_json"
        kind = kind if kind in REJECTION_KINDS else "invalid"
        raise ValueError(f"{kind}: {where}: {message}") from None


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


class CalibrationEvent(BaseModel):
    """``kneestream/<device>/calibration``: ``kneestream.CalibrationEvent/1``, published by the daemon
    as a device's calibration changes, so that a recording or a viewer can tell when and why."""

    v: Literal[1] = 1
    t: float  # the device's sensor time at the event (the newest sample the daemon had)
    event: Literal["requested", "started", "calibrated", "resumed", "refused"]
    detail: str | None = None


class TruthMessage(BaseModel):
    """``kneestream/<device>/truth/knee``, published by ``kneestream replay``."""

    v: Literal[1] = 1
    t: float
    angle_deg: float
