"""The ROS 2 driver backends, each registered once (:data:`DRIVER_BACKENDS`, listed in the
app's :data:`~culvert_vision.app.devices.DEVICE_BACKENDS`): ``spot-ros2`` (base), ``jtc`` and
``flir-ptu`` (pan-tilt), ``zed-ros2`` (camera-1), ``spinnaker-ros2`` (camera-2). An entry
holds the driver's typed options (:mod:`.config`), the factory of its client and its simulator
counterpart (the part of :class:`~culvert_vision.ros2.driver_sim.DriverSim` that serves the
driver's interfaces).

The devices of one robot share a :class:`~culvert_vision.ros2.drivers.common.DriverContext`
(the node, the clock, the journal's warning sink, the run folder), which the ROS 2 commands
provide as the build context's resource ``"ros2.drivers"`` (see
:func:`culvert_vision.ros2.drivers.provide_driver_context`). A camera reads the robot's pose
from the base and the pan-tilt built before it, handed to it by its factory.

This module imports no rclpy: the clients' modules are imported by their factories, the
simulator's by the simulator.
"""

from __future__ import annotations

from typing import Any

from culvert_vision.app.registry import DeviceBackend
from culvert_vision.errors import ConfigError
from culvert_vision.ros2.drivers.config import (
    JtcConfig,
    PtuConfig,
    SpinnakerConfig,
    SpotRos2Config,
    ZedConfig,
)

RESOURCE = "ros2.drivers"


def _no_context() -> Any:
    raise ConfigError(
        "the ROS 2 driver backends (spot-ros2, jtc, zed-ros2, spinnaker-ros2) run under "
        "'culvert-vision ros2 inspect --robot PROFILE', which joins the graph"
    )


def driver_context(ctx: Any) -> Any:
    """The drivers' shared context the ROS 2 command provided (else a ``ConfigError``)."""
    return ctx.resource(RESOURCE, _no_context)


def graph_clock(ctx: Any) -> Any:
    """The clock of the graph the drivers are on (profile ``clock: ros2``)."""
    return driver_context(ctx).clock


# -- the clients ---------------------------------------------------------------------------------
def _spot_ros2(cfg: SpotRos2Config, ctx: Any) -> Any:
    from culvert_vision.ros2.drivers.spot_ros2 import SpotRos2Base

    return SpotRos2Base(driver_context(ctx), ctx.rig, cfg)


def _jtc(cfg: JtcConfig, ctx: Any) -> Any:
    from culvert_vision.ros2.drivers.jtc import JtcPanTilt

    return JtcPanTilt(driver_context(ctx), ctx.rig, cfg)


def _flir_ptu(cfg: PtuConfig, ctx: Any) -> Any:
    from culvert_vision.ros2.drivers.ptu import PtuPanTilt

    return PtuPanTilt(driver_context(ctx), ctx.rig, cfg)


def _zed(cfg: ZedConfig, ctx: Any) -> Any:
    from culvert_vision.ros2.drivers.zed import ZedCamera1

    # the pose of whatever base the profile has (a driver's, the Spot SDK's, a simulated one)
    return ZedCamera1(driver_context(ctx), ctx.rig, cfg, pose_x=ctx.device("base").pose_x)


def _spinnaker(cfg: SpinnakerConfig, ctx: Any) -> Any:
    from culvert_vision.ros2.drivers.spinnaker import SpinnakerCamera2

    base, pan_tilt = ctx.device("base"), ctx.device("pan_tilt")
    return SpinnakerCamera2(
        driver_context(ctx), ctx.rig, cfg, pose_x=base.pose_x, pan_tilt=pan_tilt.read
    )


# -- the simulator's counterparts (``sim`` is the DriverSim, which imports rclpy) ---------------
def _sim_spot_ros2(sim: Any, cfg: SpotRos2Config) -> None:
    sim.serve_spot_ros2(cfg)


def _sim_jtc(sim: Any, cfg: JtcConfig) -> None:
    sim.serve_jtc(cfg)


def _sim_flir_ptu(sim: Any, cfg: PtuConfig) -> None:
    sim.serve_flir_ptu(cfg)


def _sim_zed(sim: Any, cfg: ZedConfig) -> None:
    sim.serve_zed(cfg)


def _sim_spinnaker(sim: Any, cfg: SpinnakerConfig) -> None:
    sim.serve_spinnaker(cfg)


def driver_backend(role: str, name: str, factory: Any, options: type, simulate: Any) -> Any:
    """The entry of one ROS 2 driver: a client built on the graph's node, with its options
    and its simulator counterpart."""
    return DeviceBackend(role, name, factory, options=options, simulate=simulate, driver=True)


#: The ROS 2 driver backends; registered in the app's ``DEVICE_BACKENDS``.
DRIVER_BACKENDS: tuple[DeviceBackend, ...] = (
    driver_backend("base", "spot-ros2", _spot_ros2, SpotRos2Config, _sim_spot_ros2),
    driver_backend("pan_tilt", "jtc", _jtc, JtcConfig, _sim_jtc),
    driver_backend("pan_tilt", "flir-ptu", _flir_ptu, PtuConfig, _sim_flir_ptu),
    driver_backend("camera1", "zed-ros2", _zed, ZedConfig, _sim_zed),
    driver_backend("camera2", "spinnaker-ros2", _spinnaker, SpinnakerConfig, _sim_spinnaker),
)

__all__ = ["DRIVER_BACKENDS", "RESOURCE", "driver_backend", "driver_context", "graph_clock"]
