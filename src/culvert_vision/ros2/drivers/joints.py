"""What every pan-tilt driver client shares: the measured angles from a ``JointState`` topic
(the joint_state_broadcaster's ``/joint_states``, the FLIR PTU driver's ``state`` remapped to
it), and the wait for a gimbal at rest at its target."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

from sensor_msgs.msg import JointState

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.ros2.drivers.common import DriverContext, stamp_ns, state_qos, wait_until


def joint_positions(msg: JointState, joints: tuple[str, str]) -> tuple[float, float] | None:
    """(pan, tilt) from a JointState that names both joints (other joints are ignored:
    ``/joint_states`` carries the whole robot's), else None."""
    pos = dict(zip(msg.name, msg.position, strict=False))
    if joints[0] not in pos or joints[1] not in pos:
        return None
    return float(pos[joints[0]]), float(pos[joints[1]])


class JointStateWatch:
    """The latest (pan, tilt) of ``joints`` on ``topic``, with its stamp and the sample
    before it (two agreeing samples: a gimbal at rest)."""

    def __init__(self, ctx: DriverContext, device: str, topic: str, joints: tuple[str, str]):
        self.ctx, self.device, self.topic, self.joints = ctx, device, topic, joints
        self.cond = threading.Condition()
        self.angles: tuple[float, float] | None = None
        self.angles_ns = 0
        self.previous: tuple[float, float] | None = None
        self._sub: Any = None

    def _on_joints(self, msg: JointState) -> None:
        v = joint_positions(msg, self.joints)
        if v is None:
            return
        with self.cond:
            self.previous = self.angles
            self.angles, self.angles_ns = v, stamp_ns(msg.header.stamp)
            self.cond.notify_all()

    def subscribe(self) -> None:
        if self._sub is None:
            self._sub = self.ctx.node.create_subscription(
                JointState, self.topic, self._on_joints, state_qos()
            )

    def wait_first(self) -> None:
        wait_until(
            self.cond,
            lambda: self.angles,
            self.ctx.discovery_timeout_s,
            self.device,
            f"no {self.topic} naming {list(self.joints)}",
        )

    def close(self) -> None:
        if self._sub is not None:
            self.ctx.node.destroy_subscription(self._sub)
            self._sub = None

    def read(self) -> tuple[float, float]:
        with self.cond:
            v = self.angles
        if v is None:
            raise HardwareFault(self.device, f"no {self.topic} yet")
        return v

    def wait_at_rest(
        self,
        target: tuple[float, float],
        *,
        after_ns: int,
        judge_ns: int,
        tolerance_rad: float,
        timeout_s: float,
        what: str,
        short: Callable[[tuple[float, float]], str],
        moved_from: tuple[float, float] | None = None,
    ) -> int:
        """Until the gimbal rests (two samples in a row agree) within ``tolerance_rad`` of
        ``target`` on samples stamped after ``after_ns``; at rest elsewhere on a sample
        stamped after ``judge_ns`` is a fault with ``short(angles)``, and with ``moved_from``
        (a gimbal with no result to wait for: the PTU) only once it has left that pose (at
        rest where it was means the command has not arrived yet; one that never arrives ends
        in the timeout). Returns the stamp of the sample at the target (when it settled)."""
        pan, tilt = target

        def off(v: tuple[float, float]) -> float:
            return max(abs(v[0] - pan), abs(v[1] - tilt))

        def judged() -> tuple[bool, tuple[float, float]] | None:
            # one sample taken while it still swept through the target (seen late on a
            # loaded link) is not "reached": two agreeing samples are a gimbal at rest
            v, u = self.angles, self.previous
            if v is None or u is None or self.angles_ns < after_ns:
                return None
            if max(abs(v[0] - u[0]), abs(v[1] - u[1])) > 0.25 * tolerance_rad:
                return None
            if off(v) <= tolerance_rad:
                return True, v
            if moved_from is not None and (
                max(abs(v[0] - moved_from[0]), abs(v[1] - moved_from[1])) <= tolerance_rad
            ):
                return None
            return (False, v) if self.angles_ns >= judge_ns else None

        ok, v = wait_until(
            self.cond, judged, timeout_s, self.device, f"no {self.topic} at the goal {what}"
        )
        if not ok:
            raise HardwareFault(self.device, short(v))
        with self.cond:
            return self.angles_ns


def deg_pair(v: tuple[float, float]) -> str:
    return f"({math.degrees(v[0]):.2f}, {math.degrees(v[1]):.2f}) deg"
