"""The device-backend registry: how each device role of a robot profile is built.

A backend registers once, as one :class:`DeviceBackend` entry of :data:`DEVICE_BACKENDS`
keyed by ``(role, backend)``: its typed options (``options``, a dataclass; None: the factory
checks the profile's keys itself), its factory ``(options, ctx) -> Device`` and, for a ROS 2
driver, its simulator counterpart (``simulate``, what ``ros2 bridge --profile`` serves for
it). The app (:func:`build_robot`), the driver view of a profile
(:func:`culvert_vision.ros2.drivers.profile.driver_profile`) and the driver simulator
(:class:`culvert_vision.ros2.driver_sim.DriverSim`) all read that entry. ``ctx`` is the
:class:`BuildContext` (rig, clock, seed, the simulated scene when there is one, the devices
built so far, and shared resources made on first use). Factories import their backend's module
inside the function, so a missing extra is met only by the robot that needs it and mypy sees
the import. See ``app/README.md``, "Adding a robot backend".
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, TypeVar

from culvert_vision.app.profile import ROLES, DeviceSpec, RobotProfile
from culvert_vision.app.registry import DeviceBackend, DeviceFactory, DeviceRegistry, registry
from culvert_vision.config.loader import did_you_mean
from culvert_vision.errors import ConfigError
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import (
    AxialBase,
    Camera1,
    Camera2,
    Clock,
    Device,
    Lights,
    PanTilt,
    Robot,
    WallClock,
)
from culvert_vision.ros2.drivers import backends as drivers  # pure: no rclpy until built

T = TypeVar("T")


@dataclass
class BuildContext:
    """What device factories share while one robot is built.

    ``devices`` holds the roles built so far (in :data:`~culvert_vision.app.profile.ROLES`
    order: base, pan_tilt, lights, then the cameras), so a simulated camera can render from
    whatever base is configured. :meth:`resource` makes a shared resource once (e.g. one ROS 2
    node and executor for every ROS device) and :meth:`close` releases them in reverse order.
    """

    rig: Rig
    #: the robot's clock; None: :func:`build_robot` makes the profile's (:data:`CLOCKS`)
    clock: Clock | None = None
    seed: int = 0
    scene: Any = None  # culvert_vision.sim.scene.Scene, for simulated devices
    profile: RobotProfile | None = None
    #: options for the simulated world given at launch (e.g. injected faults), not per device
    sim_options: dict[str, Any] = field(default_factory=dict)
    #: the mission's run folder (a backend keeps what a resume needs there) and length
    run_dir: Path | None = None
    length_m: float | None = None
    #: the registry the robot is built from (None: :data:`DEVICE_BACKENDS`)
    backends: DeviceRegistry | None = None
    devices: dict[str, Device] = field(default_factory=dict)
    _resources: dict[str, Any] = field(default_factory=dict)
    _closers: list[Callable[[], None]] = field(default_factory=list)

    def resource(
        self, key: str, make: Callable[[], T], close: Callable[[T], None] | None = None
    ) -> T:
        """The shared resource ``key``, made by ``make()`` on first use; ``close(resource)``
        runs at :meth:`close`. Keys are namespaced by backend (``"ros2.graph"``)."""
        if key not in self._resources:
            res = make()
            self._resources[key] = res
            if close is not None:
                self._closers.append(lambda: close(res))
        value: T = self._resources[key]
        return value

    def provide(self, key: str, value: Any) -> None:
        """Hand in a resource the caller owns (and closes), e.g. the ROS 2 node of
        ``ros2 sim-mission`` under ``"ros2.node"``: :meth:`resource` then returns it."""
        if key in self._resources:
            raise ValueError(f"resource {key!r} is already there")
        self._resources[key] = value

    def device(self, role: str) -> Device:
        """The device of ``role``, built already (roles are built in ``ROLES`` order)."""
        if role not in self.devices:
            raise ConfigError(
                f"the {role} is needed before it is built: roles are built in the order "
                f"{', '.join(ROLES)}"
            )
        return self.devices[role]

    def close(self) -> None:
        """Release the shared resources, last made first; never raises."""
        while self._closers:
            with contextlib.suppress(Exception):
                self._closers.pop()()
        self._resources.clear()


def check_options(spec: DeviceSpec, role: str, allowed: set[str], ctx: BuildContext) -> None:
    """Reject options the backend does not take, naming the file and key and the fix."""
    for key in sorted(set(spec.options) - allowed):
        raise ConfigError(
            f"{_where(ctx)}: devices.{role}.{key}: backend '{spec.backend}' does not take "
            f"'{key}'{did_you_mean(key, sorted(allowed))}; "
            f"it takes: {', '.join(sorted(allowed)) or 'no options'}"
        )


def _where(ctx: BuildContext) -> str:
    return ctx.profile.where if ctx.profile is not None else "robot profile"


# -- sim ----------------------------------------------------------------------------------------
def _sim_world(spec: DeviceSpec, role: str, ctx: BuildContext) -> Any:
    """The simulated world all sim devices of this robot share, made on first use."""
    from culvert_vision.sim.robot import SimOptions, SimWorld, sim_options

    check_options(spec, role, set(SimOptions.__dataclass_fields__) - {"fault_on_call"}, ctx)
    if ctx.scene is None:
        raise ConfigError(
            f"the simulated {role} needs a simulated scene: add --sim SCENE "
            "(e.g. --sim smoke), or give the role a robot backend in the profile"
        )

    def make() -> Any:
        opts: dict[str, Any] = {}
        if ctx.profile is not None:
            for r in ROLES:
                s = ctx.profile.spec(r)
                if s.backend == "sim":
                    opts.update(s.options)
        opts.update(ctx.sim_options)
        try:
            return SimWorld.create(ctx.scene, ctx.rig, ctx.seed, sim_options(**opts), ctx.clock)
        except ValueError as exc:
            raise ConfigError(f"simulated robot: {exc}") from None

    return ctx.resource("sim.world", make)


def _sim_base(spec: DeviceSpec, ctx: BuildContext) -> Device:
    base: Device = _sim_world(spec, "base", ctx).base()
    return base


def _sim_pan_tilt(spec: DeviceSpec, ctx: BuildContext) -> Device:
    pan_tilt: Device = _sim_world(spec, "pan_tilt", ctx).pan_tilt()
    return pan_tilt


def _sim_lights(spec: DeviceSpec, ctx: BuildContext) -> Device:
    lights: Device = _sim_world(spec, "lights", ctx).lights()
    return lights


def _sim_camera1(spec: DeviceSpec, ctx: BuildContext) -> Device:
    world = _sim_world(spec, "camera1", ctx)
    cam: Device = world.camera1(ctx.device("base"), ctx.device("lights"))
    return cam


def _sim_camera2(spec: DeviceSpec, ctx: BuildContext) -> Device:
    world = _sim_world(spec, "camera2", ctx)
    cam: Device = world.camera2(ctx.device("base"), ctx.device("pan_tilt"), ctx.device("lights"))
    return cam


# -- ROS 2 drivers (the vendors' own) ------------------------------------------------------
def _no_lights(spec: DeviceSpec, ctx: BuildContext) -> Device:
    """Lights the mission does not switch (the robot's own are on, or there are none)."""
    from culvert_vision.ros2.drivers.lights import NoLights

    check_options(spec, "lights", set(), ctx)
    return NoLights()


# -- robots (not ROS) ---------------------------------------------------------------------------
def _spot_sdk_base(spec: DeviceSpec, ctx: BuildContext) -> Device:
    """A Spot through Boston Dynamics' SDK (the [spot] extra); the culvert frame's anchor is
    kept in the run folder so that a resumed mission means the same place."""
    from culvert_vision.robots.spot_sdk import config as spot
    from culvert_vision.robots.spot_sdk.backend import ANCHOR_FILE, SpotSdkBase

    where = ctx.profile.source if ctx.profile is not None and ctx.profile.source else "profile"
    spot.reject_safety_keys(spec.options, where=where)  # they belong under safety:
    check_options(spec, "base", set(spot.SpotSdkConfig.model_fields) - set(spot.SAFETY_OWNED), ctx)
    safety = ctx.profile.safety.model_dump() if ctx.profile is not None else {}
    return SpotSdkBase(
        spot.config_from_profile(spec.options, safety, where=where),
        culvert_length_m=ctx.length_m,
        anchor_path=None if ctx.run_dir is None else ctx.run_dir / ANCHOR_FILE,
    )


#: (role, backend) -> its entry. Adding a robot backend is one entry here plus its module.
DEVICE_BACKENDS: DeviceRegistry = registry(
    DeviceBackend("base", "sim", _sim_base),
    DeviceBackend("pan_tilt", "sim", _sim_pan_tilt),
    DeviceBackend("lights", "sim", _sim_lights),
    DeviceBackend("camera1", "sim", _sim_camera1),
    DeviceBackend("camera2", "sim", _sim_camera2),
    *drivers.DRIVER_BACKENDS,
    DeviceBackend("lights", "none", _no_lights),
    DeviceBackend("base", "spot-sdk", _spot_sdk_base),
)


def device_backend(role: str, backend: str, ctx: BuildContext) -> DeviceBackend:
    """The registered entry, or a :class:`ConfigError` naming the file, key and choices."""
    backends = DEVICE_BACKENDS if ctx.backends is None else ctx.backends
    if (role, backend) in backends:
        return backends[(role, backend)]
    choices = sorted(b for r, b in backends if r == role)
    raise ConfigError(
        f"{_where(ctx)}: devices.{role}.backend: no '{backend}' backend for the {role}"
        f"{did_you_mean(backend, choices)}; registered: {', '.join(choices)}"
    )


def device_factory(role: str, backend: str, ctx: BuildContext) -> DeviceFactory:
    """The registered factory (see :func:`device_backend`)."""
    return device_backend(role, backend, ctx).factory


_ROLE_TYPES: dict[str, type] = {
    "base": AxialBase,
    "pan_tilt": PanTilt,
    "lights": Lights,
    "camera1": Camera1,
    "camera2": Camera2,
}


def build_robot(profile: RobotProfile, ctx: BuildContext) -> Robot:
    """The clock, then every device of ``profile`` in :data:`ROLES` order (into
    ``ctx.devices``)."""
    ctx.profile = profile
    if ctx.clock is None:
        ctx.clock = make_clock(profile, ctx)
    clock = ctx.clock
    for role in ROLES:
        spec = profile.spec(role)
        entry = device_backend(role, spec.backend, ctx)
        ctx.devices[role] = entry.factory(entry.configure(spec, profile.where), ctx)
    d = ctx.devices
    return Robot(
        base=d["base"],  # type: ignore[arg-type]
        pan_tilt=d["pan_tilt"],  # type: ignore[arg-type]
        camera1=d["camera1"],  # type: ignore[arg-type]
        camera2=d["camera2"],  # type: ignore[arg-type]
        lights=d["lights"],  # type: ignore[arg-type]
        clock=clock,
    )


def guard_base(robot: Robot, profile: RobotProfile, length_m: float) -> None:
    """Put the motion guard (culvert bounds, step limit, slip check) in front of the base of
    every robot whose base is not simulated, and of a simulated one whose profile asks for a
    step or slip bound (tests of the guard)."""
    from culvert_vision.robots.guard import GuardConfig, GuardedBase

    safety = profile.safety
    asked = safety.max_step_m is not None or safety.max_slip_m is not None
    if profile.spec("base").backend == "sim" and not asked:
        return
    cfg = GuardConfig(length_m, safety.max_step_m, safety.max_slip_m)
    robot.base = GuardedBase(robot.base, cfg)


def _sim_clock(ctx: BuildContext | None) -> Clock:
    from culvert_vision.sim.robot import SimClock

    return SimClock()


def _wall_clock(ctx: BuildContext | None) -> Clock:
    return WallClock()


def _ros2_clock(ctx: BuildContext | None) -> Clock:
    """The ROS graph's: a simulator's /clock when one is published, else the system's."""
    if ctx is None:
        raise ConfigError(
            "clock: ros2 is the clock of the graph the ROS 2 drivers are on: "
            "run the mission with 'culvert-vision ros2 inspect --robot PROFILE'"
        )
    clock: Clock = drivers.graph_clock(ctx)
    return clock


#: profile ``clock:`` -> factory ``(ctx) -> Clock``. A robot whose clock comes from its link
#: (a ROS graph's /clock) adds an entry that takes it from a shared resource.
CLOCKS: Mapping[str, Callable[[BuildContext | None], Clock]] = MappingProxyType(
    {"sim": _sim_clock, "wall": _wall_clock, "ros2": _ros2_clock}
)


def make_clock(profile: RobotProfile, ctx: BuildContext | None = None) -> Clock:
    """The clock the profile names: simulated (never waits), or the robot's wall time."""
    if profile.clock not in CLOCKS:
        raise ConfigError(
            f"{profile.where}: clock: no clock '{profile.clock}'"
            f"{did_you_mean(profile.clock, CLOCKS)}; registered: {', '.join(CLOCKS)}"
        )
    return CLOCKS[profile.clock](ctx)


__all__ = [
    "CLOCKS",
    "DEVICE_BACKENDS",
    "BuildContext",
    "DeviceBackend",
    "DeviceFactory",
    "DeviceRegistry",
    "build_robot",
    "check_options",
    "device_backend",
    "device_factory",
    "make_clock",
    "registry",
]
