"""Robot profiles: one YAML file per robot in ``configs/robots/``, naming a backend for each
device role and the thresholds of its safety checks.

.. code-block:: yaml

    name: spot-lab
    clock: wall                      # sim: a simulated clock; wall: the robot's real time
    devices:
      base: {backend: spot, hostname: 192.168.80.3}
      pan_tilt: {backend: sim}
      camera1: {backend: sim}
      camera2: {backend: sim}
      lights: {backend: sim}
    safety: {min_battery_percent: 20, max_step_m: 6.0, max_slip_m: 0.3}

A typo (a key, a role, a backend name) is a :class:`~culvert_vision.errors.ConfigError` that
names the file and the key and suggests the fix.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from culvert_vision.config.loader import did_you_mean, load_model, packaged_config_path
from culvert_vision.errors import ConfigError

#: The device roles of a robot, in the order they are built (cameras last: a simulated camera
#: renders from the configured base's pose, lit by the configured lights).
ROLES: tuple[str, ...] = ("base", "pan_tilt", "lights", "camera1", "camera2")
DEFAULT_PROFILE = "sim"


class DeviceSpec(BaseModel):
    """One device: its backend's name and that backend's options (every other key)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    backend: str

    @property
    def options(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class DevicesConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    base: DeviceSpec
    pan_tilt: DeviceSpec
    camera1: DeviceSpec
    camera2: DeviceSpec
    lights: DeviceSpec


class SafetyConfig(BaseModel):
    """Thresholds of the robot's safety checks; None: not checked on this robot."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_battery_percent: float | None = Field(default=None, ge=0, le=100)
    max_step_m: float | None = Field(default=None, gt=0)  # longest one axial move commanded
    max_slip_m: float | None = Field(default=None, gt=0)  # odometry vs commanded, per move
    #: below this charge the mission stops inspecting and walks back to the entrance portal
    return_battery_percent: float | None = Field(default=None, ge=0, le=100)

    @model_validator(mode="after")
    def _return_below_start(self) -> SafetyConfig:
        lo, start = self.return_battery_percent, self.min_battery_percent
        if lo is not None and start is not None and lo >= start:
            raise ValueError(
                f"return_battery_percent ({lo:g}) must be below min_battery_percent ({start:g}): "
                "a mission that may start must not have to turn back at once"
            )
        return self


class RobotProfile(BaseModel):
    """A robot: a backend per device role, its clock and its safety thresholds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    clock: str = "sim"  # a name in app.devices.CLOCKS: sim (never waits), wall
    devices: DevicesConfig
    safety: SafetyConfig = SafetyConfig()
    #: how camera frames travel from ROS 2 drivers (ros2.drivers.transport.TransportConfig:
    #: kind shm|udp, segment_mb, socket_buffer_mb); unused by other backends
    transport: dict[str, Any] = Field(default_factory=dict)
    #: how the mission joins the drivers' graph (ros2.drivers.config.GraphConfig:
    #: discovery_timeout_s, match_settle_s, clock_probe_s); unused by other backends
    graph: dict[str, Any] = Field(default_factory=dict)
    #: where it was loaded from (set by :func:`load_robot_profile`, for messages)
    source: str = Field(default="", exclude=True)

    @property
    def where(self) -> str:
        """The file it came from, for messages."""
        return self.source or f"robot profile '{self.name}'"

    def spec(self, role: str) -> DeviceSpec:
        spec: DeviceSpec = getattr(self.devices, role)
        return spec


def profiles_dir() -> Path:
    return packaged_config_path("robots")


def shipped_profiles() -> list[str]:
    """Names of the profiles in ``configs/robots/``."""
    return sorted(p.stem for p in profiles_dir().glob("*.yaml"))


def profile_path(name_or_path: str | Path | None) -> Path:
    """The file of a shipped profile's name, or the path as given (a ``.yaml`` file)."""
    if name_or_path is None:
        name_or_path = DEFAULT_PROFILE
    s = str(name_or_path)
    if s.endswith((".yaml", ".yml")) or "/" in s:
        return Path(s)
    path = profiles_dir() / f"{s}.yaml"
    if not path.is_file():
        names = shipped_profiles()
        raise ConfigError(
            f"no robot profile '{s}'{did_you_mean(s, names)}; shipped: {', '.join(names)}, "
            "or give a YAML path"
        )
    return path


def load_robot_profile(name_or_path: str | Path | None = None) -> RobotProfile:
    """Load a robot profile by shipped name (``sim``) or path."""
    path = profile_path(name_or_path)
    profile = load_model(path, RobotProfile)
    return profile.model_copy(update={"source": str(path)})


__all__ = [
    "DEFAULT_PROFILE",
    "ROLES",
    "DeviceSpec",
    "RobotProfile",
    "SafetyConfig",
    "load_robot_profile",
    "profile_path",
    "shipped_profiles",
]
