"""The pan-tilt behind a ros2_control ``joint_trajectory_controller``: goals on its
``follow_joint_trajectory`` action (``control_msgs/action/FollowJointTrajectory``), measured
angles on ``/joint_states`` (the ``joint_state_broadcaster``).

The controller's behaviour, as it is: an invalid goal (unknown joints, wrong joint count, no
points) is REJECTED at goal response with no error code; it does not check position limits
(ros2_control clamps the command), so an out-of-limit goal ends at the limit and then, with a
goal tolerance, ABORTS with ``GOAL_TOLERANCE_VIOLATED``, or without one SUCCEEDS short of the
target. So: our safety clamp first (what is commanded is what the rig allows); a rejected
goal, an aborted one (with its error code and string) and a "success" whose ``/joint_states``
are short of the target are all a :class:`HardwareFault`.
"""

from __future__ import annotations

import math
from typing import Any

from builtin_interfaces.msg import Duration
from rclpy.action import ActionClient
from trajectory_msgs.msg import JointTrajectoryPoint

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.hardware import HardwareFault, PanTiltCommand
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.drivers.common import DriverContext, wait_service
from culvert_vision.ros2.drivers.config import JtcConfig
from culvert_vision.ros2.drivers.joints import JointStateWatch, deg_pair
from culvert_vision.ros2.graph import wait_future

#: control_msgs FollowJointTrajectory result codes -> names (for the fault message)
ERROR_CODES = {
    0: "SUCCESSFUL",
    -1: "INVALID_GOAL",
    -2: "INVALID_JOINTS",
    -3: "OLD_HEADER_TIMESTAMP",
    -4: "PATH_TOLERANCE_VIOLATED",
    -5: "GOAL_TOLERANCE_VIOLATED",
}


def duration_msg(seconds: float) -> Duration:
    ns = max(0, round(seconds * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class JtcPanTilt:
    """:class:`~culvert_vision.mission.hardware.PanTilt` over a joint_trajectory_controller."""

    name = "pan_tilt"

    def __init__(self, ctx: DriverContext, rig: Rig, config: JtcConfig | None = None) -> None:
        self.ctx, self.rig = ctx, rig
        self.cfg = config or JtcConfig()
        self._connected = False
        self._client: Any = None
        self.joints = JointStateWatch(ctx, self.name, self.cfg.joint_states, self.cfg.joints)
        # the generation the profile names, before control_msgs is imported (one a process)
        build_interfaces.use_control_msgs(self.cfg.control_msgs)
        self.Action = build_interfaces.load_actions("control_msgs").FollowJointTrajectory

    @property
    def limits_rad(self) -> tuple[tuple[float, float], tuple[float, float]]:
        return (tuple(self.rig.pan_limits_rad), tuple(self.rig.tilt_limits_rad))  # type: ignore[return-value]

    def connect(self) -> None:
        node, cfg = self.ctx.node, self.cfg
        self.ctx.clock.connect()  # with sim time: /clock first, every stamp needs it
        if self._client is None:
            self._client = ActionClient(node, self.Action, cfg.action)
            self.joints.subscribe()
        try:
            wait_service(
                self._client,
                self.name,
                cfg.action,
                self.ctx.discovery_timeout_s,
                self.ctx.match_settle_s,
            )
        except HardwareFault:
            self._raise_if_other_generation()
            raise
        self.joints.wait_first()
        self._connected = True

    def _raise_if_other_generation(self) -> None:
        """An action server that is on the graph but never matches: its FollowJointTrajectory
        is another control_msgs generation (a Kilted controller and a Jazzy profile, or the
        other way round). A pre-flight error naming both and the profile key to change."""
        from culvert_vision.errors import PreflightError

        topic = f"{self.cfg.action}/_action/feedback"
        theirs = {
            str(getattr(p, "topic_type_hash", "") or "")
            for p in self.ctx.node.get_publishers_info_by_topic(topic)
        } - {""}
        ours = build_interfaces.loaded_feedback_hash()
        if not theirs or ours in theirs:
            return
        known = build_interfaces.generation_hashes()
        names = sorted({g for g, h in known.items() if h in theirs} - {"humble"}) or ["another"]
        fix = (
            f"set devices.pan_tilt.control_msgs: {names[0]}"
            if names[0] != "another"
            else "name the controller's ROS 2 distribution in devices.pan_tilt.control_msgs"
        )
        raise PreflightError(
            "device.pan_tilt.control_msgs",
            f"the controller at {self.cfg.action} speaks control_msgs {names[0]} "
            f"(FollowJointTrajectory feedback {sorted(theirs)[0][:20]}...), the profile says "
            f"{self.cfg.control_msgs} ({(ours or '?')[:20]}...); the two never match on the "
            f"wire: {fix}",
        )

    def disconnect(self) -> None:
        if self._client is not None:
            self._client.destroy()
            self._client = None
        self.joints.close()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def read(self) -> tuple[float, float]:
        return self.joints.read()

    def goal(self, pan: float, tilt: float, duration_s: float) -> Any:
        """The FollowJointTrajectory goal to (pan, tilt), reached ``duration_s`` after start."""
        cfg = self.cfg
        g = self.Action.Goal()
        g.trajectory.joint_names = list(cfg.joints)
        pt = JointTrajectoryPoint()
        pt.positions = [float(pan), float(tilt)]
        pt.velocities = [0.0, 0.0]
        pt.time_from_start = duration_msg(duration_s)
        g.trajectory.points = [pt]
        g.goal_time_tolerance = duration_msg(cfg.goal_time_tolerance_s)
        if cfg.goal_tolerance_rad is not None:
            JT = _joint_tolerance_type()
            g.goal_tolerance = [
                JT(name=j, position=float(cfg.goal_tolerance_rad)) for j in cfg.joints
            ]
        return g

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
        swing = max(abs(pan - cur[0]), abs(tilt - cur[1]))
        duration = max(cfg.min_duration_s, swing / self.rig.slew_rad_s)
        t0 = self.ctx.clock.now()
        self.ctx.motion.start()
        target = f"({math.degrees(pan):.2f}, {math.degrees(tilt):.2f}) deg"
        try:
            gh = wait_future(
                self._client.send_goal_async(self.goal(pan, tilt, duration)),
                cfg.timeout_s,
                "the goal response",
            )
        except TimeoutError:
            raise HardwareFault(
                self.name, f"{cfg.action} did not answer a goal within {cfg.timeout_s:.0f} s"
            ) from None
        if not gh.accepted:
            raise HardwareFault(
                self.name,
                f"{cfg.action} rejected the goal to {target} (the controller rejects unknown "
                f"joints, a wrong joint count or an empty trajectory: are its joints "
                f"{list(cfg.joints)}?)",
            )
        try:
            res = wait_future(
                gh.get_result_async(),
                duration + cfg.goal_time_tolerance_s + cfg.timeout_s,
                "the trajectory's result",
            )
        except TimeoutError:
            raise HardwareFault(
                self.name, f"{cfg.action} gave no result for the goal to {target}"
            ) from None
        from action_msgs.msg import GoalStatus

        r = res.result
        if res.status != GoalStatus.STATUS_SUCCEEDED or r.error_code != 0:
            status = {GoalStatus.STATUS_ABORTED: "aborted", GoalStatus.STATUS_CANCELED: "canceled"}
            raise HardwareFault(
                self.name,
                f"{cfg.action} {status.get(res.status, f'ended ({res.status})')} the goal to "
                f"{target}: {ERROR_CODES.get(r.error_code, r.error_code)}"
                + (f" ({r.error_string})" if r.error_string else ""),
            )
        # /joint_states lag the controller's result a little: wait for angles at the target,
        # and judge "short of it" only on angles stamped a goal-time tolerance after the result.
        t_done = self.ctx.clock.now_ns()
        tol = cfg.reached_tolerance_rad
        settled_ns = self.joints.wait_at_rest(
            (pan, tilt),
            after_ns=t_done,
            judge_ns=t_done + round(cfg.goal_time_tolerance_s * 1e9),
            tolerance_rad=tol,
            timeout_s=cfg.goal_time_tolerance_s + cfg.timeout_s,
            what=target,
            short=lambda v: (
                f"{cfg.action} reported success but {cfg.joint_states} say {deg_pair(v)}, "
                f"short of {target} (over {math.degrees(tol):.2f} deg off: a joint limit in "
                "the URDF, or an obstruction)"
            ),
        )
        self.ctx.motion.settled(settled_ns)
        return PanTiltCommand(
            float(pan_rad), float(tilt_rad), pan, tilt, max(0.0, self.ctx.clock.now() - t0)
        )


def _joint_tolerance_type() -> Any:
    import importlib

    build_interfaces.ensure()
    return importlib.import_module("control_msgs.msg").JointTolerance
