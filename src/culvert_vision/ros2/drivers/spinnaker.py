"""Camera-2 (the close-up Blackfly S on the pan-tilt) through ``spinnaker_camera_driver``
(``ros-drivers/flir_camera_driver``), as it is: images on ``~/image_raw`` (``bgr8``, ``rgb8``,
mono or Bayer, demosaiced here) and ``~/camera_info``; camera settings are the node's parameters.

With ``trigger: software`` the camera is put in software-trigger mode at connect, in the order
Spinnaker requires (``trigger_source`` changes only while ``trigger_mode`` is Off):
``trigger_mode: Off``, ``trigger_source: Software``, ``trigger_mode: On``; a capture then sets
the command parameter ``trigger_software`` (which the team adds to the driver's parameter file,
see the README) and waits for the first frame stamped after it (the image subscription has
matched the driver's publisher by then, and a fired frame that was lost on the way, best effort,
is fired again). With ``trigger: none`` a capture
is the first streamed frame stamped after the robot settled. A frame that does not come within
the timeout is a :class:`HardwareFault`, never a hang. Exposure and gain, when the profile sets
them, are applied with their ``*_auto`` Off first (they apply only then).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.perception.observation import Camera2Frame
from culvert_vision.ros2.drivers.common import (
    DriverContext,
    Stream,
    sensor_qos,
    set_parameters,
    transport_checks,
    wait_matched,
    wait_service,
    wait_until,
)
from culvert_vision.ros2.drivers.config import SpinnakerConfig
from culvert_vision.ros2.drivers.images import to_rgb
from culvert_vision.ros2.drivers.transport import frame_bytes
from culvert_vision.ros2.drivers.zed import IntrinsicsWatch, image_pixels

_PARAM_TIMEOUT_S = 10.0
#: fire again when a fired frame has not come in this fraction of the trigger timeout
_REFIRE_FRACTION = 1.0 / 3.0


def trigger_setup(cfg: SpinnakerConfig) -> list[Parameter]:
    """The parameters that put the camera in software-trigger mode, in the order Spinnaker
    accepts them (and exposure/gain with their auto mode Off first)."""
    seq: list[Parameter] = []
    if cfg.trigger == "software":
        seq += [
            Parameter(cfg.trigger_mode_param, value="Off"),
            Parameter(cfg.trigger_source_param, value="Software"),
            Parameter(cfg.trigger_mode_param, value="On"),
        ]
    if cfg.exposure_us is not None:
        seq += [
            Parameter(cfg.exposure_auto_param, value="Off"),
            Parameter(cfg.exposure_param, value=float(cfg.exposure_us)),
        ]
    if cfg.gain_db is not None:
        seq += [
            Parameter(cfg.gain_auto_param, value="Off"),
            Parameter(cfg.gain_param, value=float(cfg.gain_db)),
        ]
    return seq


class SpinnakerCamera2:
    """:class:`~culvert_vision.mission.hardware.Camera2` from the Spinnaker driver."""

    name = "camera2"

    def __init__(
        self,
        ctx: DriverContext,
        rig: Rig,
        config: SpinnakerConfig | None = None,
        *,
        pose_x: Callable[[], float],
        pan_tilt: Callable[[], tuple[float, float]],
    ) -> None:
        """``pose_x`` and ``pan_tilt``: where the robot is and how the gimbal points (the
        base's odometry, the pan-tilt's measured angles), read for every close-up."""
        self.ctx, self.rig, self.pose_x, self.pan_tilt = ctx, rig, pose_x, pan_tilt
        self.cfg = config or SpinnakerConfig()
        self._connected = False
        self._subs: list[Any] = []
        cond = threading.Condition()
        self.image = Stream(self.cfg.topic("image"), keep=4, cond=cond)
        self.info = Stream(self.cfg.topic("camera_info"), keep=2)
        self.intrinsics = IntrinsicsWatch(
            ctx,
            self.name,
            self.cfg.topic("camera_info"),
            rig.camera2,
            self.cfg.intrinsics_tolerance,
        )
        self._params: Any = None
        self._warned_distortion = False

    @property
    def _node_name(self) -> str:
        return "/" + self.cfg.node.strip("/")

    def connect(self) -> None:
        node, cfg = self.ctx.node, self.cfg
        self.ctx.clock.connect()  # with sim time: /clock first, every stamp needs it
        if not self._subs:
            q = sensor_qos(cfg.reliability, depth=4)
            self._subs.append(node.create_subscription(Image, self.image.topic, self.image.put, q))
            self._subs.append(
                node.create_subscription(CameraInfo, self.info.topic, self.info.put, q)
            )
        setup = trigger_setup(cfg)
        if setup or cfg.trigger == "software":
            if self._params is None:
                self._params = node.create_client(
                    SetParameters, f"{self._node_name}/set_parameters"
                )
            wait_service(
                self._params,
                self.name,
                f"{self._node_name}/set_parameters",
                self.ctx.discovery_timeout_s,
                self.ctx.match_settle_s,
            )
            set_parameters(self._params, setup, self.name, self._node_name, _PARAM_TIMEOUT_S)
        if cfg.trigger == "software":
            wait_matched(self._subs[0], self.name, self.image.topic, self.ctx.discovery_timeout_s)
        if cfg.trigger == "none":
            self.image.wait_first(self.name, self.ctx.discovery_timeout_s)
        self._connected = True

    def disconnect(self) -> None:
        for s in self._subs:
            self.ctx.node.destroy_subscription(s)
        self._subs.clear()
        if self._params is not None:
            self.ctx.node.destroy_client(self._params)
            self._params = None
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def camera(self) -> PinholeCamera:
        return self.intrinsics.camera(self.info.latest())

    def largest_frame(self) -> int:
        """Bytes of one close-up: the driver's resolution when its camera_info came, else the
        rig's, as ``bgr8`` (the largest encoding a Blackfly publishes)."""
        info = self.info.latest()
        cam = self.rig.camera2
        w, h = (int(info.width), int(info.height)) if info is not None else (cam.width, cam.height)
        return max(frame_bytes(w, h, "bgr8"), frame_bytes(cam.width, cam.height, "bgr8"))

    def preflight(self) -> list[Any]:
        """The image publisher's QoS against the subscription (a triggered close-up is never
        subscribed best effort) and the transport's buffers against the frame size."""
        return transport_checks(
            self.ctx,
            self.name,
            [self.image.topic],
            self.cfg.reliability,
            triggered=self.cfg.trigger == "software",
            largest_frame=self.largest_frame(),
        )

    def _first_after(self, t_min_ns: int) -> Image | None:
        with self.image.cond:
            for t, m in self.image.msgs.items():
                if t >= t_min_ns:
                    return m
        return None

    def capture(self) -> Camera2Frame:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")
        cfg = self.cfg
        t_min = max(self.ctx.motion.settled_ns, self.ctx.clock.now_ns())
        if cfg.trigger == "software":
            return self._frame(self._fire(t_min))
        msg = wait_until(
            self.image.cond,
            lambda: self._first_after(t_min),
            cfg.frame_timeout_s,
            self.name,
            f"no frame on {self.image.topic} stamped after the robot settled "
            f"({t_min * 1e-9:.3f} s)",
        )
        return self._frame(msg)

    def _fire(self, t_min: int) -> Image:
        """Fire the software trigger until a frame stamped after ``t_min`` comes, within
        ``trigger_timeout_s``: a frame lost on the way (best effort, a loaded host) is fired
        again after a third of it; a camera that never sends one is a fault."""
        cfg = self.cfg
        # Any value executes the command (the parameter is declared with dynamic typing).
        fire = Parameter(cfg.trigger_software_param, value=True)
        deadline = time.monotonic() + cfg.trigger_timeout_s
        while True:
            set_parameters(self._params, [fire], self.name, self._node_name, _PARAM_TIMEOUT_S)
            refire_at = min(deadline, time.monotonic() + cfg.trigger_timeout_s * _REFIRE_FRACTION)
            with self.image.cond:
                while (msg := self._first_after(t_min)) is None:
                    left = refire_at - time.monotonic()
                    if left <= 0:
                        break
                    self.image.cond.wait(min(left, 0.05))
            if msg is not None:
                return msg
            if time.monotonic() >= deadline:
                raise HardwareFault(
                    self.name,
                    f"no frame on {self.image.topic} stamped after the software trigger "
                    f"({t_min * 1e-9:.3f} s) within {cfg.trigger_timeout_s:.1f} s",
                )

    def _frame(self, msg: Image) -> Camera2Frame:
        try:
            rgb = to_rgb(image_pixels(msg), msg.encoding)
        except ValueError as exc:
            raise HardwareFault(self.name, f"{self.image.topic}: {exc}") from None
        info = self.info.latest()
        distorted = info is not None and any(abs(float(d)) > 1e-12 for d in info.d)
        if distorted and not self._warned_distortion:
            self.ctx.warn(
                self.name, f"{self.info.topic} has lens distortion; close-ups are used unrectified"
            )
            self._warned_distortion = True
        cam = self.camera
        if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
            cam = cam.scaled(rgb.shape[1], rgb.shape[0])
        x = float(self.pose_x())
        pan, tilt = self.pan_tilt()
        t = msg.header.stamp
        return Camera2Frame(
            rgb=rgb,
            camera=cam,
            pan_rad=pan,
            tilt_rad=tilt,
            x_m=x,
            T_S_C2=self.rig.T_S_C2(pan, tilt, x),
            stamp_s=int(t.sec) + int(t.nanosec) * 1e-9,
        )
