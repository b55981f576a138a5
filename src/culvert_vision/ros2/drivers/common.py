"""What the vendor-driver clients share: the mission's node and clock, the robot's motion state
(when it last settled), journal warnings, and small helpers for streams, services and
parameters.

Every wait is bounded in wall seconds and raises :class:`HardwareFault` naming the device and
the topic, service or action that did not answer; nothing blocks forever. Callers block in
their own thread; the graph's executor thread fills the buffers.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.ros2.drivers.transport import (
    PublisherQos,
    TransportConfig,
    check_publisher_qos,
    check_socket_buffers,
    read_sysctl,
)
from culvert_vision.ros2.graph import wait_discovered, wait_future

#: (device, message) -> None: where a device's warnings go (the mission journal).
WarnFn = Callable[[str, str], None]


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def sensor_qos(reliability: str, depth: int = 5) -> QoSProfile:
    """A subscription that matches a driver's image publisher: best effort matches both a
    best-effort and a reliable publisher (image_transport's default is reliable)."""
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=(
            ReliabilityPolicy.BEST_EFFORT
            if reliability == "best_effort"
            else ReliabilityPolicy.RELIABLE
        ),
        durability=DurabilityPolicy.VOLATILE,
    )


def state_qos(depth: int = 10) -> QoSProfile:
    """Reliable, volatile: matches the drivers' state publishers (spot_ros2's transient-local
    odometry, the joint_state_broadcaster's reliable joint_states)."""
    return QoSProfile(
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class GraphClock:
    """Mission time from the node's ROS clock: ``/clock`` with sim time (a simulator, which
    free-runs: ``sleep`` waits for it), else wall time."""

    def __init__(self, node: Node, *, sim_time: bool, timeout_s: float = 30.0) -> None:
        self.node, self.simulated, self.timeout_s = node, sim_time, timeout_s

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def now(self) -> float:
        return self.now_ns() * 1e-9

    def connect(self) -> None:
        if self.simulated:
            deadline = time.monotonic() + self.timeout_s
            while self.now_ns() == 0:
                if time.monotonic() > deadline:
                    raise HardwareFault("clock", f"no /clock within {self.timeout_s:.0f} s")
                time.sleep(0.02)

    def sleep(self, seconds: float) -> None:
        if seconds < 0 or not math.isfinite(seconds):
            raise ValueError(f"cannot sleep {seconds} s")
        if not self.simulated:
            time.sleep(seconds)
            return
        target = self.now_ns() + round(seconds * 1e9)
        last, last_wall = self.now_ns(), time.monotonic()
        while (t := self.now_ns()) < target:
            if t != last:
                last, last_wall = t, time.monotonic()
            elif time.monotonic() - last_wall > self.timeout_s:
                raise HardwareFault("clock", f"/clock stopped at {t * 1e-9:.3f} s")
            time.sleep(0.005)


@dataclass
class Motion:
    """When the robot last stopped moving (ROS time, ns), set by the base and the gimbal: a
    capture uses only data stamped after it."""

    settled_ns: int = 0
    moving: bool = False
    cond: threading.Condition = field(default_factory=threading.Condition)

    def start(self) -> None:
        with self.cond:
            self.moving = True

    def settled(self, t_ns: int) -> None:
        with self.cond:
            self.moving = False
            self.settled_ns = max(self.settled_ns, int(t_ns))


@dataclass
class DriverContext:
    """What the driver clients of one robot share."""

    node: Node
    clock: GraphClock
    warn: WarnFn
    motion: Motion = field(default_factory=Motion)
    discovery_timeout_s: float = 20.0
    match_settle_s: float = 0.5
    state_dir: Any = None  # Path of the run folder, for state that must survive a resume
    transport: TransportConfig = field(default_factory=TransportConfig)  # the profile's


class Stream:
    """The latest messages of one topic, keyed by stamp, with the wall time of the last one."""

    def __init__(self, topic: str, keep: int = 8, cond: threading.Condition | None = None) -> None:
        self.topic, self.keep = topic, keep
        self.cond = cond or threading.Condition()  # shared by streams that are read together
        self.msgs: OrderedDict[int, Any] = OrderedDict()
        self.last_wall: float | None = None
        self.count = 0

    def put(self, msg: Any) -> None:
        with self.cond:
            self.msgs[stamp_ns(msg.header.stamp)] = msg
            while len(self.msgs) > self.keep:
                self.msgs.popitem(last=False)
            self.last_wall = time.monotonic()
            self.count += 1
            self.cond.notify_all()

    def latest(self) -> Any | None:
        with self.cond:
            return next(reversed(self.msgs.values())) if self.msgs else None

    def age_s(self) -> float:
        """Wall seconds since the last message (inf if none yet)."""
        return math.inf if self.last_wall is None else time.monotonic() - self.last_wall

    def wait_first(self, device: str, timeout_s: float) -> Any:
        return wait_until(self.cond, self.latest, timeout_s, device, f"no message on {self.topic}")


def wait_until(
    cond: threading.Condition,
    predicate: Callable[[], Any],
    timeout_s: float,
    device: str,
    what: str,
    check: Callable[[], None] | None = None,
) -> Any:
    """Block until ``predicate()`` is truthy (returned); else :class:`HardwareFault`
    ``"<what> within <timeout> s"``. ``check`` runs on every wake-up and may raise."""
    deadline = time.monotonic() + timeout_s
    with cond:
        while True:
            v = predicate()
            if v is not None and v is not False:
                return v
            if check is not None:
                check()
            left = deadline - time.monotonic()
            if left <= 0:
                raise HardwareFault(device, f"{what} within {timeout_s:.1f} s")
            cond.wait(min(left, 0.05))


def wait_matched(subscription: Any, device: str, topic: str, timeout_s: float) -> None:
    """Until ``subscription`` has matched a publisher. A frame fired on request (a software
    trigger) is published once: a subscription the driver has not matched yet loses it, and
    discovering the service that fires it says nothing about the image topic."""
    deadline = time.monotonic() + timeout_s
    while subscription.get_publisher_count() < 1:
        if time.monotonic() >= deadline:
            raise HardwareFault(
                device, f"no publisher on {topic} within {timeout_s:.1f} s (is the driver running?)"
            )
        time.sleep(0.02)


def wait_service(client: Any, device: str, name: str, timeout_s: float, settle_s: float) -> None:
    """Until a service or action server is discovered (then let the endpoints match: Fast DDS
    drops a reply to a reader it has not matched yet)."""
    if not wait_discovered(client, timeout_s):
        raise HardwareFault(device, f"{name} is not available (is the driver running?)")
    time.sleep(settle_s)


def call(client: Any, request: Any, device: str, name: str, timeout_s: float) -> Any:
    """A service call that answers within ``timeout_s`` wall seconds, else a fault."""
    if not client.service_is_ready():
        raise HardwareFault(device, f"{name} is not available (the driver is gone?)")
    try:
        return wait_future(client.call_async(request), timeout_s, name)
    except TimeoutError:
        raise HardwareFault(device, f"{name} did not answer within {timeout_s:.0f} s") from None


def set_parameters(
    client: Any, params: list[Any], device: str, node_name: str, timeout_s: float
) -> None:
    """Set parameters of a driver node one call per parameter, in order (the Spinnaker driver
    applies each to the camera as it comes; the order matters), each checked."""
    from rcl_interfaces.srv import SetParameters

    for p in params:
        req = SetParameters.Request()
        req.parameters = [p.to_parameter_msg()]
        resp = call(client, req, device, f"{node_name}/set_parameters", timeout_s)
        r = resp.results[0] if resp.results else None
        if r is None or not r.successful:
            why = r.reason if r is not None else "no result"
            raise HardwareFault(
                device, f"{node_name} refused parameter {p.name} = {p.value!r}: {why}"
            )


def publishers_qos(node: Node, topic: str) -> list[PublisherQos]:
    """What the publishers on ``topic`` offer, from the graph's endpoint info."""
    return [
        PublisherQos(
            reliable=p.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
            depth=int(p.qos_profile.depth),
        )
        for p in node.get_publishers_info_by_topic(topic)
    ]


def transport_checks(
    ctx: DriverContext,
    device: str,
    topics: list[str],
    reliability: str,
    *,
    triggered: bool,
    largest_frame: int,
) -> list[Any]:
    """Pre-flight of a camera's frames: each topic's matched publisher against the
    subscription's reliability, and (``transport.kind: udp``) the kernel's
    ``net.core.rmem_max`` against the frame size; each failure says what to change."""
    from culvert_vision.core.ports import CheckResult

    setting = f"devices.{device}.reliability"
    bad = [
        d
        for t in topics
        if (
            d := check_publisher_qos(
                t,
                reliability,
                publishers_qos(ctx.node, t),
                triggered=triggered,
                largest_frame=largest_frame,
                setting=setting,
            )
        )
    ]
    sock = check_socket_buffers(ctx.transport, largest_frame, read_sysctl("net.core.rmem_max"))
    return [
        CheckResult(f"device.{device}.qos", not bad, "; ".join(bad)),
        CheckResult(f"device.{device}.transport", not sock, sock),
    ]
