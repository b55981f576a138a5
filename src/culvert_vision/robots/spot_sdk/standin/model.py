"""What the stand-in robot simulates, without gRPC: a body on the ground plane of its ``odom``
frame, motors, a battery, E-Stops, the body lease, command bookkeeping and injected faults.

Kinematics are deliberately simple: an SE2 trajectory goal is approached in a straight line,
each body axis at most at the command's velocity limit (default :data:`DEFAULT_VEL_LIMIT`); a
trajectory whose end time passes before the goal is reached stops the body where it is
(``STATUS_COMMAND_TIMED_OUT``), exactly the watchdog the backend relies on. A slip factor
below 1 makes the body (and so odometry) move slower than commanded: a stuck foot.

Time: the model integrates lazily up to "now" whenever it is read or commanded. Its robot
clock runs ``clock_offset_s`` ahead of the local clock, so a client that forgot time sync
sends end times that are already past (and sees ``STATUS_EXPIRED``).
"""

from __future__ import annotations

import itertools
import math
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from culvert_vision.robots.spot_sdk.frames import SE2, wrap_angle

#: (vx, vy, yaw rate) limits when a command carries none, m/s and rad/s.
DEFAULT_VEL_LIMIT = (1.0, 0.5, 1.0)
_SUBSTEP_S = 0.02
_GOAL_TOL_M = 1e-3
_GOAL_TOL_RAD = 1e-3
STAND_S = 0.3  # sitting to standing
POWER_ON_S = 0.2

MotorState = Literal["off", "powering_on", "on", "error"]


@dataclass(frozen=True)
class CommandRecord:
    """One command the robot received: robot time, kind ('stand', 'sit', 'stop',
    'trajectory', 'safe_power_off', 'power_on', 'power_off'), whether it was accepted, why not."""

    t_robot_s: float
    kind: str
    accepted: bool
    detail: str = ""
    end_time_robot_s: float | None = None


@dataclass
class Trajectory:
    command_id: int
    goal_odom: SE2
    end_time_robot_s: float
    vel_limit: tuple[float, float, float]
    status: Literal["going", "at_goal", "timed_out", "overridden", "stopped", "blocked"] = "going"


@dataclass
class EstopEndpointState:
    unique_id: str
    name: str
    role: str
    timeout_s: float
    level: int  # estop_pb2.EstopStopLevel
    last_checkin_robot_s: float | None = None
    challenge: int = field(default_factory=lambda: secrets.randbits(63))


class StandinRobot:
    """The simulated Spot. Thread-safe: the gRPC servicers call it from many threads."""

    def __init__(
        self,
        *,
        username: str,
        password: str,
        start_pose_odom: SE2 = SE2(12.5, -3.0, 0.35),
        battery_percent: float = 95.0,
        drain_percent_per_s: float = 0.02,
        clock_offset_s: float = 1234.5,
        external_estop: bool = False,
        max_end_time_horizon_s: float = 30.0,
        lease_stale_s: float = 3.0,
        local_clock: Callable[[], float] = time.time,
    ) -> None:
        from bosdyn.api import estop_pb2

        self._estop_pb2 = estop_pb2
        self.lock = threading.RLock()
        self.username = username
        self._password = password  # the stand-in's own; compared, never logged
        self._local_clock = local_clock
        self.clock_offset_s = float(clock_offset_s)
        self.max_end_time_horizon_s = float(max_end_time_horizon_s)
        self.serial = "standin-" + secrets.token_hex(3)
        self.tokens: set[str] = set()
        self.clock_ids: set[str] = set()
        # body
        self.pose = start_pose_odom
        self.velocity = SE2(0.0, 0.0, 0.0)
        self.motors: MotorState = "off"
        self._motors_on_at: float | None = None
        self.standing = False
        self._stand_done_at: float | None = None
        self.trajectory: Trajectory | None = None
        self.battery_percent = float(battery_percent)
        self.drain_percent_per_s = float(drain_percent_per_s)
        # faults
        self.hardware_estop = False
        self.power_fault = False
        self.behavior_fault = False
        self.slip_factor = 1.0
        self.blocked = False
        self.answering = True
        # lease (resource 'body'); a new epoch each start, like a booted robot
        self.lease_epoch = "epoch-" + secrets.token_hex(4)
        self._lease_seq = 0
        self.active_lease: Any = None  # bosdyn.client.lease.Lease: the newest seen
        self.lease_owner: tuple[str, str] | None = None  # (client_name, user_name)
        #: a lease nobody retained (or used) this long may be acquired by another client
        self.lease_stale_s = float(lease_stale_s)
        self._lease_used_at = 0.0
        # E-Stop
        self.estop_config_id = "config-" + secrets.token_hex(3)
        self.estop_endpoints: dict[str, EstopEndpointState] = {}
        if external_estop:
            # an operator's E-Stop (tablet, remote) that is always checked in
            self.estop_endpoints["tablet"] = EstopEndpointState(
                "tablet", "operator tablet", "PDB_rooted", 10.0, estop_pb2.ESTOP_LEVEL_NONE
            )
        self._external_estop = external_estop
        # commands
        self._ids = itertools.count(1)
        self.commands: dict[int, dict[str, Any]] = {}
        self.power_commands: dict[int, str] = {}
        self.log: list[CommandRecord] = []
        self._t_last = self.robot_time()

    # -- time ------------------------------------------------------------------------------------
    def robot_time(self) -> float:
        return self._local_clock() + self.clock_offset_s

    def check_password(self, username: str, password: str) -> bool:
        return secrets.compare_digest(username, self.username) and secrets.compare_digest(
            password, self._password
        )

    def new_id(self) -> int:
        return next(self._ids)

    # -- simulation ------------------------------------------------------------------------------
    def advance(self) -> float:
        """Integrate up to now; returns the robot time."""
        with self.lock:
            now = self.robot_time()
            t = self._t_last
            while t < now:
                dt = min(_SUBSTEP_S, now - t)
                self._substep(t + dt, dt)
                t += dt
            self._t_last = now
            if self.estop_level() != int(self._estop_pb2.ESTOP_LEVEL_NONE) and self.motors in (
                "on",
                "powering_on",
            ):
                self._cut()  # an E-Stop acts by itself, whether or not anyone is calling
            return now

    def _substep(self, t: float, dt: float) -> None:
        if (
            self._motors_on_at is not None
            and t >= self._motors_on_at
            and self.motors == "powering_on"
        ):
            self.motors = "on"
            self._motors_on_at = None
        if self._stand_done_at is not None and t >= self._stand_done_at:
            self.standing = True
            self._stand_done_at = None
        walking = False
        tr = self.trajectory
        if tr is not None and tr.status == "going":
            if t > tr.end_time_robot_s:
                tr.status = "timed_out"  # the watchdog: an end time not renewed stops the body
            elif self.motors == "on" and self.standing:
                walking = self._walk(tr, dt)
        if not walking:
            self.velocity = SE2(0.0, 0.0, 0.0)
        drain = self.drain_percent_per_s * (2.0 if walking else 1.0 if self.motors == "on" else 0.2)
        self.battery_percent = max(0.0, self.battery_percent - drain * dt)

    def _walk(self, tr: Trajectory, dt: float) -> bool:
        err_body = self.pose.inverse() * tr.goal_odom  # the goal in body coordinates
        ex, ey, eyaw = err_body.x, err_body.y, wrap_angle(tr.goal_odom.yaw - self.pose.yaw)
        if math.hypot(ex, ey) < _GOAL_TOL_M and abs(eyaw) < _GOAL_TOL_RAD:
            tr.status = "at_goal"
            return False
        if self.blocked:  # an obstacle ahead: the robot stops and says its goal is blocked
            tr.status = "blocked"
            return False
        vx, vy, w = tr.vel_limit
        k = self.slip_factor
        step = SE2(
            _clip(ex, vx * dt) * k,
            _clip(ey, vy * dt) * k,
            _clip(eyaw, w * dt) * k,
        )
        self.pose = self.pose * step
        self.velocity = SE2(step.x / dt, step.y / dt, step.yaw / dt)
        return True

    def cut_motors(self, reason: str) -> None:
        with self.lock:
            self.advance()
            self._cut()

    def _cut(self) -> None:
        with self.lock:
            self.motors = "error" if self.power_fault else "off"
            self._motors_on_at = None
            self.standing = False
            self._stand_done_at = None
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "stopped"
            self.velocity = SE2(0.0, 0.0, 0.0)

    # -- E-Stop ----------------------------------------------------------------------------------
    def estop_level(self) -> int:
        """The strictest stop level asserted: the hardware E-Stop, any endpoint's level, and
        CUT for an endpoint that has not checked in within its timeout."""
        if self.hardware_estop:
            return int(self._estop_pb2.ESTOP_LEVEL_CUT)
        return self.software_estop_level()

    def software_estop_level(self) -> int:
        """The stop level the E-Stop endpoints assert (hardware E-Stop aside)."""
        pb = self._estop_pb2
        now = self.robot_time()
        level = int(pb.ESTOP_LEVEL_NONE)
        for ep in self.estop_endpoints.values():
            if ep.unique_id == "tablet" and self._external_estop:
                continue
            lvl = ep.level
            if ep.last_checkin_robot_s is None or now - ep.last_checkin_robot_s > ep.timeout_s:
                lvl = int(pb.ESTOP_LEVEL_CUT)
            if lvl != int(pb.ESTOP_LEVEL_NONE):
                level = lvl if level == int(pb.ESTOP_LEVEL_NONE) else min(level, lvl)
        return level

    def enforce_estop(self) -> None:
        self.advance()  # cuts the motors under an E-Stop

    # -- fault injection (tests, rehearsals) ------------------------------------------------------
    def engage_estop(self) -> None:
        """Press the (hardware) E-Stop: motors are cut at once."""
        with self.lock:
            self.hardware_estop = True
            self.cut_motors("hardware E-Stop")

    def release_estop(self) -> None:
        with self.lock:
            self.hardware_estop = False

    def revoke_lease(self, client_name: str = "tablet", user_name: str = "operator") -> None:
        """Another client takes the body lease (the tablet's "take control")."""
        from bosdyn.client.lease import Lease

        with self.lock:
            self._lease_seq += 1
            self.active_lease = Lease(self._lease_proto(self._lease_seq, client_name))
            self.lease_owner = (client_name, user_name)
            self._lease_used_at = math.inf  # the tablet holds it until it hands it back

    def release_lease_holder(self) -> None:
        """The other client returns the lease (the operator hands control back)."""
        with self.lock:
            self.lease_owner = None

    def inject_power_fault(self) -> None:
        with self.lock:
            self.power_fault = True
            self.cut_motors("power fault")

    def clear_power_fault(self) -> None:
        with self.lock:
            self.power_fault = False
            if self.motors == "error":
                self.motors = "off"

    def inject_behavior_fault(self) -> None:
        """The robot fell or tripped: it stops and needs a fault clear and a stand."""
        with self.lock:
            self.advance()
            self.behavior_fault = True
            self.standing = False
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "stopped"

    def clear_behavior_fault(self) -> None:
        with self.lock:
            self.behavior_fault = False

    def stop_answering(self) -> None:
        """Every RPC hangs from now on (a dead radio link, a wedged robot computer) until its
        client gives up; none of them is ever carried out, even after :meth:`resume_answering`."""
        with self.lock:
            self.answering = False

    def resume_answering(self) -> None:
        with self.lock:
            self.answering = True

    def set_blocked(self, blocked: bool = True) -> None:
        """An obstacle in the way (debris on the invert): trajectories stop, goal blocked."""
        with self.lock:
            self.advance()
            self.blocked = bool(blocked)

    def set_battery(self, percent: float) -> None:
        with self.lock:
            self.battery_percent = float(percent)

    def set_slip(self, factor: float) -> None:
        """1: the body goes where commanded; 0.2: a stuck foot, odometry lags the command."""
        if not 0.0 <= factor <= 1.0:
            raise ValueError(f"slip factor must be in [0, 1], got {factor}")
        with self.lock:
            self.slip_factor = float(factor)

    # -- lease -----------------------------------------------------------------------------------
    def _lease_proto(self, seq: int, client_name: str) -> Any:
        from bosdyn.api import lease_pb2

        return lease_pb2.Lease(
            resource="body", epoch=self.lease_epoch, sequence=[seq], client_names=[client_name]
        )

    def lease_is_stale(self) -> bool:
        """The holder stopped retaining the lease (its process died, its link dropped)."""
        with self.lock:
            return self.robot_time() - self._lease_used_at > self.lease_stale_s

    def grant_lease(self, client_name: str, user_name: str) -> Any:
        from bosdyn.client.lease import Lease

        with self.lock:
            self._lease_used_at = self.robot_time()
            self._lease_seq += 1
            proto = self._lease_proto(self._lease_seq, client_name)
            self.active_lease = Lease(proto)
            self.lease_owner = (client_name, user_name)
            return proto

    def check_lease(self, lease_proto: Any) -> Any:
        """A LeaseUseResult for a request's lease (newer-or-equal to the newest seen is OK)."""
        from bosdyn.api import lease_pb2
        from bosdyn.client.lease import test_active_lease

        with self.lock:
            if self.active_lease is None:  # nobody ever held it: no lease is valid yet
                result = lease_pb2.LeaseUseResult(status=lease_pb2.LeaseUseResult.STATUS_UNMANAGED)
                result.attempted_lease.CopyFrom(lease_proto)
                return result
            # a client's (sub)lease of the newest root lease is OK, an older one is not
            result, _ = test_active_lease(lease_proto, self.active_lease)
            if result.status == lease_pb2.LeaseUseResult.STATUS_OK:
                self._lease_used_at = self.robot_time()
            if self.lease_owner is not None:
                result.owner.client_name, result.owner.user_name = self.lease_owner
            return result

    # -- commands --------------------------------------------------------------------------------
    def record(self, kind: str, accepted: bool, detail: str = "", end: float | None = None) -> None:
        with self.lock:
            self.log.append(CommandRecord(self.robot_time(), kind, accepted, detail, end))

    def last_command(self, accepted_only: bool = False) -> CommandRecord | None:
        with self.lock:
            for rec in reversed(self.log):
                if rec.accepted or not accepted_only:
                    return rec
            return None

    def is_moving(self) -> bool:
        with self.lock:
            self.advance()
            tr = self.trajectory
            return tr is not None and tr.status == "going" and self.motors == "on" and self.standing

    def start_trajectory(
        self, goal: SE2, end_time_robot_s: float, vel_limit: tuple[float, float, float] | None
    ) -> int:
        with self.lock:
            self.advance()
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "overridden"
            cid = self.new_id()
            self.trajectory = Trajectory(
                cid, goal, end_time_robot_s, vel_limit or DEFAULT_VEL_LIMIT
            )
            self.commands[cid] = {"kind": "trajectory", "trajectory": self.trajectory}
            return cid

    def stop(self) -> int:
        with self.lock:
            self.advance()
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "stopped"
            cid = self.new_id()
            self.commands[cid] = {"kind": "stop"}
            return cid

    def stand(self) -> int:
        with self.lock:
            self.advance()
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "overridden"
            if not self.standing and self._stand_done_at is None:
                self._stand_done_at = self.robot_time() + STAND_S
            cid = self.new_id()
            self.commands[cid] = {"kind": "stand"}
            return cid

    def sit(self) -> int:
        with self.lock:
            self.advance()
            if self.trajectory is not None and self.trajectory.status == "going":
                self.trajectory.status = "overridden"
            self.standing = False
            self._stand_done_at = None
            cid = self.new_id()
            self.commands[cid] = {"kind": "sit"}
            return cid

    def safe_power_off(self) -> int:
        with self.lock:
            self.sit()
            self.motors = "off"
            cid = self.new_id()
            self.commands[cid] = {"kind": "safe_power_off"}
            return cid

    def power_on(self) -> int:
        with self.lock:
            self.advance()
            cid = self.new_id()
            if self.motors != "on":
                self.motors = "powering_on"
                self._motors_on_at = self.robot_time() + POWER_ON_S
            self.power_commands[cid] = "on"
            return cid

    def power_off(self) -> int:
        with self.lock:
            self.cut_motors("power off")
            if self.motors == "error" and not self.power_fault:
                self.motors = "off"
            cid = self.new_id()
            self.power_commands[cid] = "off"
            return cid


def _clip(v: float, lim: float) -> float:
    lim = abs(lim)
    return max(-lim, min(lim, v))
