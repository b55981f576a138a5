"""The ``spot-sdk`` base's profile (the ``base:`` block of a robot profile) and its credentials.

Credentials never live in a profile: they come from the environment, with the SDK's own
convention (``BOSDYN_CLIENT_USERNAME``, ``BOSDYN_CLIENT_PASSWORD``), and are held only as long
as authentication takes. :class:`SpotCredentials` redacts itself in ``repr`` and ``str``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from culvert_vision.errors import ConfigError, UserError

USERNAME_ENV = "BOSDYN_CLIENT_USERNAME"
PASSWORD_ENV = "BOSDYN_CLIENT_PASSWORD"


class SpotSetupError(UserError, ValueError):
    """Something the operator must fix before the robot can be used (credentials missing, a CA
    file that does not exist, a login the robot refuses). The message names it and the fix."""


@dataclass(frozen=True)
class SpotCredentials:
    username: str
    password: str = field(repr=False)

    def __repr__(self) -> str:
        return "SpotCredentials(<redacted>)"

    __str__ = __repr__

    @classmethod
    def from_env(cls, environ: Mapping[str, str]) -> SpotCredentials:
        user = environ.get(USERNAME_ENV, "")
        pw = environ.get(PASSWORD_ENV, "")
        missing = [n for n, v in ((USERNAME_ENV, user), (PASSWORD_ENV, pw)) if not v]
        if missing:
            raise SpotSetupError(
                f"no robot credentials: set {' and '.join(missing)} in the environment "
                "(the Spot SDK's convention; credentials are never read from a profile)"
            )
        return cls(user, pw)


class SpotSdkConfig(BaseModel):
    """How to reach a Spot and how it may move in a culvert. Speeds in m/s and rad/s,
    distances in m, times in s; ``max_heading_deg`` in degrees (a config file's unit)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = Field(description="the robot's address (or its payload port's)")
    port: int | None = Field(None, ge=1, le=65535, description="secure port; None: 443")
    ca_file: Path | None = Field(
        None, description="the robot's CA certificate; None: the one bosdyn-client ships"
    )
    client_name: str = "culvert-vision"
    take_lease: bool = Field(
        False, description="take the body lease from whoever holds it (else acquire or fail)"
    )
    estop: Literal["register", "require-external"] = Field(
        "register",
        description="with no active E-Stop endpoint: register our own (software E-Stop that "
        "cuts power if this process stops checking in) or refuse to power on",
    )
    estop_timeout_s: float = Field(9.0, gt=0)
    # motion
    max_speed_m_s: float = Field(0.3, gt=0)
    max_lateral_speed_m_s: float = Field(0.15, gt=0)
    max_yaw_rate_rad_s: float = Field(0.4, gt=0)
    max_step_m: float = Field(3.0, gt=0, description="no single commanded move is longer")
    culvert_length_m: float | None = Field(
        None, gt=0, description="targets are clamped into [0, length]; None: the mission's"
    )
    start_x_m: float = Field(0.0, description="x_S of the body where the mission starts")
    arrive_tolerance_m: float = Field(0.05, gt=0)
    slip_tolerance_m: float = Field(0.3, gt=0)
    gait_start_s: float = Field(1.0, ge=0, description="start-up of the gait before it moves")
    max_lateral_m: float = Field(0.25, gt=0, description="off the culvert axis: a fault")
    max_heading_deg: float = Field(20.0, gt=0, le=180)
    # watchdog and timing
    command_horizon_s: float = Field(
        2.0, gt=0, le=10, description="each trajectory ends this long after it is sent"
    )
    renew_every_s: float = Field(0.5, gt=0, description="resend the trajectory this often")
    poll_s: float = Field(0.1, gt=0)
    rpc_timeout_s: float = Field(2.0, gt=0)
    time_sync_timeout_s: float = Field(5.0, gt=0)
    power_timeout_s: float = Field(20.0, gt=0)
    stand_timeout_s: float = Field(10.0, gt=0)
    # safety
    min_battery_percent: float = Field(30.0, ge=0, le=100)
    safe_state: Literal["stop", "sit"] = Field(
        "stop", description="what stop() leaves: standing still, or sitting down"
    )
    power_off_at_end: bool = True

    @field_validator("ca_file")
    @classmethod
    def _ca_exists(cls, v: Path | None) -> Path | None:
        if v is not None and not Path(v).expanduser().is_file():
            raise ValueError(f"CA file {v} does not exist (give the robot's CA certificate, PEM)")
        return None if v is None else Path(v).expanduser()

    @field_validator("renew_every_s")
    @classmethod
    def _renew_positive(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("renew_every_s must be finite")
        return v

    def model_post_init(self, __context: object) -> None:
        if self.renew_every_s >= self.command_horizon_s:
            raise ValueError(
                f"renew_every_s ({self.renew_every_s}) must be shorter than command_horizon_s "
                f"({self.command_horizon_s}), or a trajectory lapses between renewals"
            )

    @property
    def max_heading_rad(self) -> float:
        return math.radians(self.max_heading_deg)

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port or 443}"


#: Base options a robot profile keeps under ``safety:`` instead (one place for each
#: threshold): base option -> safety key.
SAFETY_OWNED = {
    "min_battery_percent": "min_battery_percent",
    "max_step_m": "max_step_m",
    "slip_tolerance_m": "max_slip_m",
}


def reject_safety_keys(options: Mapping[str, Any], *, where: str) -> None:
    """A threshold of :data:`SAFETY_OWNED` given as a base option is a :class:`ConfigError`
    that says where it belongs."""
    for key, safety_key in SAFETY_OWNED.items():
        if key in options:
            raise ConfigError(
                f"{where}: devices.base.{key}: the robot's safety thresholds live under "
                f"safety: (set safety.{safety_key} instead)"
            )


def config_from_profile(
    options: Mapping[str, Any], safety: Mapping[str, float | None], *, where: str
) -> SpotSdkConfig:
    """The base's config from a robot profile: ``devices.base`` options (``backend`` aside)
    and the profile's ``safety:`` thresholds, which win (a threshold set in both places is an
    error, as is any invalid value, each naming the file and the key)."""
    reject_safety_keys(options, where=where)
    values = dict(options)
    for key, safety_key in SAFETY_OWNED.items():
        if safety.get(safety_key) is not None:
            values[key] = safety[safety_key]
    try:
        return SpotSdkConfig(**values)
    except ValidationError as exc:
        problems = "; ".join(
            f"{where}: devices.base.{'.'.join(str(p) for p in e['loc']) or 'options'}: {e['msg']}"
            for e in exc.errors()
        )
        raise ConfigError(problems) from None
