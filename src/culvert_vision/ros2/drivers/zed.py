"""Camera-1 from the ZED 2i through ``stereolabs/zed-ros2-wrapper``, as it is: it streams (no
trigger) left rectified colour (``bgra8`` by default; ``bgr8``/``rgb8`` accepted) and registered
depth (``32FC1`` metres, or ``16UC1`` millimetres with ``openni_depth_mode``) with the same
stamp, each with a ``camera_info``.

A capture is the first colour+depth pair with equal stamps, stamped after the robot settled
(and after the capture was asked for, so lights just switched on are in it). The intrinsics are
the driver's ``camera_info``; one that differs from the rig by more than the tolerance is a
journal warning (once per change), and the driver's values are used. A stream that is stale or
missing is a :class:`HardwareFault` naming the topic.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from rclpy.qos import QoSProfile
from sensor_msgs.msg import CameraInfo, Image

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.perception.observation import Camera1Frame
from culvert_vision.ros2.drivers.common import (
    DriverContext,
    Stream,
    sensor_qos,
    transport_checks,
    wait_until,
)
from culvert_vision.ros2.drivers.config import ZedConfig
from culvert_vision.ros2.drivers.images import (
    DEPTH_ENCODINGS,
    compare_intrinsics,
    depth_metres,
    raw_array,
    to_rgb,
)


def camera_from_info(msg: CameraInfo) -> PinholeCamera | None:
    """Intrinsics of a ``camera_info`` (its K), or None when uncalibrated (K all zero)."""
    k = [float(v) for v in msg.k]
    if k[0] <= 0 or k[4] <= 0 or msg.width <= 0 or msg.height <= 0:
        return None
    return PinholeCamera(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5])


def image_pixels(msg: Image) -> Any:
    return raw_array(
        bytes(msg.data), msg.width, msg.height, msg.step, msg.encoding, bool(msg.is_bigendian)
    )


class IntrinsicsWatch:
    """Checks each new ``camera_info`` against the rig once (warns on a disagreement)."""

    def __init__(
        self,
        ctx: DriverContext,
        device: str,
        topic: str,
        rig_camera: PinholeCamera,
        tolerance: float,
    ) -> None:
        self.ctx, self.device, self.topic = ctx, device, topic
        self.rig_camera, self.tolerance = rig_camera, tolerance
        self._last: PinholeCamera | None = None
        self._warned_uncalibrated = False

    def camera(self, info: CameraInfo | None) -> PinholeCamera:
        """The driver's intrinsics (the rig's if it publishes none), checked once per change."""
        cam = camera_from_info(info) if info is not None else None
        if cam is None:
            if not self._warned_uncalibrated:
                self.ctx.warn(
                    self.device,
                    f"{self.topic} carries no calibration (K is zero): using the rig's intrinsics",
                )
                self._warned_uncalibrated = True
            return self.rig_camera
        if cam != self._last:
            chk = compare_intrinsics(cam, self.rig_camera)
            if chk.disagrees(self.tolerance):
                self.ctx.warn(
                    self.device,
                    f"{self.topic} disagrees with the rig by more than "
                    f"{100 * self.tolerance:g} % ({chk.message}); using the driver's intrinsics",
                )
            self._last = cam
        return cam


class ZedCamera1:
    """:class:`~culvert_vision.mission.hardware.Camera1` from the ZED wrapper's topics."""

    name = "camera1"

    def __init__(
        self,
        ctx: DriverContext,
        rig: Rig,
        config: ZedConfig | None = None,
        *,
        pose_x: Callable[[], float],
    ) -> None:
        """``pose_x``: where the robot is (the base's odometry in the culvert frame), read for
        every frame."""
        self.ctx, self.rig, self.pose_x = ctx, rig, pose_x
        self.cfg = config or ZedConfig()
        self._connected = False
        self._subs: list[Any] = []
        pair_cond = threading.Condition()  # colour and depth are read together
        self.streams = {w: Stream(self.cfg.topic(w), cond=pair_cond) for w in ("image", "depth")}
        self.info = {w: Stream(self.cfg.topic(w), keep=2) for w in ("camera_info", "depth_info")}
        self.intrinsics = IntrinsicsWatch(
            ctx,
            self.name,
            self.cfg.topic("camera_info"),
            rig.camera1,
            self.cfg.intrinsics_tolerance,
        )

    # -- life cycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        node, cfg = self.ctx.node, self.cfg
        self.ctx.clock.connect()  # with sim time: /clock first, every stamp needs it
        q: QoSProfile = sensor_qos(cfg.reliability, depth=4)
        qi = sensor_qos(cfg.reliability, depth=2)
        if not self._subs:
            for w, s in self.streams.items():
                self._subs.append(node.create_subscription(Image, cfg.topic(w), s.put, q))
            for w, s in self.info.items():
                self._subs.append(node.create_subscription(CameraInfo, cfg.topic(w), s.put, qi))
        # The wrapper publishes only to topics with subscribers: the first messages come once
        # our subscriptions are matched.
        t = self.ctx.discovery_timeout_s
        for s in (*self.streams.values(), self.info["camera_info"]):
            s.wait_first(self.name, t)
        self.intrinsics.camera(self.info["camera_info"].latest())
        self._connected = True

    def disconnect(self) -> None:
        for s in self._subs:
            self.ctx.node.destroy_subscription(s)
        self._subs.clear()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def preflight(self) -> list[Any]:
        """The streams alive, and the intrinsics against the rig (a disagreement is a journal
        warning at connect, not a failure: the driver's values are used)."""
        from culvert_vision.core.ports import CheckResult

        stale = [s.topic for s in self.streams.values() if s.age_s() > self.cfg.stale_after_s]
        out = [
            CheckResult(
                "device.camera1.streams",
                not stale,
                f"no images for {self.cfg.stale_after_s:g} s on {', '.join(stale)}"
                if stale
                else "",
            )
        ]
        info = self.info["camera_info"].latest()
        cam = camera_from_info(info) if info is not None else None
        if cam is not None:
            chk = compare_intrinsics(cam, self.rig.camera1)
            out.append(CheckResult("device.camera1.intrinsics", True, chk.message))
        rig = self.rig.camera1
        w, h = (cam.width, cam.height) if cam is not None else (rig.width, rig.height)
        largest = max(w * h, rig.width * rig.height) * 4  # bgra8 colour, 32FC1 depth
        return out + transport_checks(
            self.ctx,
            self.name,
            [s.topic for s in self.streams.values()],
            self.cfg.reliability,
            triggered=False,
            largest_frame=largest,
        )

    # -- data ------------------------------------------------------------------------------------
    @property
    def camera(self) -> PinholeCamera:
        return self.intrinsics.camera(self.info["camera_info"].latest())

    def _check_fresh(self) -> None:
        for s in self.streams.values():
            if s.age_s() > self.cfg.stale_after_s:
                raise HardwareFault(
                    self.name,
                    f"{s.topic} is stale: no image for {s.age_s():.1f} s "
                    "(is the ZED wrapper running and streaming?)",
                )

    def _pair(self, t_min_ns: int) -> tuple[Image, Image] | None:
        """The earliest colour+depth pair with equal stamps >= t_min_ns (or None)."""
        img, dep = self.streams["image"], self.streams["depth"]
        with img.cond:
            for t, m in img.msgs.items():
                if t >= t_min_ns and t in dep.msgs:
                    return m, dep.msgs[t]
        return None

    def capture(self) -> Camera1Frame:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")
        t_min = max(self.ctx.motion.settled_ns, self.ctx.clock.now_ns())
        self._check_fresh()
        cond = self.streams["image"].cond
        pair = wait_until(
            cond,
            lambda: self._pair(t_min),
            self.cfg.pair_timeout_s,
            self.name,
            f"no colour+depth pair with matching stamps after {t_min * 1e-9:.3f} s on "
            f"{self.streams['image'].topic} and {self.streams['depth'].topic}",
            check=self._check_fresh,
        )
        rgb_msg, depth_msg = pair
        return self._frame(rgb_msg, depth_msg)

    def _frame(self, rgb_msg: Image, depth_msg: Image) -> Camera1Frame:
        try:
            rgb = to_rgb(image_pixels(rgb_msg), rgb_msg.encoding)
            if depth_msg.encoding not in DEPTH_ENCODINGS:
                raise ValueError(
                    f"depth encoding {depth_msg.encoding!r} on {self.streams['depth'].topic}; "
                    f"expected one of {DEPTH_ENCODINGS}"
                )
            want = self.cfg.depth_encoding
            if want is not None and depth_msg.encoding != want:
                raise ValueError(f"depth is {depth_msg.encoding}, the profile expects {want}")
            depth = depth_metres(image_pixels(depth_msg), depth_msg.encoding)
        except ValueError as exc:
            raise HardwareFault(self.name, str(exc)) from None
        if depth.shape != rgb.shape[:2]:
            raise HardwareFault(
                self.name,
                f"registered depth is {depth.shape[1]}x{depth.shape[0]} but colour is "
                f"{rgb.shape[1]}x{rgb.shape[0]}: set the wrapper's depth resolution to the "
                "colour stream's",
            )
        cam = self.camera
        if (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
            cam = cam.scaled(rgb.shape[1], rgb.shape[0])
        x = float(self.pose_x())
        t = rgb_msg.header.stamp
        return Camera1Frame(
            rgb=rgb,
            depth=depth,
            camera=cam,
            T_S_C1=self.rig.T_S_C1(x),
            x_m=x,
            stamp_s=int(t.sec) + int(t.nanosec) * 1e-9,
        )
