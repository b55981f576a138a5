"""The vendor-driver view of a robot profile (``configs/robots/<name>.yaml``, the app's
:class:`~culvert_vision.app.profile.RobotProfile`): the typed options of every device whose
backend is one of the ROS 2 driver backends here, and the topics they use.

A profile may mix them with other backends (a ``spot-sdk`` base with ROS 2 cameras); the
driver simulator serves, and these clients use, only the roles given to a driver backend.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from culvert_vision.ros2.drivers.config import (
    GraphConfig,
    JtcConfig,
    PtuConfig,
    SpinnakerConfig,
    SpotRos2Config,
    ZedConfig,
    parse_options,
)
from culvert_vision.ros2.drivers.transport import TransportConfig

#: (role, backend) -> options type: the ROS 2 driver backends (registered in app/devices.py).
DRIVER_BACKENDS: dict[tuple[str, str], type] = {
    ("base", "spot-ros2"): SpotRos2Config,
    ("pan_tilt", "jtc"): JtcConfig,
    ("pan_tilt", "flir-ptu"): PtuConfig,
    ("camera1", "zed-ros2"): ZedConfig,
    ("camera2", "spinnaker-ros2"): SpinnakerConfig,
}


@dataclass(frozen=True)
class DeviceEntry:
    backend: str
    config: Any


@dataclass(frozen=True)
class DriverProfile:
    """The ROS 2 driver devices of a robot profile, typed."""

    name: str
    clock: str
    devices: dict[str, DeviceEntry]  # only the roles on a driver backend
    source: str = ""  # the profile's YAML text (kept in the run folder)
    path: str = ""
    graph: GraphConfig = field(default_factory=GraphConfig)
    transport: TransportConfig = field(default_factory=TransportConfig)

    def topics(self) -> list[str]:
        """Every topic the mission's driver devices use (for a recorder: the mission's)."""
        out: list[str] = []
        for e in self.devices.values():
            fn = getattr(e.config, "topics", None)
            if fn is not None:
                out += [t for t in fn() if t not in out]
        return out

    def config(self, role: str) -> Any:
        return self.devices[role].config


def is_driver_backend(role: str, backend: str) -> bool:
    return (role, backend) in DRIVER_BACKENDS


def driver_options(role: str, backend: str, options: dict[str, Any], where: str) -> Any:
    """The typed options of one driver device (a ``ValueError`` naming the key if wrong)."""
    return parse_options(DRIVER_BACKENDS[(role, backend)], f"{where}: devices.{role}", options)


def driver_profile(profile: Any) -> DriverProfile | None:
    """The driver view of an app ``RobotProfile``, or None if no role uses a driver backend."""
    from culvert_vision.app.profile import ROLES

    where = profile.source or f"robot profile '{profile.name}'"
    devices: dict[str, DeviceEntry] = {}
    for role in ROLES:
        spec = profile.spec(role)
        if is_driver_backend(role, spec.backend):
            devices[role] = DeviceEntry(
                spec.backend, driver_options(role, spec.backend, spec.options, where)
            )
    if not devices:
        return None
    src = Path(profile.source) if profile.source else None
    if src is not None and src.is_file():
        text = src.read_text()
    else:  # recorded in a run folder's mission.json: its fields as YAML
        import yaml

        text = yaml.safe_dump(profile.model_dump(), sort_keys=False)
    transport = parse_options(TransportConfig, f"{where}: transport", dict(profile.transport))
    graph = parse_options(GraphConfig, f"{where}: graph", dict(profile.graph))
    return DriverProfile(
        profile.name, profile.clock, devices, text, profile.source, graph=graph, transport=transport
    )


def load_driver_profile(name_or_path: str | Path) -> DriverProfile:
    """A robot profile (shipped name or YAML) that uses ROS 2 driver backends."""
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.errors import ConfigError

    rp = load_robot_profile(name_or_path)
    try:
        dp = driver_profile(rp)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if dp is None:
        raise ConfigError(
            f"{rp.source or rp.name}: no device uses a ROS 2 driver backend "
            f"({', '.join(sorted(b for _r, b in DRIVER_BACKENDS))})"
        )
    return dp
