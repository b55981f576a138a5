"""The walk of a Spot along the culvert axis: power on and stand, bounded steps of synchro SE2
trajectories with the watchdog and the fault and slip checks, stop, power off.

**Watchdog**: every trajectory ends ``command_horizon_s`` after it is sent and is resent every
``renew_every_s`` by :meth:`SpotMotion.step`'s own loop, so a mission process that dies or hangs
leaves a robot that stops by itself within the horizon.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.robots.safety import (
    AxialMoveBound,
    check_axis_hold,
    check_progress,
    move_timeout_s,
)
from culvert_vision.robots.spot_sdk import state as rs
from culvert_vision.robots.spot_sdk.frames import SE2, axis_goal_in_odom, body_in_culvert
from culvert_vision.robots.spot_sdk.link import DEVICE, SpotLink

_LOG = logging.getLogger("culvert_vision.robots.spot_sdk.backend")


class SpotMotion:
    """Motion commands over a :class:`~culvert_vision.robots.spot_sdk.link.SpotLink`, and
    what they did to the robot (powered by us, commanded, standing)."""

    def __init__(self, link: SpotLink, sleep: Callable[[float], None] = time.sleep) -> None:
        self.link = link
        self.config = link.config
        self._sleep = sleep
        self.powered_by_us = False
        self.commanded = False  # a motion command (stand, trajectory) was sent
        self.standing = False

    # -- faults ------------------------------------------------------------------------------
    def raise_state_faults(self, state: Any, what: str, *, stop: bool = False) -> None:
        """Raise HardwareFault (after a stop, with ``stop``) when ``state`` shows a fault, the
        lease is lost, or the motors went off under a standing robot."""
        fault = rs.state_fault(state)
        msg = None if fault is None else fault.message
        if fault is not None and fault.power_fault:
            self.link.power_fault = True
        if msg is None and self.link.lease_failure is not None:
            msg = rs.lease_message(self.link.lease_failure)
        if msg is None and self.standing and not rs.motors_on(state):
            msg = "the motors powered off unexpectedly (a low battery, or the robot's own safety)"
        if msg is None:
            return
        if stop:
            self.stop_quietly()
        self.standing = False
        raise HardwareFault(DEVICE, f"{what}: {msg}")

    # -- standing and power ------------------------------------------------------------------
    def ensure_standing(self) -> None:
        """Power on (if the motors are off) and stand: the robot moves."""
        from bosdyn.client.power import power_on_motors
        from bosdyn.client.robot_command import blocking_stand

        if self.standing:
            return
        link, cfg = self.link, self.config
        st = link.state()
        self.raise_state_faults(st, "powering on")
        with link.sdk_errors("powering on"):
            if not rs.motors_on(st):
                power_on_motors(
                    link.clients["power"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
                self.powered_by_us = True
        self.commanded = True
        with link.sdk_errors("standing up"):
            blocking_stand(
                link.clients["robot-command"],
                timeout_sec=cfg.stand_timeout_s,
                update_frequency=1.0 / cfg.poll_s,
            )
        self.standing = True

    def power_off(self) -> None:
        """Safe power off (cut at once after a power fault), only if we moved the robot;
        a failure is logged, since the lease must still be returned after it."""
        from bosdyn.client.power import power_off_motors, safe_power_off_motors

        link, cfg = self.link, self.config
        if not (self.powered_by_us or self.commanded or link.power_fault):
            return  # we never moved it: leave the robot as we found it (spot check)
        try:
            st = link.state()
        except HardwareFault:
            return  # not answering: the E-Stop timeout and the trajectory end times stop it
        if not rs.motors_on(st) and not link.power_fault:
            return
        if not link.lease_usable():
            return
        try:
            if link.power_fault or rs.motor_error(st):
                power_off_motors(
                    link.clients["power"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
            else:
                safe_power_off_motors(
                    link.clients["robot-command"],
                    link.clients["robot-state"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
        except Exception as exc:  # the end of a mission: log and go on with the lease
            _LOG.warning("power off failed: %s", type(exc).__name__)
        self.standing = False

    # -- the walk ----------------------------------------------------------------------------
    def step(self, T_odom_S: SE2, bound: AxialMoveBound) -> None:
        """One bounded step with the watchdog, the fault checks and the slip check."""
        cfg = self.config
        goal = axis_goal_in_odom(T_odom_S, bound.target_m)
        d = bound.step_m
        deadline_s = move_timeout_s(d, cfg.max_speed_m_s, overhead_s=cfg.gait_start_s + 2.0)
        t_start = time.monotonic()
        cmd_id = self.send_trajectory(goal)
        t_sent = t_start
        while True:
            self._sleep(cfg.poll_s)
            now = time.monotonic()
            st = self.link.state()
            self.raise_state_faults(st, f"walking to x = {bound.target_m:.2f} m", stop=True)
            pose = body_in_culvert(T_odom_S, rs.odom_T_body(st))
            self._check_walk(bound, pose, now - t_start)
            status = self.trajectory_status(cmd_id)
            if status == "blocked":
                self.stop_quietly()
                raise HardwareFault(
                    DEVICE,
                    f"walking to x = {bound.target_m:.2f} m: the robot reports its path blocked "
                    f"at x = {pose.x:.2f} m (debris, an obstacle): clear it, then --resume",
                )
            arrived = abs(pose.x - bound.target_m) <= cfg.arrive_tolerance_m
            if arrived and status in ("stopped", "timed_out"):
                return
            if now - t_start > deadline_s:
                self.stop_quietly()
                raise HardwareFault(
                    DEVICE,
                    f"did not reach x = {bound.target_m:.2f} m within {deadline_s:.1f} s "
                    f"(at {pose.x:.2f} m): blocked or stalled",
                )
            if status == "timed_out" or now - t_sent >= cfg.renew_every_s:
                if status == "timed_out":
                    _LOG.warning("trajectory lapsed before renewal (a late poll); renewing")
                cmd_id = self.send_trajectory(goal)
                t_sent = now

    def _check_walk(self, bound: AxialMoveBound, pose: SE2, elapsed_s: float) -> None:
        """Slip (progress against time) and the hold on the axis; stop and raise on either."""
        cfg = self.config
        prog = check_progress(
            bound.step_m,
            pose.x - bound.from_m,
            elapsed_s,
            cfg.max_speed_m_s,
            cfg.slip_tolerance_m,
            cfg.gait_start_s,
        )
        if not prog.ok:
            self.stop_quietly()
            raise HardwareFault(DEVICE, f"walking to x = {bound.target_m:.2f} m: {prog.describe()}")
        hold = check_axis_hold(pose.y, pose.yaw, cfg.max_lateral_m, cfg.max_heading_rad)
        if not hold.ok:
            self.stop_quietly()
            raise HardwareFault(DEVICE, f"off the culvert axis: {hold.describe()}")

    def send_trajectory(self, goal_odom: SE2) -> int:
        """A synchro SE2 trajectory to ``goal_odom`` at the profile's velocity limits, ending
        ``command_horizon_s`` from now (the watchdog). Returns the command id."""
        from bosdyn.api import geometry_pb2
        from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2
        from bosdyn.client.frame_helpers import ODOM_FRAME_NAME
        from bosdyn.client.robot_command import RobotCommandBuilder

        cfg = self.config
        limit = geometry_pb2.SE2VelocityLimit(
            max_vel=geometry_pb2.SE2Velocity(
                linear=geometry_pb2.Vec2(x=cfg.max_speed_m_s, y=cfg.max_lateral_speed_m_s),
                angular=cfg.max_yaw_rate_rad_s,
            ),
            min_vel=geometry_pb2.SE2Velocity(
                linear=geometry_pb2.Vec2(x=-cfg.max_speed_m_s, y=-cfg.max_lateral_speed_m_s),
                angular=-cfg.max_yaw_rate_rad_s,
            ),
        )
        params = spot_command_pb2.MobilityParams(
            vel_limit=limit, locomotion_hint=spot_command_pb2.HINT_AUTO
        )
        cmd = RobotCommandBuilder.synchro_se2_trajectory_point_command(
            goal_odom.x, goal_odom.y, goal_odom.yaw, frame_name=ODOM_FRAME_NAME, params=params
        )
        with self.link.sdk_errors("sending a trajectory"):
            cmd_id: int = self.link.clients["robot-command"].robot_command(
                cmd,
                end_time_secs=time.time() + cfg.command_horizon_s,
                timeout=cfg.rpc_timeout_s,
            )
        return cmd_id

    def trajectory_status(self, cmd_id: int) -> str:
        """'moving', 'stopped' (at or short of its goal), 'blocked' (the robot says its goal
        cannot be reached), 'timed_out' (its end time passed) or 'other' (overridden: a stop,
        an E-Stop)."""
        from bosdyn.api import basic_command_pb2

        with self.link.sdk_errors("reading command feedback"):
            fb = self.link.clients["robot-command"].robot_command_feedback(
                cmd_id, timeout=self.config.rpc_timeout_s
            )
        mob = fb.feedback.synchronized_feedback.mobility_command_feedback
        S = basic_command_pb2.RobotCommandFeedbackStatus
        if mob.status == S.STATUS_COMMAND_TIMED_OUT:
            return "timed_out"
        if mob.status != S.STATUS_PROCESSING:
            return "other"
        se2 = mob.se2_trajectory_feedback
        F = basic_command_pb2.SE2TrajectoryCommand.Feedback
        if se2.status in (F.STATUS_STOPPED, F.STATUS_AT_GOAL):
            return "blocked" if se2.final_goal_status == F.FINAL_GOAL_STATUS_BLOCKED else "stopped"
        return "moving"

    # -- stopping ----------------------------------------------------------------------------
    def send_stop(self) -> None:
        from bosdyn.client.robot_command import NotPoweredOnError, RobotCommandBuilder

        # a trajectory of ours ends by itself within the horizon whatever happens to the stop
        with self.link.sdk_errors("stopping"):
            try:
                self.link.clients["robot-command"].robot_command(
                    RobotCommandBuilder.stop_command(),
                    lease=self.link.stop_lease(),
                    timeout=self.config.rpc_timeout_s,
                )
            except NotPoweredOnError:
                self.standing = False  # motors off (E-Stop, power fault): nothing can move

    def stop_quietly(self) -> None:
        """A stop on the way to raising another fault: its own failure is logged, not raised."""
        try:
            self.send_stop()
        except HardwareFault as exc:
            _LOG.warning("stop command failed: %s", exc)

    def sit(self) -> None:
        from bosdyn.client.robot_command import RobotCommandBuilder

        with self.link.sdk_errors("sitting down"):
            self.link.clients["robot-command"].robot_command(
                RobotCommandBuilder.synchro_sit_command(), timeout=self.config.rpc_timeout_s
            )
        self.standing = False
