"""The entry a device backend registers (:class:`DeviceBackend`) and the read-only registry
of them (:func:`registry`); the app's is :data:`culvert_vision.app.devices.DEVICE_BACKENDS`.

Its own module, free of any backend, so that a backend's package (``ros2/drivers/``) declares
its entries without importing the registry that lists them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from culvert_vision.app.profile import ROLES, DeviceSpec
from culvert_vision.mission.hardware import Device

if TYPE_CHECKING:
    from culvert_vision.app.devices import BuildContext

#: (options, ctx) -> the device, not connected. ``options`` are the entry's typed options, or
#: the profile's :class:`DeviceSpec` for an entry without an options type.
DeviceFactory = Callable[[Any, "BuildContext"], Device]


@dataclass(frozen=True)
class DeviceBackend:
    """One backend of one device role, registered once.

    ``options``: the typed options a profile gives the device (a dataclass, parsed with the
    profile's checks: an unknown key or a wrong type is a ``ConfigError`` naming it); None
    hands the factory the :class:`DeviceSpec` to check itself. ``simulate(sim, options)``:
    the simulator counterpart of a ROS 2 driver, called by the driver simulator with the
    device's options to serve the driver's interfaces (None: not a driver the simulator
    serves). ``driver``: a client of a vendor's ROS 2 driver (run under ``ros2 inspect``,
    on the graph's node)."""

    role: str
    name: str
    factory: DeviceFactory
    options: type | None = None
    simulate: Callable[[Any, Any], None] | None = None
    driver: bool = False

    def configure(self, spec: DeviceSpec, where: str) -> Any:
        """The factory's options of ``spec``: typed and checked, or the spec itself."""
        if self.options is None:
            return spec
        from culvert_vision.ros2.drivers.config import parse_options  # pure: no rclpy

        return parse_options(self.options, f"{where}: devices.{self.role}", spec.options)


#: (role, backend) -> its entry.
DeviceRegistry = Mapping[tuple[str, str], DeviceBackend]


def registry(*entries: DeviceBackend) -> DeviceRegistry:
    """A read-only registry of ``entries``; a (role, backend) given twice is a bug."""
    out: dict[tuple[str, str], DeviceBackend] = {}
    for e in entries:
        if (e.role, e.name) in out:
            raise ValueError(f"device backend ({e.role!r}, {e.name!r}) registered twice")
        if e.role not in ROLES:
            raise ValueError(f"device backend {e.name!r}: no role {e.role!r}; roles: {ROLES}")
        out[(e.role, e.name)] = e
    return MappingProxyType(out)


__all__ = ["DeviceBackend", "DeviceFactory", "DeviceRegistry", "registry"]
