"""The stand-in's gRPC services: one servicer class per Spot service, each subclassing the
servicer base ``bosdyn.api`` ships (so this module needs the [spot] extra; :mod:`.server`
imports it when a stand-in starts). What the robot does is :class:`~.model.StandinRobot`."""

from __future__ import annotations

import ctypes
import math
import secrets
import time
from typing import Any

from bosdyn.api import (
    auth_pb2,
    auth_service_pb2_grpc,
    basic_command_pb2,
    directory_pb2,
    directory_service_pb2_grpc,
    estop_pb2,
    estop_service_pb2_grpc,
    geometry_pb2,
    lease_pb2,
    lease_service_pb2_grpc,
    power_pb2,
    power_service_pb2_grpc,
    robot_command_pb2,
    robot_command_service_pb2_grpc,
    robot_id_pb2,
    robot_id_service_pb2_grpc,
    robot_state_pb2,
    robot_state_service_pb2_grpc,
    time_sync_pb2,
    time_sync_service_pb2_grpc,
)
from bosdyn.api.spot import robot_command_pb2 as spot_command_pb2

from culvert_vision.robots.spot_sdk.frames import SE2
from culvert_vision.robots.spot_sdk.standin.model import StandinRobot

AUTHORITY = "api.spot.robot"
#: (directory name, service type) of what the stand-in serves.
SERVICES = (
    ("auth", "bosdyn.api.AuthService"),
    ("directory", "bosdyn.api.DirectoryService"),
    ("robot-id", "bosdyn.api.RobotIdService"),
    ("time-sync", "bosdyn.api.TimeSyncService"),
    ("lease", "bosdyn.api.LeaseService"),
    ("power", "bosdyn.api.PowerService"),
    ("robot-command", "bosdyn.api.RobotCommandService"),
    ("robot-state", "bosdyn.api.RobotStateService"),
    ("estop", "bosdyn.api.EstopService"),
)
_NO_TOKEN = ("auth", "robot-id")


def _ts(t_s: float) -> Any:
    from google.protobuf.timestamp_pb2 import Timestamp

    ts = Timestamp()
    ts.FromNanoseconds(round(t_s * 1e9))
    return ts


def _sec(ts: Any) -> float:
    return float(ts.seconds) + float(ts.nanos) * 1e-9


def _dur(d_s: float) -> Any:
    from google.protobuf.duration_pb2 import Duration

    d = Duration()
    d.FromNanoseconds(round(d_s * 1e9))
    return d


class _Base:
    """What every servicer shares: the robot, the hang gate, the token check, the header."""

    service = ""

    def __init__(self, robot: StandinRobot) -> None:
        self.robot = robot

    def _enter(self, request: Any, context: Any) -> float:
        import grpc

        if not self.robot.answering:
            # A robot that stops answering: hold the call until the client gives up, then drop
            # it, even when the robot answers again meanwhile. A call sent into the hang is
            # lost with it: run late, after its client had given up, a lease retain renewed a
            # lease its holder had let go (the resume then found the body lease held), and a
            # trajectory would move a robot its client had reported stopped.
            while not self.robot.answering and context.is_active():
                time.sleep(0.02)
            context.abort(grpc.StatusCode.UNAVAILABLE, "robot not answering")
        if self.service not in _NO_TOKEN:
            md = dict(context.invocation_metadata())
            token = str(md.get("authorization", "")).removeprefix("Bearer ").strip()
            if token not in self.robot.tokens:
                context.abort(grpc.StatusCode.UNAUTHENTICATED, "a valid user token is required")
        t_rx = self.robot.advance()
        self.robot.enforce_estop()
        return t_rx

    def _done(self, request: Any, response: Any, t_rx: float) -> Any:
        from bosdyn.api import header_pb2

        h = response.header
        h.request_header.CopyFrom(request.header)
        h.request_received_timestamp.CopyFrom(_ts(t_rx))
        h.response_timestamp.CopyFrom(_ts(self.robot.robot_time()))
        h.error.code = header_pb2.CommonError.CODE_OK
        return response

    def _invalid(self, request: Any, response: Any, t_rx: float, message: str) -> Any:
        from bosdyn.api import header_pb2

        self._done(request, response, t_rx)
        response.header.error.code = header_pb2.CommonError.CODE_INVALID_REQUEST
        response.header.error.message = message
        return response


class Auth(_Base, auth_service_pb2_grpc.AuthServiceServicer):
    service = "auth"

    def GetAuthToken(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = auth_pb2.GetAuthTokenResponse()
        ok = (request.token and request.token in self.robot.tokens) or (
            not request.token and self.robot.check_password(request.username, request.password)
        )
        if ok:
            token = secrets.token_hex(24)
            self.robot.tokens.add(token)
            resp.status, resp.token = auth_pb2.GetAuthTokenResponse.STATUS_OK, token
        else:
            resp.status = auth_pb2.GetAuthTokenResponse.STATUS_INVALID_LOGIN
        return self._done(request, resp, t)


def entry(name: str, type_: str) -> Any:
    return directory_pb2.ServiceEntry(
        name=name, type=type_, authority=AUTHORITY, user_token_required=name not in _NO_TOKEN
    )


class Directory(_Base, directory_service_pb2_grpc.DirectoryServiceServicer):
    service = "directory"

    def ListServiceEntries(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = directory_pb2.ListServiceEntriesResponse(
            service_entries=[entry(n, ty) for n, ty in SERVICES]
        )
        return self._done(request, resp, t)

    def GetServiceEntry(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = directory_pb2.GetServiceEntryResponse()
        for n, ty in SERVICES:
            if n == request.service_name:
                resp.service_entry.CopyFrom(entry(n, ty))
                resp.status = directory_pb2.GetServiceEntryResponse.STATUS_OK
                break
        else:
            resp.status = directory_pb2.GetServiceEntryResponse.STATUS_NONEXISTENT_SERVICE
        return self._done(request, resp, t)


class RobotId(_Base, robot_id_service_pb2_grpc.RobotIdServiceServicer):
    service = "robot-id"

    def GetRobotId(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        rid = robot_id_pb2.RobotId(
            serial_number=self.robot.serial,
            species="spot",
            version="V3",
            nickname="culvert-vision stand-in",
            computer_serial_number=self.robot.serial + "-cpu",
        )
        rid.software_release.version.major_version = 5
        rid.software_release.version.minor_version = 2
        return self._done(request, robot_id_pb2.RobotIdResponse(robot_id=rid), t)


class TimeSync(_Base, time_sync_service_pb2_grpc.TimeSyncServiceServicer):
    service = "time-sync"

    def __init__(self, robot: StandinRobot) -> None:
        super().__init__(robot)
        self.samples: dict[str, int] = {}

    def TimeSyncUpdate(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = time_sync_pb2.TimeSyncUpdateResponse()
        cid = request.clock_identifier
        if not cid or cid not in self.robot.clock_ids:
            cid = "clock-" + secrets.token_hex(4)
            self.robot.clock_ids.add(cid)
            self.samples[cid] = 0
        resp.clock_identifier = cid
        rt = request.previous_round_trip
        if rt.HasField("client_tx") and rt.HasField("client_rx"):
            self.samples[cid] += 1
            c_tx, s_rx, s_tx, c_rx = (
                _sec(rt.client_tx),
                _sec(rt.server_rx),
                _sec(rt.server_tx),
                _sec(rt.client_rx),
            )
            skew = ((s_rx - c_tx) + (s_tx - c_rx)) / 2.0
            rtt = max(0.0, (c_rx - c_tx) - (s_tx - s_rx))
            resp.state.best_estimate.clock_skew.CopyFrom(_dur(skew))
            resp.state.best_estimate.round_trip_time.CopyFrom(_dur(rtt))
            resp.previous_estimate.CopyFrom(resp.state.best_estimate)
        resp.state.status = (
            time_sync_pb2.TimeSyncState.STATUS_OK
            if self.samples[cid] >= 2
            else time_sync_pb2.TimeSyncState.STATUS_MORE_SAMPLES_NEEDED
        )
        resp.state.measurement_time.CopyFrom(_ts(t))
        return self._done(request, resp, t)


def owner_proto(robot: StandinRobot) -> Any:
    own = robot.lease_owner
    return lease_pb2.LeaseOwner(client_name=own[0], user_name=own[1]) if own else None


class Lease(_Base, lease_service_pb2_grpc.LeaseServiceServicer):
    service = "lease"

    def _grant(self, request: Any) -> Any:
        return self.robot.grant_lease(request.header.client_name, self.robot.username)

    def AcquireLease(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = lease_pb2.AcquireLeaseResponse()
        with self.robot.lock:
            if request.resource != "body":
                resp.status = lease_pb2.AcquireLeaseResponse.STATUS_INVALID_RESOURCE
            elif self.robot.lease_owner is not None and not self.robot.lease_is_stale():
                resp.status = lease_pb2.AcquireLeaseResponse.STATUS_RESOURCE_ALREADY_CLAIMED
                resp.lease_owner.CopyFrom(owner_proto(self.robot))
            else:
                resp.lease.CopyFrom(self._grant(request))
                resp.lease_owner.CopyFrom(owner_proto(self.robot))
                resp.status = lease_pb2.AcquireLeaseResponse.STATUS_OK
        return self._done(request, resp, t)

    def TakeLease(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = lease_pb2.TakeLeaseResponse()
        with self.robot.lock:
            if request.resource != "body":
                resp.status = lease_pb2.TakeLeaseResponse.STATUS_INVALID_RESOURCE
            else:
                resp.lease.CopyFrom(self._grant(request))
                resp.lease_owner.CopyFrom(owner_proto(self.robot))
                resp.status = lease_pb2.TakeLeaseResponse.STATUS_OK
        return self._done(request, resp, t)

    def ReturnLease(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = lease_pb2.ReturnLeaseResponse()
        with self.robot.lock:
            res = self.robot.check_lease(request.lease)
            if res.status == lease_pb2.LeaseUseResult.STATUS_OK:
                self.robot.lease_owner = None
                resp.status = lease_pb2.ReturnLeaseResponse.STATUS_OK
            else:
                resp.status = lease_pb2.ReturnLeaseResponse.STATUS_NOT_ACTIVE_LEASE
        return self._done(request, resp, t)

    def RetainLease(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = lease_pb2.RetainLeaseResponse()
        resp.lease_use_result.CopyFrom(self.robot.check_lease(request.lease))
        return self._done(request, resp, t)

    def ListLeases(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = lease_pb2.ListLeasesResponse()
        with self.robot.lock:
            r = resp.resources.add(resource="body")
            if self.robot.active_lease is not None:
                r.lease.CopyFrom(self.robot.active_lease.lease_proto)
            own = owner_proto(self.robot)
            if own is not None:
                r.lease_owner.CopyFrom(own)
        return self._done(request, resp, t)


class Power(_Base, power_service_pb2_grpc.PowerServiceServicer):
    service = "power"

    def PowerCommand(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        R = power_pb2.PowerCommandRequest
        resp = power_pb2.PowerCommandResponse()
        with self.robot.lock:
            lur = self.robot.check_lease(request.lease)
            resp.lease_use_result.CopyFrom(lur)
            kind = "power_on" if request.request == R.REQUEST_ON_MOTORS else "power_off"
            if lur.status != lease_pb2.LeaseUseResult.STATUS_OK:
                self.robot.record(kind, False, "lease")
                return self._done(request, resp, t)
            if request.request == R.REQUEST_ON_MOTORS:
                if self.robot.estop_level() != estop_pb2.ESTOP_LEVEL_NONE:
                    resp.status = power_pb2.STATUS_ESTOPPED
                elif self.robot.power_fault:
                    resp.status = power_pb2.STATUS_FAULTED
                else:
                    resp.power_command_id = self.robot.power_on()
                    resp.status = power_pb2.STATUS_IN_PROGRESS
            elif request.request == R.REQUEST_OFF_MOTORS:
                resp.power_command_id = self.robot.power_off()
                resp.status = power_pb2.STATUS_SUCCESS
            else:
                return self._invalid(request, resp, t, "the stand-in powers motors only")
            ok = resp.status in (power_pb2.STATUS_IN_PROGRESS, power_pb2.STATUS_SUCCESS)
            self.robot.record(kind, ok, power_pb2.PowerCommandStatus.Name(resp.status))
        return self._done(request, resp, t)

    def PowerCommandFeedback(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = power_pb2.PowerCommandFeedbackResponse()
        with self.robot.lock:
            want = self.robot.power_commands.get(request.power_command_id)
            m = self.robot.motors
            if want is None:
                return self._invalid(request, resp, t, "unknown power command id")
            if want == "off" or m == "on":
                resp.status = power_pb2.STATUS_SUCCESS
            elif m == "powering_on":
                resp.status = power_pb2.STATUS_IN_PROGRESS
            elif self.robot.power_fault:
                resp.status = power_pb2.STATUS_FAULTED
            else:
                resp.status = power_pb2.STATUS_ESTOPPED
        return self._done(request, resp, t)


RC = robot_command_pb2.RobotCommandResponse
FB = basic_command_pb2.RobotCommandFeedbackStatus
SE2FB = basic_command_pb2.SE2TrajectoryCommand.Feedback


class Command(_Base, robot_command_service_pb2_grpc.RobotCommandServiceServicer):
    service = "robot-command"

    def RobotCommand(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = robot_command_pb2.RobotCommandResponse()
        with self.robot.lock:
            kind, status, cid, end = self._command(request, resp, t)
            resp.status = status
            if cid is not None:
                resp.robot_command_id = cid
            self.robot.record(kind, status == RC.STATUS_OK, RC.Status.Name(status), end)
        return self._done(request, resp, t)

    def _command(self, request: Any, resp: Any, t: float) -> tuple[str, int, int | None, Any]:
        cmd = request.command
        kind = _command_kind(cmd)
        lur = self.robot.check_lease(request.lease)
        resp.lease_use_result.CopyFrom(lur)
        if lur.status != lease_pb2.LeaseUseResult.STATUS_OK:
            return kind, RC.STATUS_UNKNOWN, None, None
        if kind == "unsupported":
            resp.message = "the stand-in runs stop, safe power off, stand, sit and SE2 trajectories"
            return kind, RC.STATUS_UNSUPPORTED, None, None
        if self.robot.motors != "on":
            return kind, RC.STATUS_NOT_POWERED_ON, None, None
        if kind == "stop":
            return kind, RC.STATUS_OK, self.robot.stop(), None
        if kind == "safe_power_off":
            return kind, RC.STATUS_OK, self.robot.safe_power_off(), None
        if self.robot.behavior_fault and kind != "sit":
            return kind, RC.STATUS_BEHAVIOR_FAULT, None, None
        if kind == "stand":
            return kind, RC.STATUS_OK, self.robot.stand(), None
        if kind == "sit":
            return kind, RC.STATUS_OK, self.robot.sit(), None
        # an SE2 trajectory
        if request.clock_identifier not in self.robot.clock_ids:
            return kind, RC.STATUS_NO_TIMESYNC, None, None
        mob = cmd.synchronized_command.mobility_command
        traj = mob.se2_trajectory_request
        if traj.se2_frame_name != "odom":
            resp.message = f"frame {traj.se2_frame_name!r}: the stand-in has only 'odom'"
            return kind, RC.STATUS_UNKNOWN_FRAME, None, None
        if not traj.trajectory.points:
            return kind, RC.STATUS_INVALID_REQUEST, None, None
        end = _sec(traj.end_time) if traj.HasField("end_time") else math.inf
        if end < t:
            return kind, RC.STATUS_EXPIRED, None, end
        if end - t > self.robot.max_end_time_horizon_s:
            return kind, RC.STATUS_TOO_DISTANT, None, end
        p = traj.trajectory.points[-1].pose
        goal = SE2(p.position.x, p.position.y, p.angle)
        vel = None
        if mob.HasField("params"):
            params = spot_command_pb2.MobilityParams()
            mob.params.Unpack(params)
            if params.HasField("vel_limit"):
                mv = params.vel_limit.max_vel
                vel = (abs(mv.linear.x), abs(mv.linear.y), abs(mv.angular))
        return kind, RC.STATUS_OK, self.robot.start_trajectory(goal, end, vel), end

    def RobotCommandFeedback(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = robot_command_pb2.RobotCommandFeedbackResponse()
        with self.robot.lock:
            c = self.robot.commands.get(request.robot_command_id)
            if c is None:
                return self._invalid(request, resp, t, "unknown robot command id")
            latest = max(self.robot.commands)
            superseded = request.robot_command_id != latest
            fb = resp.feedback
            kind = c["kind"]
            if kind == "stop":
                fb.full_body_feedback.stop_feedback.SetInParent()
                fb.full_body_feedback.status = FB.STATUS_PROCESSING
            elif kind == "safe_power_off":
                spo = fb.full_body_feedback.safe_power_off_feedback
                spo.status = basic_command_pb2.SafePowerOffCommand.Feedback.STATUS_POWERED_OFF
                fb.full_body_feedback.status = FB.STATUS_PROCESSING
            else:
                m = fb.synchronized_feedback.mobility_command_feedback
                m.status = FB.STATUS_COMMAND_OVERRIDDEN if superseded else FB.STATUS_PROCESSING
                if kind == "stand":
                    S = basic_command_pb2.StandCommand.Feedback
                    m.stand_feedback.status = (
                        S.STATUS_IS_STANDING if self.robot.standing else S.STATUS_IN_PROGRESS
                    )
                elif kind == "sit":
                    m.sit_feedback.status = basic_command_pb2.SitCommand.Feedback.STATUS_IS_SITTING
                else:
                    self._trajectory_feedback(c["trajectory"], m)
        return self._done(request, resp, t)

    def _trajectory_feedback(self, tr: Any, m: Any) -> None:
        f = m.se2_trajectory_feedback
        if tr.status == "going":
            f.status = SE2FB.STATUS_GOING_TO_GOAL
            f.body_movement_status = SE2FB.BODY_STATUS_MOVING
            f.final_goal_status = SE2FB.FINAL_GOAL_STATUS_IN_PROGRESS
        else:
            f.status = SE2FB.STATUS_STOPPED
            f.body_movement_status = SE2FB.BODY_STATUS_SETTLED
            f.final_goal_status = {
                "at_goal": SE2FB.FINAL_GOAL_STATUS_ACHIEVABLE,
                "blocked": SE2FB.FINAL_GOAL_STATUS_BLOCKED,
            }.get(tr.status, SE2FB.FINAL_GOAL_STATUS_UNKNOWN)
            if tr.status == "timed_out":
                m.status = FB.STATUS_COMMAND_TIMED_OUT
            elif tr.status in ("overridden", "stopped"):
                m.status = FB.STATUS_COMMAND_OVERRIDDEN

    def ClearBehaviorFault(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = robot_command_pb2.ClearBehaviorFaultResponse()
        resp.lease_use_result.CopyFrom(self.robot.check_lease(request.lease))
        self.robot.clear_behavior_fault()
        resp.status = robot_command_pb2.ClearBehaviorFaultResponse.STATUS_CLEARED
        return self._done(request, resp, t)


class State(_Base, robot_state_service_pb2_grpc.RobotStateServiceServicer):
    service = "robot-state"

    def GetRobotState(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = robot_state_pb2.RobotStateResponse()
        with self.robot.lock:
            _fill_state(self.robot, resp.robot_state, t)
        return self._done(request, resp, t)


def _fill_state(r: StandinRobot, s: Any, t: float) -> None:
    P = robot_state_pb2.PowerState
    s.power_state.timestamp.CopyFrom(_ts(t))
    s.power_state.motor_power_state = {
        "off": P.STATE_OFF,
        "powering_on": P.STATE_POWERING_ON,
        "on": P.STATE_ON,
        "error": P.STATE_ERROR,
    }[r.motors]
    if r.power_fault:
        s.power_state.motor_power_error_message = "motor power fault"
    s.power_state.shore_power_state = P.STATE_OFF_SHORE_POWER
    s.power_state.locomotion_charge_percentage.value = r.battery_percent
    b = s.battery_states.add(identifier="battery")
    b.timestamp.CopyFrom(_ts(t))
    b.charge_percentage.value = r.battery_percent
    b.estimated_runtime.CopyFrom(_dur(r.battery_percent / max(r.drain_percent_per_s, 1e-6)))
    b.status = robot_state_pb2.BatteryState.STATUS_DISCHARGING
    E = robot_state_pb2.EStopState
    for name, typ, on in (
        ("hardware_estop", E.TYPE_HARDWARE, r.hardware_estop),
        (
            "software_estop",
            E.TYPE_SOFTWARE,
            r.software_estop_level() != estop_pb2.ESTOP_LEVEL_NONE,
        ),
    ):
        e = s.estop_states.add(name=name, type=typ)
        e.timestamp.CopyFrom(_ts(t))
        e.state = E.STATE_ESTOPPED if on else E.STATE_NOT_ESTOPPED
    if r.power_fault:
        f = s.system_fault_state.faults.add(
            name="motor_power", error_message="motor power fault", code=101
        )
        f.severity = robot_state_pb2.SystemFault.SEVERITY_CRITICAL
        f.onset_timestamp.CopyFrom(_ts(t))
    if r.behavior_fault:
        bf = s.behavior_fault_state.faults.add(behavior_fault_id=1)
        bf.cause = robot_state_pb2.BehaviorFault.CAUSE_FALL
        bf.status = robot_state_pb2.BehaviorFault.STATUS_CLEARABLE
    k = s.kinematic_state
    k.acquisition_timestamp.CopyFrom(_ts(t))
    edges = k.transforms_snapshot.child_to_parent_edge_map
    edges["body"].parent_frame_name = ""
    body_T_odom = r.pose.inverse()
    for child, T in (
        ("odom", body_T_odom),
        ("vision", body_T_odom),
        ("flat_body", SE2(0, 0, 0)),
    ):
        e2 = edges[child]
        e2.parent_frame_name = "body"
        e2.parent_tform_child.CopyFrom(_se3(T))
    v = r.velocity  # body-frame velocity, expressed in odom for the state
    c, sn = math.cos(r.pose.yaw), math.sin(r.pose.yaw)
    k.velocity_of_body_in_odom.linear.x = c * v.x - sn * v.y
    k.velocity_of_body_in_odom.linear.y = sn * v.x + c * v.y
    k.velocity_of_body_in_odom.angular.z = v.yaw


def _se3(T: SE2) -> Any:
    return geometry_pb2.SE3Pose(
        position=geometry_pb2.Vec3(x=T.x, y=T.y, z=0.0),
        rotation=geometry_pb2.Quaternion(
            w=math.cos(T.yaw / 2), x=0.0, y=0.0, z=math.sin(T.yaw / 2)
        ),
    )


class Estop(_Base, estop_service_pb2_grpc.EstopServiceServicer):
    service = "estop"

    def _config(self) -> Any:
        cfg = estop_pb2.EstopConfig(unique_id=self.robot.estop_config_id)
        for ep in self.robot.estop_endpoints.values():
            cfg.endpoints.add().CopyFrom(_ep_proto(ep))
        return cfg

    def GetEstopConfig(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        with self.robot.lock:
            resp = estop_pb2.GetEstopConfigResponse(active_config=self._config())
            resp.request.CopyFrom(request)
        return self._done(request, resp, t)

    def SetEstopConfig(self, request: Any, context: Any) -> Any:
        from culvert_vision.robots.spot_sdk.standin.model import EstopEndpointState

        t = self._enter(request, context)
        S = estop_pb2.SetEstopConfigResponse
        resp = estop_pb2.SetEstopConfigResponse()
        resp.request.CopyFrom(request)
        with self.robot.lock:
            if request.target_config_id != self.robot.estop_config_id:
                resp.status = S.STATUS_INVALID_ID
            elif self.robot.motors == "on":
                resp.status = S.STATUS_MOTORS_ON
            else:
                self.robot.estop_config_id = "config-" + secrets.token_hex(3)
                self.robot.estop_endpoints = {}
                for p in request.config.endpoints:
                    uid = "ep-" + secrets.token_hex(3)
                    self.robot.estop_endpoints[uid] = EstopEndpointState(
                        uid, p.name, p.role, _sec(p.timeout), int(estop_pb2.ESTOP_LEVEL_CUT)
                    )
                resp.status = S.STATUS_SUCCESS
            resp.active_config.CopyFrom(self._config())
        return self._done(request, resp, t)

    def RegisterEstopEndpoint(self, request: Any, context: Any) -> Any:
        from culvert_vision.robots.spot_sdk.standin.model import EstopEndpointState

        t = self._enter(request, context)
        S = estop_pb2.RegisterEstopEndpointResponse
        resp = estop_pb2.RegisterEstopEndpointResponse()
        resp.request.CopyFrom(request)
        with self.robot.lock:
            eps = self.robot.estop_endpoints
            target = next(
                (
                    e
                    for e in eps.values()
                    if e.unique_id == request.target_endpoint.unique_id
                    or (
                        not request.target_endpoint.unique_id
                        and e.role == request.target_endpoint.role
                    )
                ),
                None,
            )
            if request.target_config_id != self.robot.estop_config_id:
                resp.status = S.STATUS_CONFIG_MISMATCH
            elif target is None:
                resp.status = S.STATUS_ENDPOINT_MISMATCH
            else:
                new = request.new_endpoint
                uid = "ep-" + secrets.token_hex(3)
                del eps[target.unique_id]
                eps[uid] = EstopEndpointState(
                    uid, new.name, new.role, _sec(new.timeout), int(estop_pb2.ESTOP_LEVEL_CUT)
                )
                resp.new_endpoint.CopyFrom(_ep_proto(eps[uid]))
                resp.status = S.STATUS_SUCCESS
        return self._done(request, resp, t)

    def DeregisterEstopEndpoint(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        S = estop_pb2.DeregisterEstopEndpointResponse
        resp = estop_pb2.DeregisterEstopEndpointResponse()
        resp.request.CopyFrom(request)
        with self.robot.lock:
            uid = request.target_endpoint.unique_id
            if request.target_config_id != self.robot.estop_config_id:
                resp.status = S.STATUS_CONFIG_MISMATCH
            elif uid not in self.robot.estop_endpoints:
                resp.status = S.STATUS_ENDPOINT_MISMATCH
            elif self.robot.motors == "on":
                resp.status = S.STATUS_MOTORS_ON
            else:
                del self.robot.estop_endpoints[uid]
                resp.status = S.STATUS_SUCCESS
        return self._done(request, resp, t)

    def EstopCheckIn(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        S = estop_pb2.EstopCheckInResponse
        resp = estop_pb2.EstopCheckInResponse()
        resp.request.CopyFrom(request)
        with self.robot.lock:
            ep = self.robot.estop_endpoints.get(request.endpoint.unique_id)
            if ep is None:
                resp.status = S.STATUS_ENDPOINT_UNKNOWN
            else:
                expected = ctypes.c_ulonglong(~ep.challenge).value
                if request.challenge == ep.challenge and request.response == expected:
                    ep.level = int(request.stop_level)
                    ep.last_checkin_robot_s = t
                    resp.status = S.STATUS_OK
                else:
                    resp.status = S.STATUS_INCORRECT_CHALLENGE_RESPONSE
                ep.challenge = secrets.randbits(63)
                resp.challenge = ep.challenge
        self.robot.enforce_estop()
        return self._done(request, resp, t)

    def GetEstopSystemStatus(self, request: Any, context: Any) -> Any:
        t = self._enter(request, context)
        resp = estop_pb2.GetEstopSystemStatusResponse()
        with self.robot.lock:
            for ep in self.robot.estop_endpoints.values():
                w = resp.status.endpoints.add()
                w.endpoint.CopyFrom(_ep_proto(ep))
                if ep.unique_id == "tablet":
                    w.stop_level = estop_pb2.ESTOP_LEVEL_NONE
                    w.time_since_valid_response.CopyFrom(_dur(0.1))
                else:
                    w.stop_level = ep.level
                    if ep.last_checkin_robot_s is not None:
                        w.time_since_valid_response.CopyFrom(_dur(t - ep.last_checkin_robot_s))
                    else:
                        w.time_since_valid_response.CopyFrom(_dur(1e6))
            resp.status.stop_level = self.robot.estop_level()
        return self._done(request, resp, t)


def _ep_proto(ep: Any) -> Any:
    return estop_pb2.EstopEndpoint(
        role=ep.role, name=ep.name, unique_id=ep.unique_id, timeout=_dur(ep.timeout_s)
    )


def _command_kind(cmd: Any) -> str:
    if cmd.HasField("full_body_command"):
        fb = cmd.full_body_command
        if fb.HasField("stop_request"):
            return "stop"
        if fb.HasField("safe_power_off_request"):
            return "safe_power_off"
        return "unsupported"
    if cmd.HasField("synchronized_command"):
        sc = cmd.synchronized_command
        if sc.HasField("arm_command") or sc.HasField("gripper_command"):
            return "unsupported"
        mob = sc.mobility_command
        for field_, kind in (
            ("stand_request", "stand"),
            ("sit_request", "sit"),
            ("se2_trajectory_request", "trajectory"),
        ):
            if mob.HasField(field_):
                return kind
    return "unsupported"


def servicers(robot: StandinRobot) -> list[tuple[Any, Any]]:
    """(servicer, add_to_server) for every service, sharing ``robot``."""

    return [
        (Auth(robot), auth_service_pb2_grpc.add_AuthServiceServicer_to_server),
        (Directory(robot), directory_service_pb2_grpc.add_DirectoryServiceServicer_to_server),
        (RobotId(robot), robot_id_service_pb2_grpc.add_RobotIdServiceServicer_to_server),
        (TimeSync(robot), time_sync_service_pb2_grpc.add_TimeSyncServiceServicer_to_server),
        (Lease(robot), lease_service_pb2_grpc.add_LeaseServiceServicer_to_server),
        (Power(robot), power_service_pb2_grpc.add_PowerServiceServicer_to_server),
        (Command(robot), robot_command_service_pb2_grpc.add_RobotCommandServiceServicer_to_server),
        (State(robot), robot_state_service_pb2_grpc.add_RobotStateServiceServicer_to_server),
        (Estop(robot), estop_service_pb2_grpc.add_EstopServiceServicer_to_server),
    ]
