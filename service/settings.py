"""The daemon's configuration: flags over environment (``KNEESTREAM_*``) over a TOML file over
defaults, validated by pydantic-settings; a bad value fails with one line naming the field.

Defaults keep every byte on this machine: Zenoh in peer mode, listening on loopback, multicast
scouting off (it would send packets to the network), no endpoints to connect to.
"""

import re
from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict, TomlConfigSettingsSource

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
DEVICE_NAME = r"^[A-Za-z0-9_-]{1,64}$"
CalibrationProtocol = Literal["tpose-moves", "stand-walk"]


class ServeSettings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="KNEESTREAM_", extra="forbid")

    device: str = Field("demo", pattern=DEVICE_NAME)
    devices: list[str] = Field(default_factory=list)  # several devices, or ["*"] (any); over `device`
    max_devices: int = Field(16, ge=1, le=256)  # devices served at most with "*"
    sensors: Literal["full", "sparse8", "legs4"] = "full"
    weights: Path | None = None  # default: the shipped model of the preset
    thigh: bool = True  # fuse the thigh-only estimator with AEPM
    thigh_weights: Path | None = None  # default: the shipped thigh-only estimator
    variance_calibration: Path | None = None  # default: the shipped one of the preset, where there is one
    imu_rate_hz: float = Field(100.0, gt=0.0, le=2000.0)
    mode: Literal["peer", "client"] = "peer"
    listen: list[str] = Field(default_factory=lambda: [DEFAULT_LISTEN])
    connect: list[str] = Field(default_factory=list)
    use_mag: bool = True
    # How a device's wearer calibrates (docs/wire-format.md): kneestream's own T-pose and moves, or a
    # still N-pose then a walk; per device in calibration_protocols, over this one.
    calibration_protocol: CalibrationProtocol = "tpose-moves"
    calibration_protocols: dict[str, CalibrationProtocol] = Field(default_factory=dict)
    output_rate: Literal["model", "imu"] = "model"  # estimates at 50 Hz, or at the IMU rate (predictions between)
    # AEPM's mean corrected by the wearer's measured left knee (aepm/left_knee_bias.py, a lever of
    # the accuracy issue): by default the correction the variance calibration was fitted with (its
    # variances hold for that estimate), or none, or the symmetry; its slow mean's time constant
    # (None: the calibration's, else 10 s).
    left_knee_bias: Literal["as-calibrated", "symmetry", "none"] = "as-calibrated"
    left_knee_bias_tau_s: float | None = Field(None, gt=0.0, le=3600.0)
    max_queued_messages: int = Field(20_000, ge=100, le=1_000_000)  # beyond: the oldest are dropped
    max_queue_age_s: float = Field(0.5, gt=0.0, le=60.0)  # messages waiting longer are dropped
    max_payload_bytes: int = Field(262_144, ge=1024, le=16_777_216)  # larger messages are refused unread
    input_timeout_s: float = Field(0.3, gt=0.0, le=60.0)  # no message for this long (wall time): no_input
    # The worker thread's SCHED_FIFO priority (1-99; 0: the normal scheduler): the estimates then
    # wait for no other process. Needs CAP_SYS_NICE (or root); without it, a warning and no change.
    worker_priority: int = Field(0, ge=0, le=99)
    zenoh_config: Path | None = None  # a Zenoh JSON5 file (TLS, access control, ...) beneath these settings
    state_dir: Path | None = None  # where calibrations are kept for a restart to resume on (with use_mag)
    calibration_max_age_s: float = Field(8 * 3600.0, gt=0.0)  # older kept calibrations are not resumed
    # An accepted calibration request per device per this many seconds at most (a flood of them
    # would keep the device calibrating for ever).
    calibrate_min_interval_s: float = Field(5.0, ge=0.0, le=3600.0)
    # With devices = ["*"]: a device silent this long gives its slot back (its state and counters
    # go; the counts stay in the daemon's totals).
    device_release_s: float = Field(60.0, gt=0.0, le=86_400.0)

    @field_validator("devices")
    @classmethod
    def _devices(cls, devices: list[str]) -> list[str]:
        if "*" in devices and len(devices) > 1:
            raise ValueError('"*" (any device) stands alone')
        for name in devices:
            if name != "*" and not re.fullmatch(DEVICE_NAME, name):
                raise ValueError(f"{name!r} is no device name (letters, digits, _ and -, up to 64)")
        if len(set(devices)) != len(devices):
            raise ValueError("a device is listed twice")
        return devices

    @field_validator("calibration_protocols")
    @classmethod
    def _protocol_devices(cls, protocols: dict[str, str]) -> dict[str, str]:
        for name in protocols:
            if not re.fullmatch(DEVICE_NAME, name):
                raise ValueError(f"{name!r} is no device name (letters, digits, _ and -, up to 64)")
        return protocols

    def protocol_of(self, device: str) -> str:
        """The calibration protocol of ``device``."""
        return self.calibration_protocols.get(device, self.calibration_protocol)

    @model_validator(mode="after")
    def _output_rate(self) -> "ServeSettings":
        if self.output_rate == "imu" and abs(self.imu_rate_hz / 50.0 - round(self.imu_rate_hz / 50.0)) > 1e-9:
            raise ValueError(f"output_rate imu needs an IMU rate that is a multiple of 50 Hz, not {self.imu_rate_hz:g}")
        return self

    @property
    def served(self) -> list[str]:
        """The devices served: ``devices``, else ``device``; ["*"] for any."""
        return self.devices or [self.device]

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, endpoints: list[str]) -> list[str]:
        for endpoint in endpoints:
            if not endpoint.startswith(("tcp/", "udp/", "tls/", "quic/", "unixsock-stream/")):
                raise ValueError(f"{endpoint!r} is no Zenoh endpoint such as {DEFAULT_LISTEN}")
        return endpoints


def load_settings(config_file: Path | None = None, **flags: object) -> ServeSettings:
    """Settings from ``flags`` (those not None), the environment and ``config_file``; ValueError
    with one line (``field: reason``) when any is invalid."""
    if config_file is not None and not config_file.is_file():
        raise ValueError(f"{config_file}: no such configuration file")

    class FromFile(ServeSettings):
        @classmethod
        def settings_customise_sources(
            cls,
            settings_cls: type[BaseSettings],
            init_settings: PydanticBaseSettingsSource,
            env_settings: PydanticBaseSettingsSource,
            dotenv_settings: PydanticBaseSettingsSource,
            file_secret_settings: PydanticBaseSettingsSource,
        ) -> tuple[PydanticBaseSettingsSource, ...]:
            if config_file is None:
                return init_settings, env_settings
            return init_settings, env_settings, TomlConfigSettingsSource(settings_cls, toml_file=config_file)

    try:
        return FromFile(**{k: v for k, v in flags.items() if v is not None})
    except ValidationError as error:
        first = error.errors()[0]
        field = ".".join(str(p) for p in first["loc"]) or "configuration"
        raise ValueError(f"invalid configuration: {field}: {first['msg']}") from None
    except ValueError as error:  # a TOML file that does not parse
        raise ValueError(f"{config_file}: {str(error).splitlines()[0]}") from None
