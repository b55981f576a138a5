"""The base through ``bdaiinstitute/spot_ros2``, as it is: ``std_srvs/Trigger`` services
(``claim``, ``power_on``, ``stand``, ``stop``), the ``trajectory`` action
(``spot_msgs/action/Trajectory``: a pose in ``body`` and a duration, of which the driver reads
whole seconds) and ``odometry`` (``nav_msgs/Odometry``, ``odom`` -> ``body``).

The driver accepts every trajectory goal and refuses cancels; a robot that is not claimed,
powered or standing reports "Moving to goal" until the duration has passed and then aborts with
"timeout". So connect claims, powers on and stands (each checked); a move is one or more goals
computed from odometry (the walk, then corrections of what odometry says is left: distance,
lateral drift and heading), each with a duration bounded by distance and speed; a goal under
which odometry does not move is stopped early with ``stop`` and is a fault; ``stop`` is the
safe state. Odometry is republished into the culvert frame.

The culvert frame S: x along the culvert axis, the robot's heading at the start of the mission,
through the robot's position then (at ``start_x_m``). Its anchor in the odom frame is kept in the
run folder, so a resumed mission (a new process) goes on in the same frame.
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
import time
from pathlib import Path
from typing import Any

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient
from std_srvs.srv import Trigger

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault, MoveResult
from culvert_vision.robots.safety import check_odometry_continuity
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.drivers.common import (
    DriverContext,
    call,
    stamp_ns,
    state_qos,
    wait_service,
    wait_until,
)
from culvert_vision.ros2.drivers.config import SpotRos2Config
from culvert_vision.ros2.drivers.planar import (
    Pose2,
    body_goal,
    goal_duration_s,
    pose_of,
    reanchor,
    to_culvert,
    wrap,
)
from culvert_vision.ros2.graph import wait_future

ANCHOR_FILE = "base-anchor.json"


class SpotRos2Base:
    """:class:`~culvert_vision.mission.hardware.AxialBase` over spot_ros2."""

    name = "base"

    def __init__(self, ctx: DriverContext, rig: Rig, config: SpotRos2Config | None = None) -> None:
        self.ctx, self.rig = ctx, rig
        self.cfg = config or SpotRos2Config()
        self.Action = build_interfaces.load_actions("spot_msgs").Trajectory
        self._connected = False
        self.cond = threading.Condition()
        self._odom: Odometry | None = None
        self._previous: Odometry | None = None  # the sample before _odom
        self._odom_wall = 0.0
        self._anchor: Pose2 | None = None
        self._odom_fault: str | None = None  # odometry that jumped: the mission must stop
        self._entities: list[Any] = []
        self.clients: dict[str, Any] = {}
        self._action: Any = None
        self._pub: Any = None

    # -- odometry --------------------------------------------------------------------------------
    def _on_odom(self, msg: Odometry) -> None:
        with self.cond:
            prev, anchor = self._odom, self._anchor
            if prev is not None and anchor is not None and self._odom_fault is None:
                self._check_continuity(prev, msg, anchor)
                anchor = self._anchor
            self._previous, self._odom, self._odom_wall = prev, msg, time.monotonic()
            self.cond.notify_all()
        if anchor is not None and self._pub is not None:
            self._pub.publish(self._culvert_odom(msg, anchor))

    def _culvert_odom(self, msg: Odometry, anchor: Pose2) -> Odometry:
        p = to_culvert(pose_of(msg), anchor, self.cfg.start_x_m)
        out = Odometry()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = self.cfg.culvert_frame
        out.child_frame_id = msg.child_frame_id
        out.pose.pose.position.x, out.pose.pose.position.y = p.x, p.y
        out.pose.pose.orientation.z = math.sin(p.yaw / 2.0)
        out.pose.pose.orientation.w = math.cos(p.yaw / 2.0)
        return out

    def _check_continuity(self, prev: Odometry, msg: Odometry, anchor: Pose2) -> None:
        """A sample the robot cannot have moved to from the one before (a driver restart
        begins its odometry again at its origin) latches a fault, and the culvert frame is
        re-anchored so that the robot keeps the position it had before the jump (it does not
        move while its driver restarts): the run folder's anchor is replaced, so a resume goes
        on in the same culvert frame. Called with ``cond`` held."""
        chk = check_odometry_continuity(
            (prev.pose.pose.position.x, prev.pose.pose.position.y),
            stamp_ns(prev.header.stamp) * 1e-9,
            (msg.pose.pose.position.x, msg.pose.pose.position.y),
            stamp_ns(msg.header.stamp) * 1e-9,
            3.0 * max(self.speed_m_s, 0.1),  # a robot walks at most this fast
        )
        if chk.ok:
            return
        before_S = self._extrapolated_S(prev, msg, anchor)
        self._anchor = reanchor(pose_of(msg), before_S, self.cfg.start_x_m)
        self._write_anchor(msg, self._anchor, reset=chk.detail)
        self._odom_fault = (
            f"{self.cfg.name('odometry')}: {chk.detail}; stopped. The culvert frame was "
            f"re-anchored at x = {before_S.x:.2f} m, where the robot was: resume the run"
        )

    def _extrapolated_S(self, prev: Odometry, msg: Odometry, anchor: Pose2) -> Pose2:
        """Where the robot was at ``msg``'s stamp, in the culvert frame: the last good sample
        moved on at the velocity of the two last good ones (a walking robot keeps walking
        while its driver restarts)."""
        p1 = to_culvert(pose_of(prev), anchor, self.cfg.start_x_m)
        pp = self._previous
        if pp is None:
            return p1
        p0 = to_culvert(pose_of(pp), anchor, self.cfg.start_x_m)
        t0, t1 = stamp_ns(pp.header.stamp), stamp_ns(prev.header.stamp)
        t2 = stamp_ns(msg.header.stamp)
        if t1 <= t0 or t2 <= t1:
            return p1
        f = (t2 - t1) / (t1 - t0)
        return Pose2(p1.x + f * (p1.x - p0.x), p1.y + f * (p1.y - p0.y), p1.yaw)

    def _check_odom_fresh(self) -> None:
        if self._odom_fault is not None:
            raise HardwareFault(self.name, self._odom_fault)
        age = time.monotonic() - self._odom_wall
        if self._odom is None or age > self.cfg.stale_after_s:
            raise HardwareFault(
                self.name,
                f"no odometry on {self.cfg.name('odometry')} for {age:.1f} s "
                "(has the spot_ros2 driver stopped?)",
            )

    def pose_S(self) -> Pose2:
        """Where odometry says the robot is, in the culvert frame."""
        with self.cond:
            m, anchor = self._odom, self._anchor
        if m is None or anchor is None:
            raise HardwareFault(self.name, f"no odometry on {self.cfg.name('odometry')} yet")
        self._check_odom_fresh()
        return to_culvert(pose_of(m), anchor, self.cfg.start_x_m)

    def pose_x(self) -> float:
        return self.pose_S().x

    # -- life cycle ------------------------------------------------------------------------------
    def connect(self) -> None:
        node, cfg, ctx = self.ctx.node, self.cfg, self.ctx
        self.ctx.clock.connect()  # with sim time: /clock first, every stamp needs it
        if not self._entities:
            self._pub = node.create_publisher(Odometry, cfg.culvert_odometry, state_qos(1))
            sub = node.create_subscription(
                Odometry, cfg.name("odometry"), self._on_odom, state_qos()
            )
            self._action = ActionClient(node, self.Action, cfg.name("trajectory"))
            for s in ("claim", "power_on", "stand", "stop"):
                self.clients[s] = node.create_client(Trigger, cfg.name(s))
            self._entities = [sub]
        for s in ("claim", "power_on", "stand", "stop"):
            wait_service(self.clients[s], self.name, cfg.name(s), ctx.discovery_timeout_s, 0.0)
        wait_service(
            self._action,
            self.name,
            cfg.name("trajectory"),
            ctx.discovery_timeout_s,
            ctx.match_settle_s,
        )
        wait_until(
            self.cond,
            lambda: self._odom,
            ctx.discovery_timeout_s,
            self.name,
            f"no odometry on {cfg.name('odometry')}",
        )
        self._check_clock()
        for s in ("claim", "power_on", "stand"):
            resp = call(
                self.clients[s], Trigger.Request(), self.name, cfg.name(s), cfg.service_timeout_s
            )
            if not resp.success:
                raise HardwareFault(
                    self.name, f"{cfg.name(s)} failed: {resp.message or 'no message'}"
                )
        self._anchor = self._load_or_set_anchor()
        with self.cond:
            m = self._odom
        assert m is not None
        self.ctx.motion.settled(stamp_ns(m.header.stamp))
        self._connected = True

    def _check_clock(self) -> None:
        """Odometry stamped far from our clock makes "after the robot settled" meaningless:
        a simulator's /clock with wall time here, or unsynchronised computers. Judged on a
        sample received now (the first one may be a latched, old one)."""
        with self.cond:
            t_wall = time.monotonic()

        def fresh() -> Odometry | None:
            return self._odom if self._odom_wall >= t_wall else None

        m = wait_until(
            self.cond,
            fresh,
            self.cfg.stale_after_s,
            self.name,
            f"no odometry on {self.cfg.name('odometry')}",
        )
        skew = stamp_ns(m.header.stamp) * 1e-9 - self.ctx.clock.now()
        if abs(skew) > self.cfg.max_clock_skew_s:
            mode = "sim (/clock)" if self.ctx.clock.simulated else "system"
            raise HardwareFault(
                self.name,
                f"{self.cfg.name('odometry')} is stamped {skew:+.1f} s from this computer's "
                f"{mode} clock: with a simulator's /clock use the profile's clock: ros2, "
                "else synchronise the clocks (chrony) of the robot's computers and this one",
            )

    def _load_or_set_anchor(self) -> Pose2:
        """The culvert frame's anchor: the run folder's (a resumed mission), else the robot's
        pose now (kept there for a resume)."""
        d = self.ctx.state_dir
        path = Path(d) / ANCHOR_FILE if d is not None else None
        if path is not None and path.is_file():
            a = json.loads(path.read_text())
            if a.get("odometry") != self.cfg.name("odometry"):
                self.ctx.warn(
                    self.name,
                    f"the run's culvert frame was anchored on {a.get('odometry')}, now "
                    f"{self.cfg.name('odometry')}: positions continue only if both are the "
                    "same robot's odometry",
                )
            return Pose2(float(a["x"]), float(a["y"]), float(a["yaw"]))
        with self.cond:
            m = self._odom
        assert m is not None
        p = pose_of(m)
        self._write_anchor(m, p)
        return p

    def _write_anchor(self, m: Odometry, anchor: Pose2, reset: str | None = None) -> None:
        """Keep the culvert frame's anchor in the run folder (for a resume); ``reset``: why it
        was moved (odometry that jumped), kept beside it."""
        d = self.ctx.state_dir
        if d is None:
            return
        from culvert_vision.runfolder.atomic import atomic_write_json

        doc: dict[str, Any] = {
            "odometry": self.cfg.name("odometry"),
            "frame_id": m.header.frame_id,
            "x": anchor.x,
            "y": anchor.y,
            "yaw": anchor.yaw,
            "start_x_m": self.cfg.start_x_m,
        }
        if reset is not None:
            doc["reanchored"] = {"why": reset, "stamp_s": stamp_ns(m.header.stamp) * 1e-9}
        atomic_write_json(Path(d) / ANCHOR_FILE, doc)

    def preflight(self) -> list[Any]:
        """Odometry alive (claim, power and stand were checked at connect)."""
        from culvert_vision.core.ports import CheckResult

        try:
            self._check_odom_fresh()
        except HardwareFault as exc:
            return [CheckResult("device.base.odometry", False, str(exc))]
        return [CheckResult("device.base.odometry", True, self.cfg.name("odometry"))]

    def disconnect(self) -> None:
        node = self.ctx.node
        for e in self._entities:
            node.destroy_subscription(e)
        if self._pub is not None:
            node.destroy_publisher(self._pub)
        for c in self.clients.values():
            node.destroy_client(c)
        if self._action is not None:
            self._action.destroy()
        self._entities, self.clients, self._action, self._pub = [], {}, None, None
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    # -- motion ----------------------------------------------------------------------------------
    @property
    def speed_m_s(self) -> float:
        return self.cfg.speed_m_s or self.rig.base_speed_m_s

    def _arrived(self, p: Pose2, x_m: float) -> bool:
        c = self.cfg
        return (
            abs(x_m - p.x) <= c.position_tolerance_m
            and abs(p.y) <= c.lateral_tolerance_m
            and abs(p.yaw) <= c.heading_tolerance_rad
        )

    def move_to(self, x_m: float) -> MoveResult:
        if not self._connected:
            raise HardwareFault(self.name, "not connected: call connect() first")
        if not math.isfinite(x_m):
            raise HardwareFault(self.name, f"target x must be finite, got {x_m}")
        t0 = self.ctx.clock.now()
        self.ctx.motion.start()
        for _ in range(self.cfg.max_goals):
            p = self.pose_S()
            if self._arrived(p, x_m):
                break
            self._walk(body_goal(p, x_m), x_m)
        else:
            p = self.pose_S()
            if not self._arrived(p, x_m):
                raise HardwareFault(
                    self.name,
                    f"not at x = {x_m:.3f} m after {self.cfg.max_goals} trajectory goals: "
                    f"odometry says x = {p.x:.3f} m, y = {p.y:.3f} m, heading "
                    f"{math.degrees(p.yaw):.1f} deg in the culvert frame",
                )
        if self.cfg.settle_s > 0:
            self.ctx.clock.sleep(self.cfg.settle_s)
        with self.cond:
            m = self._odom
        assert m is not None
        self.ctx.motion.settled(stamp_ns(m.header.stamp))
        p = self.pose_S()
        return MoveResult(x_m=p.x, duration_s=max(0.0, self.ctx.clock.now() - t0))

    def _walk(self, goal_B: Pose2, x_m: float) -> None:
        """One trajectory goal, watched: odometry must move under it."""
        cfg = self.cfg
        dur = goal_duration_s(goal_B, self.speed_m_s, cfg.turn_rate_rad_s, cfg.duration_margin_s)
        g = self.Action.Goal()
        ps: PoseStamped = g.target_pose
        ps.header.frame_id = cfg.body_frame
        ps.header.stamp = self.ctx.node.get_clock().now().to_msg()
        ps.pose.position.x, ps.pose.position.y = goal_B.x, goal_B.y
        ps.pose.orientation.z = math.sin(goal_B.yaw / 2.0)
        ps.pose.orientation.w = math.cos(goal_B.yaw / 2.0)
        g.duration.sec = dur
        g.precise_positioning = cfg.precise_positioning
        action = cfg.name("trajectory")
        what = (
            f"the trajectory goal to x = {x_m:.3f} m ({goal_B.x:+.3f}, {goal_B.y:+.3f} m in body)"
        )
        if not self._action.server_is_ready():
            raise HardwareFault(self.name, f"{action} is not available (the driver is gone?)")
        # Every wait below watches odometry: a driver that dies under a goal is a fault within
        # stale_after_s, not a wait for a reply that never comes.
        gh = self._await(self._action.send_goal_async(g), cfg.service_timeout_s, action, what)
        if not gh.accepted:
            raise HardwareFault(self.name, f"{action} rejected {what}")
        result = gh.get_result_async()
        # The stall watch, on odometry's own stamps (its cadence and any lag do not matter):
        # samples stall_s apart that have not moved, short of the goal, are a stall. A short
        # goal gets a shorter watch, so a stall is seen before the driver's timeout.
        stall_ns = round(min(cfg.stall_s, max(1.5, 0.5 * dur)) * 1e9)
        # (and 0.3 wall seconds at least: a simulator faster than real time must not make the
        # link's latency look like a stall)
        p0, s0, w0 = self.pose_S(), self._odom_stamp_ns(), time.monotonic()

        def stalled() -> None:
            nonlocal p0, s0, w0
            p, s = self.pose_S(), self._odom_stamp_ns()
            if math.hypot(p.x - p0.x, p.y - p0.y) + abs(wrap(p.yaw - p0.yaw)) >= cfg.stall_m:
                p0, s0, w0 = p, s, time.monotonic()
            elif self._arrived(p, x_m):
                s0, w0 = s, time.monotonic()  # there, and the result is on its way: no stall
            elif s - s0 > stall_ns and time.monotonic() - w0 > 0.3:
                self.stop()
                raise HardwareFault(
                    self.name,
                    f"odometry did not move for {stall_ns * 1e-9:g} s under {what}; stopped it "
                    "(spot_ros2 reports 'Moving to goal' when the robot is not claimed, "
                    "powered on and standing: is the lease taken, or the robot e-stopped or "
                    "blocked?)",
                )

        # robot time may run slower than wall time: allow twice the duration in wall seconds
        self._await(result, dur * 2 + cfg.service_timeout_s, action, what, stalled)
        r = result.result()
        from action_msgs.msg import GoalStatus

        if r.status != GoalStatus.STATUS_SUCCEEDED or not r.result.success:
            why = r.result.message or "no message"
            hint = (
                " (spot_ros2 says so when the robot is not claimed, powered on and standing, "
                "or did not get there in the goal's duration)"
                if why == "timeout"
                else ""
            )
            raise HardwareFault(self.name, f"{action} aborted {what}: {why}{hint}")
        self._fresh_odometry(what)

    def _odom_stamp_ns(self) -> int:
        with self.cond:
            m = self._odom
        return 0 if m is None else stamp_ns(m.header.stamp)

    def _fresh_odometry(self, what: str) -> None:
        """Until odometry stamped after now shows the robot at rest (two samples in a row that
        agree): the pose where the goal ended, not one from the walk seen late, which the next
        correction would be computed from."""
        t = self.ctx.clock.now_ns()

        def at_rest() -> bool:
            m, u = self._odom, self._previous
            if m is None or u is None or stamp_ns(m.header.stamp) < t:
                return False
            a, b = pose_of(m), pose_of(u)
            return math.hypot(a.x - b.x, a.y - b.y) + abs(wrap(a.yaw - b.yaw)) < 0.005

        wait_until(
            self.cond,
            at_rest,
            self.cfg.stale_after_s + self.cfg.stall_s,
            self.name,
            f"no odometry of the robot at rest on {self.cfg.name('odometry')} after {what}",
        )

    def _await(
        self,
        future: Any,
        timeout_s: float,
        action: str,
        what: str,
        check: Any = None,
    ) -> Any:
        """The future's result, checking odometry (and ``check``) while waiting; a timeout
        stops the robot and is a fault."""
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        deadline = time.monotonic() + timeout_s
        while not done.wait(0.05):
            self.pose_S()  # raises on stale odometry: the driver is gone
            if check is not None:
                check()
            if time.monotonic() > deadline:
                self.stop()
                raise HardwareFault(self.name, f"{action} did not answer {what}")
        return future.result()

    def stop(self) -> None:
        """``stop`` (the safe state): best effort, never raises, bounded."""
        c = self.clients.get("stop")
        if c is not None and c.service_is_ready():
            with contextlib.suppress(Exception):  # best effort on a dead link
                wait_future(c.call_async(Trigger.Request()), 3.0, "stop")
