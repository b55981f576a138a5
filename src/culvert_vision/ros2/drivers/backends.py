"""The device factories of the ROS 2 driver backends (registered in ``app/devices.py``):
``spot-ros2`` (base), ``jtc`` and ``flir-ptu`` (pan-tilt), ``zed-ros2`` (camera-1),
``spinnaker-ros2`` (camera-2).

The devices of one robot share a :class:`~culvert_vision.ros2.drivers.common.DriverContext`
(the node, the clock, the journal's warning sink, the run folder), which the ROS 2 commands
provide as the build context's resource ``"ros2.drivers"`` (see
:func:`culvert_vision.ros2.sim_mission.run_sim_mission`).
"""

from __future__ import annotations

from typing import Any

from culvert_vision.errors import ConfigError
from culvert_vision.ros2.drivers.profile import DRIVER_BACKENDS, driver_options

RESOURCE = "ros2.drivers"


def _no_context() -> Any:
    raise ConfigError(
        "the ROS 2 driver backends (spot-ros2, jtc, zed-ros2, spinnaker-ros2) run under "
        "'culvert-vision ros2 inspect --robot PROFILE', which joins the graph"
    )


def graph_clock(ctx: Any) -> Any:
    """The clock of the graph the drivers are on (profile ``clock: ros2``)."""
    return ctx.resource(RESOURCE, _no_context).clock


def make_device(spec: Any, ctx: Any) -> Any:
    """The client of the driver ``spec`` names for its role (the role is found from the
    backend; every driver backend serves one role)."""
    role = next(r for (r, b) in DRIVER_BACKENDS if b == spec.backend)
    where = ctx.profile.source if ctx.profile is not None and ctx.profile.source else "profile"
    cfg = driver_options(role, spec.backend, spec.options, where)
    dctx = ctx.resource(RESOURCE, _no_context)
    if role == "base":
        from culvert_vision.ros2.drivers.spot_ros2 import SpotRos2Base

        return SpotRos2Base(dctx, ctx.rig, cfg)
    if spec.backend == "flir-ptu":
        from culvert_vision.ros2.drivers.ptu import PtuPanTilt

        return PtuPanTilt(dctx, ctx.rig, cfg)
    if role == "pan_tilt":
        from culvert_vision.ros2.drivers.jtc import JtcPanTilt

        return JtcPanTilt(dctx, ctx.rig, cfg)
    # the cameras read their pose from whatever base and pan-tilt the profile has
    dctx.pose_x = ctx.device("base").pose_x
    dctx.pan_tilt = ctx.device("pan_tilt").read
    if role == "camera1":
        from culvert_vision.ros2.drivers.zed import ZedCamera1

        return ZedCamera1(dctx, ctx.rig, cfg)
    from culvert_vision.ros2.drivers.spinnaker import SpinnakerCamera2

    return SpinnakerCamera2(dctx, ctx.rig, cfg)
