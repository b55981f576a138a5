"""Robot profiles for the vendors' ROS 2 drivers (``configs/robots/<name>.yaml``): per device,
a backend and its options (every name the driver uses). Loaded into typed configs here; the
robot is built from them by :func:`culvert_vision.ros2.drivers.make_driver_robot`.

Format::

    name: spot-ros2-zed-flir
    ros2: {clock: auto}                    # GraphConfig
    devices:
      base:     {backend: spot-ros2, spot_name: ""}          # SpotRos2Config
      pan_tilt: {backend: jtc, action: /gimbal_.../follow_joint_trajectory}  # JtcConfig
      camera1:  {backend: zed-ros2, node: /zed/zed_node}     # ZedConfig
      camera2:  {backend: spinnaker-ros2, node: /flir_camera} # SpinnakerConfig
      lights:   {backend: none}
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from culvert_vision.ros2.drivers.config import (
    GraphConfig,
    JtcConfig,
    NoLightsConfig,
    ProfileError,
    SpinnakerConfig,
    SpotRos2Config,
    ZedConfig,
    parse_options,
)

#: role -> backend name -> options type: the ROS 2 driver backends of each device.
DRIVER_BACKENDS: dict[str, dict[str, type]] = {
    "base": {"spot-ros2": SpotRos2Config},
    "pan_tilt": {"jtc": JtcConfig},
    "camera1": {"zed-ros2": ZedConfig},
    "camera2": {"spinnaker-ros2": SpinnakerConfig},
    "lights": {"none": NoLightsConfig},
}
ROLES = tuple(DRIVER_BACKENDS)


@dataclass(frozen=True)
class DeviceEntry:
    backend: str
    config: Any


@dataclass(frozen=True)
class DriverProfile:
    """A robot on the vendors' drivers: the graph options and one entry per device."""

    name: str
    ros2: GraphConfig
    devices: dict[str, DeviceEntry]
    source: str = ""  # the YAML text it was read from (recorded in the run folder)

    def topics(self) -> list[str]:
        """Every topic the mission's devices use (for a recorder: these are the mission's)."""
        out: list[str] = []
        for e in self.devices.values():
            fn = getattr(e.config, "topics", None)
            if fn is not None:
                out += [t for t in fn() if t not in out]
        return out


def parse_profile(data: Any, source: str = "profile") -> DriverProfile:
    """A profile from its YAML data; any mistake is a :class:`ProfileError` naming it."""
    if not isinstance(data, dict):
        raise ProfileError(f"{source}: a robot profile is a mapping with name and devices")
    unknown = sorted(set(data) - {"name", "description", "ros2", "devices"})
    if unknown:
        raise ProfileError(
            f"{source}: unknown key(s) {unknown}; a profile has name, description, ros2, devices"
        )
    devices = data.get("devices")
    if not isinstance(devices, dict):
        raise ProfileError(f"{source}: 'devices' must map each of {list(ROLES)} to a backend")
    missing = [r for r in ROLES if r not in devices]
    extra = sorted(set(devices) - set(ROLES))
    if missing or extra:
        raise ProfileError(
            f"{source}: devices must be exactly {list(ROLES)}"
            + (f"; missing {missing}" if missing else "")
            + (f"; unknown {extra}" if extra else "")
        )
    entries: dict[str, DeviceEntry] = {}
    for role in ROLES:
        spec = devices[role]
        if not isinstance(spec, dict) or "backend" not in spec:
            raise ProfileError(f"{source}: devices.{role} needs a backend")
        opts = dict(spec)
        backend = opts.pop("backend")
        kinds = DRIVER_BACKENDS[role]
        if backend not in kinds:
            raise ProfileError(
                f"{source}: devices.{role}.backend {backend!r} is not a ROS 2 driver backend; "
                f"use one of {sorted(kinds)}"
            )
        entries[role] = DeviceEntry(
            backend, parse_options(kinds[backend], f"{source}: devices.{role}", opts)
        )
    ros2 = parse_options(GraphConfig, f"{source}: ros2", dict(data.get("ros2") or {}))
    return DriverProfile(str(data.get("name") or source), ros2, entries)


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """A shipped profile by name (``spot-ros2-zed-flir``) or a YAML file."""
    from culvert_vision.config.loader import packaged_config_path

    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise ProfileError(f"robot profile {p} does not exist")
        return p
    shipped = packaged_config_path("robots", f"{name_or_path}.yaml")
    if not shipped.is_file():
        have = sorted(q.stem for q in shipped.parent.glob("*.yaml"))
        raise ProfileError(
            f"no robot profile {str(name_or_path)!r}; shipped are {have}, or give a YAML path"
        )
    return shipped


def load_profile(name_or_path: str | Path) -> DriverProfile:
    """Load a robot profile (by shipped name or path); keeps its text for the run folder."""
    import dataclasses

    import yaml

    path = resolve_profile_path(name_or_path)
    text = path.read_text()
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ProfileError(f"{path}: not valid YAML ({exc})") from None
    return dataclasses.replace(parse_profile(data, str(path)), source=text)
