"""The vendor-driver view of a robot profile (``configs/robots/<name>.yaml``, the app's
:class:`~culvert_vision.app.profile.RobotProfile`): the typed options of every device whose
backend is one of the ROS 2 driver backends here, and the topics they use.

A profile may mix them with other backends (a ``spot-sdk`` base with ROS 2 cameras); the
driver simulator serves, and these clients use, only the roles given to a driver backend.
Which backends are drivers, their options' types and their simulator counterparts are read
from the app's device registry (an entry with ``driver=True``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from culvert_vision.ros2.drivers.config import GraphConfig, parse_options
from culvert_vision.ros2.drivers.transport import TransportConfig


@dataclass(frozen=True)
class DeviceEntry:
    """One driver device of the profile: its backend's name, its typed options and the
    registry's entry (``entry.simulate`` is its simulator counterpart)."""

    backend: str
    config: Any
    entry: Any = None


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


def driver_backends(backends: Any = None) -> dict[tuple[str, str], Any]:
    """The entries of ``backends`` (None: the app's registry) that are ROS 2 drivers."""
    if backends is None:
        from culvert_vision.app.devices import DEVICE_BACKENDS

        backends = DEVICE_BACKENDS
    return {k: e for k, e in backends.items() if e.driver}


def driver_profile(profile: Any, backends: Any = None) -> DriverProfile | None:
    """The driver view of an app ``RobotProfile``, or None if no role uses a driver backend
    of ``backends`` (None: the app's registry)."""
    from culvert_vision.app.profile import ROLES

    drivers = driver_backends(backends)
    devices: dict[str, DeviceEntry] = {}
    for role in ROLES:
        spec = profile.spec(role)
        entry = drivers.get((role, spec.backend))
        if entry is not None:
            devices[role] = DeviceEntry(spec.backend, entry.configure(spec, profile.where), entry)
    if not devices:
        return None
    src = Path(profile.source) if profile.source else None
    if src is not None and src.is_file():
        text = src.read_text()
    else:  # recorded in a run folder's mission.json: its fields as YAML
        import yaml

        text = yaml.safe_dump(profile.model_dump(), sort_keys=False)
    transport = parse_options(
        TransportConfig, f"{profile.where}: transport", dict(profile.transport)
    )
    graph = parse_options(GraphConfig, f"{profile.where}: graph", dict(profile.graph))
    return DriverProfile(
        profile.name, profile.clock, devices, text, profile.source, graph=graph, transport=transport
    )


def load_driver_profile(name_or_path: str | Path, backends: Any = None) -> DriverProfile:
    """A robot profile (shipped name or YAML) that uses ROS 2 driver backends (of
    ``backends``; None: the app's registry)."""
    from culvert_vision.app.profile import load_robot_profile
    from culvert_vision.errors import ConfigError

    rp = load_robot_profile(name_or_path)
    try:
        dp = driver_profile(rp, backends)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if dp is None:
        raise ConfigError(
            f"{rp.source or rp.name}: no device uses a ROS 2 driver backend "
            f"({', '.join(sorted(b for _r, b in driver_backends(backends)))})"
        )
    return dp
