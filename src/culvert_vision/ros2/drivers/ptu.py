"""The pan-tilt on a FLIR PTU (D46/E46/D48E) through its ROS driver (``ros-drivers/flir_ptu``,
``flir_ptu_driver``: node ``ptu_driver`` in namespace ``ptu``), as it is: a command is a
``sensor_msgs/JointState`` on ``cmd`` with ``position = [pan, tilt]`` (radians, by order: the
names are not read) and ``velocity = [pan, tilt]`` (rad/s; without two velocities the
driver's ``default_velocity``); the measured angles come on ``state``, which its launch file
remaps to ``/joint_states``, with the joints ``<joint_name_prefix>pan`` / ``...tilt``
(``ptu_pan``, ``ptu_tilt``). Both topics keep only the latest message (depth 1).

There is no goal and no result: a command is done when the measured angles rest at the target.
A PTU that rests short of it (its ``limits_enabled`` range, an obstruction) or never gets
there in the time the swing needs is a :class:`HardwareFault`; our safety clamp comes first.
"""

from __future__ import annotations

import math
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault, PanTiltCommand
from culvert_vision.ros2.drivers.common import DriverContext, wait_matched
from culvert_vision.ros2.drivers.config import PtuConfig
from culvert_vision.ros2.drivers.joints import JointStateWatch, deg_pair


def command_msg(cfg: PtuConfig, pan: float, tilt: float, speed_rad_s: float) -> JointState:
    """The driver's command: positions and velocities in (pan, tilt) order."""
    m = JointState()
    m.name = list(cfg.joints)
    m.position = [float(pan), float(tilt)]
    m.velocity = [float(speed_rad_s), float(speed_rad_s)]
    return m


class PtuPanTilt:
    """:class:`~culvert_vision.mission.hardware.PanTilt` over the FLIR PTU driver."""

    name = "pan_tilt"

    def __init__(self, ctx: DriverContext, rig: Rig, config: PtuConfig | None = None) -> None:
        self.ctx, self.rig = ctx, rig
        self.cfg = config or PtuConfig()
        self.joints = JointStateWatch(ctx, self.name, self.cfg.joint_states, self.cfg.joints)
        self._pub: Any = None
        self._connected = False

    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (tuple(self.rig.pan_limits_rad), tuple(self.rig.tilt_limits_rad))  # type: ignore[return-value]

    def connect(self) -> None:
        self.ctx.clock.connect()
        if self._pub is None:
            qos = QoSProfile(
                depth=1,  # the driver subscribes depth 1: only the latest command counts
                history=HistoryPolicy.KEEP_LAST,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE,
            )
            self._pub = self.ctx.node.create_publisher(JointState, self.cfg.cmd, qos)
            self.joints.subscribe()
        # a command published before the driver's subscription matched is lost
        wait_matched(
            _SubscriberCount(self._pub), self.name, self.cfg.cmd, self.ctx.discovery_timeout_s
        )
        self.joints.wait_first()
        self._connected = True

    def disconnect(self) -> None:
        if self._pub is not None:
            self.ctx.node.destroy_publisher(self._pub)
            self._pub = None
        self.joints.close()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def read(self) -> tuple[float, float]:
        return self.joints.read()

    def speed_rad_s(self) -> float:
        return float(self.cfg.velocity_rad_s or self.rig.slew_rad_s)

    def command(self, pan_rad: float, tilt_rad: float) -> PanTiltCommand:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")
        if not (math.isfinite(pan_rad) and math.isfinite(tilt_rad)):
            raise HardwareFault(
                self.name, f"pan and tilt must be finite, got ({pan_rad}, {tilt_rad})"
            )
        cfg = self.cfg
        pan, tilt = self.rig.clamp_pan_tilt(pan_rad, tilt_rad)  # our limits, before anything
        cur = self.read()
        speed = self.speed_rad_s()
        swing_s = max(abs(pan - cur[0]), abs(tilt - cur[1])) / speed
        t0_ns = self.ctx.clock.now_ns()
        self.ctx.motion.start()
        self._pub.publish(command_msg(cfg, pan, tilt, speed))
        target = deg_pair((pan, tilt))
        settled_ns = self.joints.wait_at_rest(
            (pan, tilt),
            after_ns=t0_ns,
            judge_ns=t0_ns + round((swing_s + cfg.settle_s) * 1e9),
            tolerance_rad=cfg.reached_tolerance_rad,
            timeout_s=swing_s + cfg.timeout_s,
            what=target,
            moved_from=cur,
            short=lambda v: (
                f"{cfg.cmd}: the PTU rests at {deg_pair(v)}, short of {target} (its "
                "limits_enabled range, or an obstruction)"
            ),
        )
        self.ctx.motion.settled(settled_ns)
        return PanTiltCommand(
            float(pan_rad), float(tilt_rad), pan, tilt, max(0.0, (settled_ns - t0_ns) * 1e-9)
        )


class _SubscriberCount:
    """A publisher seen as ``wait_matched`` sees a subscription: matched when the other side
    (here the driver's ``cmd`` subscription) is there."""

    def __init__(self, pub: Any) -> None:
        self._pub = pub

    def get_publisher_count(self) -> int:
        return int(self._pub.get_subscription_count())
