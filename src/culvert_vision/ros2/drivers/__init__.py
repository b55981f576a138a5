"""Clients of the vendors' ROS 2 drivers, as the drivers are, implementing the device protocols
of :mod:`culvert_vision.mission.hardware` (one module per driver):

* :mod:`.zed` camera-1 from ``zed-ros2-wrapper`` (colour + registered depth streams);
* :mod:`.spinnaker` camera-2 from ``spinnaker_camera_driver`` (software trigger by parameters);
* :mod:`.jtc` the pan-tilt behind a ros2_control ``joint_trajectory_controller``;
* :mod:`.spot_ros2` the base through ``spot_ros2`` (claim, power on, stand, ``trajectory``).

Their options (every name: namespaces, topics, actions, joints, frames) come from a robot
profile (:mod:`.profile`, ``configs/robots/*.yaml``); nothing is named in code. Each driver is
registered once, in :mod:`.backends` (options type, client factory, simulator counterpart).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from culvert_vision.mission.hardware import Robot


def provide_driver_context(
    ctx: Any,
    node: Any,
    *,
    sim_time: bool,
    warn: Callable[[str, str], None] | None = None,
    state_dir: Path | None = None,
) -> Any:
    """Hand the driver clients their shared context (``node``, its clock, the warning sink,
    the run folder) through the app's build context ``ctx``, before the robot is built."""
    from culvert_vision.ros2.drivers.backends import RESOURCE
    from culvert_vision.ros2.drivers.common import DriverContext, GraphClock
    from culvert_vision.ros2.drivers.config import GraphConfig, parse_options
    from culvert_vision.ros2.drivers.transport import TransportConfig

    profile = getattr(ctx, "profile", None)
    g = parse_options(GraphConfig, "graph", dict(getattr(profile, "graph", None) or {}))
    transport = parse_options(
        TransportConfig, "transport", dict(getattr(profile, "transport", None) or {})
    )
    dctx = DriverContext(
        node=node,
        clock=GraphClock(node, sim_time=sim_time, timeout_s=g.discovery_timeout_s),
        warn=warn or (lambda _d, _m: None),
        discovery_timeout_s=g.discovery_timeout_s,
        match_settle_s=g.match_settle_s,
        state_dir=state_dir,
        transport=transport,
    )
    ctx.provide(RESOURCE, dctx)
    return dctx


def make_driver_robot(
    node: Any,
    rig: Any,
    profile: Any,
    *,
    sim_time: bool,
    warn: Callable[[str, str], None] | None = None,
    state_dir: Path | None = None,
    backends: Any = None,
) -> Robot:
    """The :class:`Robot` of an app ``RobotProfile`` whose devices include driver clients,
    over ``node``, built through the app's device registry (``backends``; None: the app's
    ``DEVICE_BACKENDS``; a profile may mix backends).
    With ``clock: ros2`` the robot's clock is the graph's (``/clock`` with sim time)."""
    from culvert_vision.app.devices import BuildContext, build_robot

    ctx = BuildContext(rig=rig, profile=profile, backends=backends)
    provide_driver_context(ctx, node, sim_time=sim_time, warn=warn, state_dir=state_dir)
    robot = build_robot(profile, ctx)  # clock: ros2 is the graph's (sim time: /clock)
    robot.on_disconnect.append(ctx.close)
    return robot
