"""The ``spot-sdk`` base: a Spot walked along the culvert through Boston Dynamics' Python SDK
(``bosdyn-client`` 5.x), with no ROS on either side.

Life cycle (:class:`~culvert_vision.mission.hardware.AxialBase`):

* :meth:`SpotSdkBase.connect`: authenticate (``BOSDYN_CLIENT_USERNAME`` /
  ``BOSDYN_CLIENT_PASSWORD``, held only for the call), trust the robot's certificate (the CA
  file and port of the profile, as for a robot behind a payload port), time sync, the body lease
  with a keep-alive (acquire, or take with ``take_lease``), an E-Stop endpoint of our own when
  none is active (or refuse, as the profile says), and the culvert frame anchored in ``odom``.
  Nothing moves yet: pre-flight runs on :meth:`status` before the first move.
* :meth:`move_to`: powers on and stands if needed, then walks in bounded steps
  (:func:`~culvert_vision.robots.safety.bound_axial_move`), each a synchro SE2 trajectory in
  ``odom`` to the culvert axis at the step's target (lateral offset and heading corrected), at
  the profile's velocity limits. **Watchdog**: every trajectory ends ``command_horizon_s`` after
  it is sent and is resent every ``renew_every_s`` by this very loop, so a mission process that
  dies or hangs leaves a robot that stops by itself within the horizon. Every poll reads the
  robot state: E-Stop, power fault, robot fault, lost lease, slip
  (:func:`~culvert_vision.robots.safety.check_progress`) or a robot that stops answering stop
  the robot and raise :class:`~culvert_vision.mission.hardware.HardwareFault` naming it.
* :meth:`stop`: a stop command (and a sit, with ``safe_state: sit``).
* :meth:`disconnect`: safe power off (or cut at once after a power fault), lease returned,
  E-Stop endpoint released, time sync stopped.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

from culvert_vision.core.ports import CheckResult
from culvert_vision.errors import UserError
from culvert_vision.mission.hardware import HardwareFault, MoveResult
from culvert_vision.robots.safety import (
    AxialMoveBound,
    bound_axial_move,
    check_axis_hold,
    check_progress,
    move_timeout_s,
)
from culvert_vision.robots.spot_sdk.checks import SpotStatus
from culvert_vision.robots.spot_sdk.config import SpotCredentials, SpotSdkConfig, SpotSetupError
from culvert_vision.robots.spot_sdk.frames import (
    SE2,
    anchor_from_body,
    axis_goal_in_odom,
    body_in_culvert,
)

_LOG = logging.getLogger(__name__)
#: bosdyn-client logs every request at DEBUG, the login's password included: its loggers for
#: our robot hang under this name, held at INFO whatever the application's level.
SDK_LOGGER = "culvert_vision.robots.spot_sdk.bosdyn"
DEVICE = "base"
ANCHOR_SCHEMA = "culvert-vision/spot-anchor/1"
#: the anchor's name in a run folder
ANCHOR_FILE = "spot-sdk-anchor.json"


class SpotConnectError(HardwareFault, UserError):
    """The robot cannot be used as configured, found while connecting and before anything
    moved (unreachable, the lease held elsewhere, no E-Stop endpoint): a user error (one line,
    exit code 2), and a HardwareFault to code that handles device faults."""


def _require_sdk() -> None:
    from culvert_vision.errors import require_extra

    require_extra("spot", "the spot-sdk base (bosdyn-client 5.x)", "bosdyn.client")


class SpotSdkBase:
    """A Spot as the mission's :class:`~culvert_vision.mission.hardware.AxialBase`.

    ``culvert_length_m`` bounds every target (the profile's ``culvert_length_m`` wins);
    ``anchor_path``, when given, keeps the culvert frame's pose in ``odom`` across processes
    (written at the first connect, read by a resumed mission's), so ``pose_x`` means the same
    place after ``--resume``. ``environ`` is where credentials are read (default ``os.environ``).
    """

    name = DEVICE

    def __init__(
        self,
        config: SpotSdkConfig,
        *,
        culvert_length_m: float | None = None,
        anchor_path: Path | None = None,
        environ: Mapping[str, str] | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        length = (
            config.culvert_length_m if config.culvert_length_m is not None else culvert_length_m
        )
        if length is None or not math.isfinite(length) or length <= 0:
            raise SpotSetupError(
                "the spot-sdk base needs the culvert's length to bound its moves: set "
                "base.culvert_length_m in the robot profile (a mission passes its own)"
            )
        self.culvert_length_m = float(length)
        self.anchor_path = None if anchor_path is None else Path(anchor_path)
        self._environ = os.environ if environ is None else environ
        self._sleep = sleep
        self._sdk: Any = None
        self._robot: Any = None
        self._clients: dict[str, Any] = {}
        self._lease_keepalive: Any = None
        self._estop_keepalive: Any = None
        self._estop_endpoint: Any = None
        self._lease_failure: BaseException | None = None
        self._lease: Any = None  # the body lease we hold (bosdyn.client.lease.Lease)
        self._lock = threading.Lock()
        self._connected = False
        self._unreachable = False
        self._authenticated = False
        self._powered_by_us = False
        self._commanded = False  # a motion command (stand, trajectory) was sent
        self._standing = False
        self._power_fault = False
        self._serial: str | None = None
        self.T_odom_S: SE2 | None = None
        #: the bounds of the last move's steps (what was actually commanded), for journals
        self.last_bounds: list[AxialMoveBound] = []

    # -- life cycle ------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Link, lease, E-Stop and the culvert frame; the robot does not move."""
        if self._connected:
            return
        try:
            self.open_link()
            try:
                self._acquire_lease()
                self._setup_estop()
                self._anchor()
            except BaseException:
                self._teardown()
                raise
        except SpotConnectError:
            raise
        except HardwareFault as exc:
            raise SpotConnectError(DEVICE, str(exc).removeprefix(f"{DEVICE}: ")) from None
        self._connected = True

    def open_link(self) -> None:
        """Authenticate and time-sync (what ``spot check`` needs, without taking anything)."""
        _require_sdk()
        import bosdyn.client
        from bosdyn.client.auth import InvalidLoginError
        from bosdyn.client.exceptions import Error as SdkError

        cfg = self.config
        creds = SpotCredentials.from_env(self._environ)
        glob = None if cfg.ca_file is None else str(cfg.ca_file)
        self._sdk = bosdyn.client.create_standard_sdk(cfg.client_name, cert_resource_glob=glob)
        sdk_logger = logging.getLogger(SDK_LOGGER)
        sdk_logger.setLevel(max(logging.INFO, sdk_logger.level))
        self._sdk.logger = sdk_logger  # the robot's and its clients' loggers are its children
        robot = self._sdk.create_robot(cfg.host, name=cfg.host)
        if cfg.port is not None:
            robot.update_secure_channel_port(cfg.port)
        self._robot = robot
        try:
            robot.authenticate(creds.username, creds.password, timeout=cfg.rpc_timeout_s)
        except InvalidLoginError:
            self._teardown()
            raise SpotSetupError(
                f"the robot at {cfg.address} refused the login: check {_cred_names()}"
            ) from None
        except SdkError as exc:
            self._teardown()
            # the exception's own text is left out: it comes from the login request
            raise HardwareFault(
                DEVICE,
                f"cannot authenticate to {cfg.address} ({type(exc).__name__}): check the host, "
                "port and CA file (--ca) and that the robot is on",
            ) from None
        finally:
            del creds
        self._authenticated = True
        with self._sdk_errors("synchronising time"):
            robot.start_time_sync()
            try:
                robot.time_sync.wait_for_sync(timeout_sec=cfg.time_sync_timeout_s)
            except Exception as exc:
                raise HardwareFault(
                    DEVICE, f"no time sync with {cfg.address} within {cfg.time_sync_timeout_s} s"
                ) from exc
            from bosdyn.client.estop import EstopClient
            from bosdyn.client.lease import LeaseClient
            from bosdyn.client.power import PowerClient
            from bosdyn.client.robot_command import RobotCommandClient
            from bosdyn.client.robot_state import RobotStateClient

            for c in (LeaseClient, PowerClient, RobotCommandClient, RobotStateClient, EstopClient):
                self._clients[c.default_service_name] = robot.ensure_client(c.default_service_name)
            with contextlib.suppress(Exception):
                self._serial = str(robot.get_id().serial_number)

    def disconnect(self) -> None:
        """Stop, power off (safe; cut at once after a power fault), return the lease, release
        the E-Stop endpoint. Best effort on a robot that has stopped answering."""
        if self._robot is None:
            self._connected = False
            return
        with contextlib.suppress(HardwareFault):
            if self._standing and not self._unreachable and self._lease_usable():
                self._send_stop()
        if self.config.power_off_at_end:
            self._power_off()
        self._teardown()
        self._connected = False

    def _teardown(self) -> None:
        """Release everything; bounded in time even when the robot has stopped answering (the
        SDK's keep-alive threads are joined, and some of its calls have no timeout of ours)."""
        steps = threading.Thread(target=self._teardown_steps, name="spot-teardown", daemon=True)
        steps.start()
        steps.join(timeout=4.0 * self.config.rpc_timeout_s + 3.0)
        if steps.is_alive():
            _LOG.warning("the robot link did not close in time; leaving it to the process exit")
        self._robot = None
        self._sdk = None
        self._clients = {}
        self._standing = False
        self._authenticated = False

    def _teardown_steps(self) -> None:
        t = self.config.rpc_timeout_s
        reachable = not self._unreachable  # else each call below would wait out its timeout
        if self._lease_keepalive is not None:
            with contextlib.suppress(Exception):
                self._lease_keepalive.shutdown()
            if reachable:
                with contextlib.suppress(Exception):
                    self._clients["lease"].return_lease(
                        self._robot.lease_wallet.get_lease(), timeout=t
                    )
            self._lease_keepalive = None
        if self._estop_keepalive is not None:
            with contextlib.suppress(Exception):
                self._estop_keepalive.shutdown()
            self._estop_keepalive = None
        ep = self._estop_endpoint
        if ep is not None and reachable:
            # EstopEndpoint.deregister drops its timeout: call the client with ours
            with contextlib.suppress(Exception):
                ep.client.deregister(ep._config_id, ep, timeout=t)
            self._estop_endpoint = None
        robot, sdk = self._robot, self._sdk
        if robot is not None:
            with contextlib.suppress(Exception):
                robot.time_sync.stop()
            with contextlib.suppress(Exception):
                robot.shutdown()
        if sdk is not None:
            with contextlib.suppress(Exception):
                sdk.clear_robots()

    # -- set-up steps ----------------------------------------------------------------------------
    def _acquire_lease(self) -> None:
        from bosdyn.client.lease import LeaseKeepAlive, ResourceAlreadyClaimedError

        lease_client = self._clients["lease"]
        with self._sdk_errors("acquiring the body lease"):
            if self.config.take_lease:
                lease_client.take(timeout=self.config.rpc_timeout_s)
            rpc_timeout = self.config.rpc_timeout_s

            class _KeepAlive(LeaseKeepAlive):
                def _check_in(self) -> Any:
                    # the SDK's check-in has the 30 s default timeout: a hung robot would hold
                    # shutdown that long
                    lease = self._lease_wallet.get_lease(self._resource)
                    if not lease:
                        return None
                    return self._lease_client.retain_lease(lease, timeout=rpc_timeout)

            try:
                self._lease_keepalive = _KeepAlive(
                    lease_client,
                    must_acquire=True,
                    return_at_exit=False,  # returned at disconnect, with our timeout
                    rpc_interval_seconds=1.0,
                    on_failure_callback=self._on_lease_failure,
                    warnings=False,
                )
                self._lease = self._robot.lease_wallet.get_lease()
            except ResourceAlreadyClaimedError as exc:
                owner = _owner_name(getattr(exc.response, "lease_owner", None))
                raise HardwareFault(
                    DEVICE,
                    f"the body lease is held by {owner}: release it on the tablet, or take it "
                    "with take_lease: true in the profile (spot --take-lease)",
                ) from None

    def _on_lease_failure(self, exc: BaseException) -> None:
        from bosdyn.client.exceptions import LeaseUseError
        from bosdyn.client.lease import LeaseNotOwnedByWallet, NoSuchLease

        if isinstance(exc, LeaseUseError | LeaseNotOwnedByWallet | NoSuchLease):
            self._lease_failure = exc

    def _setup_estop(self) -> None:
        from bosdyn.client.estop import EstopEndpoint, EstopKeepAlive

        client = self._clients["estop"]
        with self._sdk_errors("checking the E-Stop"):
            status = client.get_status(timeout=self.config.rpc_timeout_s)
            # an endpoint under our own name is a previous process's (a crash, a hang): it is
            # about to time out and must not be taken for the operator's
            if _active_endpoints(status, not_named=self.config.client_name):
                return  # the operator's E-Stop (tablet, remote) is in charge
            if self.config.estop == "require-external":
                raise HardwareFault(
                    DEVICE,
                    "no E-Stop endpoint is active and the profile says estop: require-external: "
                    "start the tablet's or a remote's E-Stop before the mission, or set "
                    "estop: register",
                )
            ep = EstopEndpoint(client, self.config.client_name, self.config.estop_timeout_s)
            self._replace_estop_config(ep)
            self._estop_endpoint = ep
            self._estop_keepalive = EstopKeepAlive(
                ep, rpc_timeout_seconds=self.config.rpc_timeout_s
            )

    def _replace_estop_config(self, ep: Any) -> None:
        """Make ``ep`` the robot's only E-Stop endpoint. The robot refuses while its motors
        are on: that is a previous process's endpoint not yet timed out (after a crash, a hang,
        a lease taken away), which cuts the motors when it does; wait for that, once."""
        from bosdyn.client.estop import MotorsOnError

        try:
            ep.force_simple_setup()
            return
        except MotorsOnError:
            pass
        deadline = time.monotonic() + self.config.estop_timeout_s + 2.0
        while _motors_on(self._state()) and time.monotonic() < deadline:
            self._sleep(self.config.poll_s)
        try:
            ep.force_simple_setup()
        except MotorsOnError:
            raise HardwareFault(
                DEVICE,
                "the robot's motors are on under another client's E-Stop configuration: power "
                "it off from the tablet (or start its E-Stop) before connecting",
            ) from None

    def _anchor(self) -> None:
        T_odom_body = self._odom_T_body(self._state())
        path = self.anchor_path
        if path is not None and path.exists():
            try:
                doc = json.loads(path.read_text())
                if doc.get("schema") != ANCHOR_SCHEMA:
                    raise ValueError(f"schema {doc.get('schema')!r} is not {ANCHOR_SCHEMA!r}")
                T = SE2.from_dict(doc["T_odom_S"])
            except (ValueError, KeyError, TypeError) as exc:
                raise SpotSetupError(f"{path}: not a spot-sdk anchor file ({exc})") from None
            serial = doc.get("robot_serial")
            if serial and self._serial and serial != self._serial:
                raise SpotSetupError(
                    f"{path} anchors the culvert frame on robot {serial}, this is {self._serial}: "
                    "a mission resumes on the robot that started it"
                )
            self.T_odom_S = T
            _LOG.info("culvert frame from %s", path)
            return
        self.T_odom_S = anchor_from_body(T_odom_body, self.config.start_x_m)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(path.suffix + ".tmp")
            tmp.write_text(
                json.dumps(
                    {
                        "schema": ANCHOR_SCHEMA,
                        "robot_serial": self._serial,
                        "T_odom_S": self.T_odom_S.as_dict(),
                        "start_x_m": self.config.start_x_m,
                        "note": "the culvert frame S in the robot's odom frame (odom resets "
                        "when the robot reboots: a resumed mission needs the same boot)",
                    },
                    indent=2,
                )
                + "\n"
            )
            os.replace(tmp, path)

    def ensure_standing(self) -> None:
        """Power on (if the motors are off) and stand: the robot moves."""
        from bosdyn.client.power import power_on_motors
        from bosdyn.client.robot_command import blocking_stand

        self._require()
        if self._standing:
            return
        st = self._state()
        self._raise_state_faults(st, "powering on")
        cfg = self.config
        with self._sdk_errors("powering on"):
            if not _motors_on(st):
                power_on_motors(
                    self._clients["power"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
                self._powered_by_us = True
        self._commanded = True
        with self._sdk_errors("standing up"):
            blocking_stand(
                self._clients["robot-command"],
                timeout_sec=cfg.stand_timeout_s,
                update_frequency=1.0 / cfg.poll_s,
            )
        self._standing = True

    def _power_off(self) -> None:
        from bosdyn.client.power import power_off_motors, safe_power_off_motors

        cfg = self.config
        if not (self._powered_by_us or self._commanded or self._power_fault):
            return  # we never moved it: leave the robot as we found it (spot check)
        try:
            st = self._state()
        except HardwareFault:
            return  # not answering: the E-Stop timeout and the trajectory end times stop it
        if not _motors_on(st) and not self._power_fault:
            return
        if not self._lease_usable():
            return
        try:
            if self._power_fault or _motor_error(st):
                power_off_motors(
                    self._clients["power"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
            else:
                safe_power_off_motors(
                    self._clients["robot-command"],
                    self._clients["robot-state"],
                    timeout_sec=cfg.power_timeout_s,
                    update_frequency=1.0 / cfg.poll_s,
                    timeout=cfg.rpc_timeout_s,
                )
        except Exception as exc:  # the end of a mission: log and go on with the lease
            _LOG.warning("power off failed: %s", type(exc).__name__)
        self._standing = False

    # -- AxialBase -------------------------------------------------------------------------------
    def pose_S(self) -> SE2:
        """The body's pose in the culvert frame (x along the axis, y lateral, yaw heading)."""
        self._require()
        assert self.T_odom_S is not None
        return body_in_culvert(self.T_odom_S, self._odom_T_body(self._state()))

    def pose_x(self) -> float:
        return self.pose_S().x

    def odometry(self) -> tuple[SE2, SE2]:
        """(``T_odom_body``, ``T_S_body``): the body in odom, as the robot reports it, and in
        the culvert frame."""
        self._require()
        assert self.T_odom_S is not None
        T_odom_body = self._odom_T_body(self._state())
        return T_odom_body, body_in_culvert(self.T_odom_S, T_odom_body)

    def battery_percent(self) -> float | None:
        self._require()
        return _battery(self._state())

    def move_to(self, x_m: float) -> MoveResult:
        """Walk to ``x_m`` along the culvert axis in steps of at most ``max_step_m``."""
        self._require()
        if not math.isfinite(float(x_m)):
            raise HardwareFault(DEVICE, f"target x must be finite, got {x_m}")
        self.ensure_standing()
        t0 = time.monotonic()
        self.last_bounds = []
        while True:
            bound = bound_axial_move(
                self.pose_x(), float(x_m), self.culvert_length_m, self.config.max_step_m
            )
            self.last_bounds.append(bound)
            if "culvert" in bound.reasons and len(self.last_bounds) == 1:
                _LOG.warning(
                    "target x = %.2f m is outside the culvert [0, %.2f]: clamped to %.2f m",
                    x_m,
                    self.culvert_length_m,
                    bound.target_m,
                )
            self._step(bound)
            if bound.final:
                break
        return MoveResult(x_m=self.pose_x(), duration_s=time.monotonic() - t0)

    def stop(self) -> None:
        """Stop at once (and sit, with ``safe_state: sit``). Raises HardwareFault when the
        robot cannot be told (the robot stops by itself when its trajectory's end time passes)."""
        if self._robot is None or not self._commanded:
            return  # we never moved it: there is nothing of ours to stop
        self._send_stop()
        if self.config.safe_state == "sit":
            from bosdyn.client.robot_command import RobotCommandBuilder

            with self._sdk_errors("sitting down"):
                self._clients["robot-command"].robot_command(
                    RobotCommandBuilder.synchro_sit_command(), timeout=self.config.rpc_timeout_s
                )
            self._standing = False

    # -- the walk --------------------------------------------------------------------------------
    def _step(self, bound: AxialMoveBound) -> None:
        """One bounded step with the watchdog, the fault checks and the slip check."""
        cfg = self.config
        assert self.T_odom_S is not None
        goal = axis_goal_in_odom(self.T_odom_S, bound.target_m)
        x_start = bound.from_m
        d = bound.step_m
        deadline_s = move_timeout_s(d, cfg.max_speed_m_s, overhead_s=cfg.gait_start_s + 2.0)
        t_start = time.monotonic()
        cmd_id = self._send_trajectory(goal)
        t_sent = t_start
        while True:
            self._sleep(cfg.poll_s)
            now = time.monotonic()
            st = self._state()
            self._raise_state_faults(st, f"walking to x = {bound.target_m:.2f} m", stop=True)
            pose = body_in_culvert(self.T_odom_S, self._odom_T_body(st))
            prog = check_progress(
                d,
                pose.x - x_start,
                now - t_start,
                cfg.max_speed_m_s,
                cfg.slip_tolerance_m,
                cfg.gait_start_s,
            )
            if not prog.ok:
                self._stop_quietly()
                raise HardwareFault(
                    DEVICE, f"walking to x = {bound.target_m:.2f} m: {prog.describe()}"
                )
            hold = check_axis_hold(pose.y, pose.yaw, cfg.max_lateral_m, cfg.max_heading_rad)
            if not hold.ok:
                self._stop_quietly()
                raise HardwareFault(DEVICE, f"off the culvert axis: {hold.describe()}")
            status = self._trajectory_status(cmd_id)
            if status == "blocked":
                self._stop_quietly()
                raise HardwareFault(
                    DEVICE,
                    f"walking to x = {bound.target_m:.2f} m: the robot reports its path blocked "
                    f"at x = {pose.x:.2f} m (debris, an obstacle): clear it, then --resume",
                )
            arrived = abs(pose.x - bound.target_m) <= cfg.arrive_tolerance_m
            if arrived and status in ("stopped", "timed_out"):
                return
            if now - t_start > deadline_s:
                self._stop_quietly()
                raise HardwareFault(
                    DEVICE,
                    f"did not reach x = {bound.target_m:.2f} m within {deadline_s:.1f} s "
                    f"(at {pose.x:.2f} m): blocked or stalled",
                )
            if status == "timed_out" or now - t_sent >= cfg.renew_every_s:
                if status == "timed_out":
                    _LOG.warning("trajectory lapsed before renewal (a late poll); renewing")
                cmd_id = self._send_trajectory(goal)
                t_sent = now

    def _send_trajectory(self, goal_odom: SE2) -> int:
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
        with self._sdk_errors("sending a trajectory"):
            cmd_id: int = self._clients["robot-command"].robot_command(
                cmd,
                end_time_secs=time.time() + cfg.command_horizon_s,
                timeout=cfg.rpc_timeout_s,
            )
        return cmd_id

    def _trajectory_status(self, cmd_id: int) -> str:
        """'moving', 'stopped' (at or short of its goal), 'blocked' (the robot says its goal
        cannot be reached), 'timed_out' (its end time passed) or 'other' (overridden: a stop,
        an E-Stop)."""
        from bosdyn.api import basic_command_pb2

        with self._sdk_errors("reading command feedback"):
            fb = self._clients["robot-command"].robot_command_feedback(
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

    def _send_stop(self) -> None:
        from bosdyn.client.robot_command import NotPoweredOnError, RobotCommandBuilder

        # After the lease is lost the wallet refuses to send anything: the stop still goes out
        # with the last lease we held (the robot refuses it if another client took control; a
        # trajectory of ours ends by itself within the horizon either way).
        lease = None if self._lease_usable() or self._lease is None else self._lease.lease_proto
        with self._sdk_errors("stopping"):
            try:
                self._clients["robot-command"].robot_command(
                    RobotCommandBuilder.stop_command(),
                    lease=lease,
                    timeout=self.config.rpc_timeout_s,
                )
            except NotPoweredOnError:
                self._standing = False  # motors off (E-Stop, power fault): nothing can move

    def _stop_quietly(self) -> None:
        with contextlib.suppress(HardwareFault):
            self._send_stop()

    # -- robot state -----------------------------------------------------------------------------
    def _state(self) -> Any:
        with self._sdk_errors("reading the robot state"):
            st = self._clients["robot-state"].get_robot_state(timeout=self.config.rpc_timeout_s)
        self._unreachable = False
        return st

    @staticmethod
    def _odom_T_body(state: Any) -> SE2:
        from bosdyn.client.frame_helpers import (
            GRAV_ALIGNED_BODY_FRAME_NAME,
            ODOM_FRAME_NAME,
            get_se2_a_tform_b,
        )

        T = get_se2_a_tform_b(
            state.kinematic_state.transforms_snapshot, ODOM_FRAME_NAME, GRAV_ALIGNED_BODY_FRAME_NAME
        )
        if T is None:
            raise HardwareFault(DEVICE, "the robot state has no odom -> body transform")
        return SE2(float(T.x), float(T.y), float(T.angle))

    def _raise_state_faults(self, state: Any, what: str, *, stop: bool = False) -> None:
        msg = self._state_fault(state)
        if msg is None and self._lease_failure is not None:
            msg = _lease_message(self._lease_failure)
        if msg is None and self._standing and not _motors_on(state):
            msg = "the motors powered off unexpectedly (a low battery, or the robot's own safety)"
        if msg is None:
            return
        if stop:
            self._stop_quietly()
        self._standing = False
        raise HardwareFault(DEVICE, f"{what}: {msg}")

    def _state_fault(self, state: Any) -> str | None:
        from bosdyn.api import robot_state_pb2

        engaged = [
            e.name
            for e in state.estop_states
            if e.state == robot_state_pb2.EStopState.STATE_ESTOPPED
        ]
        if engaged:
            return (
                f"E-Stop engaged ({', '.join(engaged)}): the motors are cut; release the E-Stop, "
                "then resume the mission (--resume)"
            )
        crit = [
            f.error_message or f.name
            for f in state.system_fault_state.faults
            if f.severity == robot_state_pb2.SystemFault.SEVERITY_CRITICAL
        ]
        if _motor_error(state) or crit:
            self._power_fault = True
            detail = "; ".join(crit) or state.power_state.motor_power_error_message or "motor power"
            return (
                f"power fault ({detail}): motor power is cut; have the robot checked before "
                "resuming the mission (--resume)"
            )
        if state.behavior_fault_state.faults:
            f = state.behavior_fault_state.faults[0]
            cause = robot_state_pb2.BehaviorFault.Cause.Name(f.cause)
            clear = robot_state_pb2.BehaviorFault.Status.Name(f.status)
            return (
                f"robot fault ({cause}, {clear}): the robot fell or could not keep its stance; "
                "check it, clear the fault on the tablet and resume the mission (--resume)"
            )
        return None

    def status(self) -> SpotStatus:
        """What pre-flight needs, read from the robot (after :meth:`open_link`)."""
        if self._robot is None:
            raise HardwareFault(DEVICE, "not linked: call connect() (or open_link()) first")
        cfg = self.config
        st = self._state()
        with self._sdk_errors("reading the E-Stop status"):
            es = self._clients["estop"].get_status(timeout=cfg.rpc_timeout_s)
        with self._sdk_errors("listing leases"):
            leases = self._clients["lease"].list_leases(timeout=cfg.rpc_timeout_s)
        owner = None
        for r in leases:
            if r.resource == "body" and (r.lease_owner.client_name or r.lease_owner.user_name):
                owner = _owner_name(r.lease_owner)
        ts = self._robot.time_sync
        skew = rtt = None
        if ts.has_established_time_sync:
            ep = ts.endpoint
            skew = ep.clock_skew.seconds + ep.clock_skew.nanos * 1e-9
            rt = ep.round_trip_time
            rtt = None if rt is None else rt.seconds + rt.nanos * 1e-9
        from bosdyn.api import robot_state_pb2

        engaged = tuple(
            e.name for e in st.estop_states if e.state == robot_state_pb2.EStopState.STATE_ESTOPPED
        )
        faults = tuple(
            f"{f.name}: {f.error_message}"
            for f in st.system_fault_state.faults
            if f.severity == robot_state_pb2.SystemFault.SEVERITY_CRITICAL
        ) + tuple(
            f"behavior fault {robot_state_pb2.BehaviorFault.Cause.Name(f.cause)}"
            for f in st.behavior_fault_state.faults
        )
        return SpotStatus(
            address=cfg.address,
            serial=self._serial,
            authenticated=self._authenticated,
            time_synced=bool(ts.has_established_time_sync),
            clock_skew_s=skew,
            round_trip_s=rtt,
            lease_owner=owner,
            lease_held=self._lease_keepalive is not None and self._lease_usable(),
            motor_power=_motor_name(st),
            estops_engaged=engaged,
            estop_endpoint_active=bool(_active_endpoints(es)),
            battery_percent=_battery(st),
            faults=faults,
        )

    def preflight(self) -> list[CheckResult]:
        """The mission's pre-flight (after :meth:`connect`, before anything moves):
        authenticated, time synced, lease held, not E-Stopped, an E-Stop endpoint, no faults,
        battery above the profile's threshold."""
        from culvert_vision.robots.spot_sdk.checks import spot_preflight

        return spot_preflight(
            self.status(),
            min_battery_percent=self.config.min_battery_percent,
            estop_policy=self.config.estop,
        )

    # -- plumbing --------------------------------------------------------------------------------
    def _require(self) -> None:
        if not self._connected:
            raise HardwareFault(DEVICE, "not connected: call connect() first")

    def _lease_usable(self) -> bool:
        from bosdyn.client.lease import LeaseState

        if self._robot is None or self._lease_failure is not None:
            return False
        try:
            st = self._robot.lease_wallet.get_lease_state()
        except Exception:
            return False
        return bool(st.lease_status == LeaseState.Status.SELF_OWNER)

    @contextlib.contextmanager
    def _sdk_errors(self, what: str) -> Iterator[None]:
        """bosdyn's exceptions as HardwareFault with a message that names the cause."""
        from bosdyn.client.exceptions import Error as SdkError
        from bosdyn.client.exceptions import LeaseUseError, RpcError
        from bosdyn.client.lease import Error as LeaseError
        from bosdyn.client.power import EstoppedError, FaultedError
        from bosdyn.client.robot_command import BehaviorFaultError, NotPoweredOnError

        try:
            yield
        except HardwareFault:
            raise
        except (LeaseUseError, LeaseError) as exc:
            self._lease_failure = self._lease_failure or exc
            raise HardwareFault(DEVICE, f"{what}: {_lease_message(exc)}") from exc
        except EstoppedError as exc:
            raise HardwareFault(
                DEVICE, f"{what}: the robot is E-Stopped: release the E-Stop, then --resume"
            ) from exc
        except FaultedError as exc:
            self._power_fault = True
            raise HardwareFault(DEVICE, f"{what}: power fault reported by the robot") from exc
        except (NotPoweredOnError, BehaviorFaultError) as exc:
            raise HardwareFault(DEVICE, f"{what}: {self._diagnose(exc)}") from exc
        except RpcError as exc:
            self._unreachable = True
            raise HardwareFault(
                DEVICE,
                f"{what}: the robot at {self.config.address} stopped answering "
                f"({type(exc).__name__}); it stops by itself within "
                f"{self.config.command_horizon_s:.1f} s (trajectory end time)",
            ) from exc
        except SdkError as exc:
            raise HardwareFault(DEVICE, f"{what}: {type(exc).__name__}: {exc}") from exc

    def _diagnose(self, exc: BaseException) -> str:
        """Why a command was refused, from the robot state when it can still be read."""
        try:
            st = self._clients["robot-state"].get_robot_state(timeout=self.config.rpc_timeout_s)
        except Exception:
            return f"{type(exc).__name__}"
        return self._state_fault(st) or f"{type(exc).__name__} (motors {_motor_name(st)})"


def _cred_names() -> str:
    from culvert_vision.robots.spot_sdk.config import PASSWORD_ENV, USERNAME_ENV

    return f"{USERNAME_ENV} and {PASSWORD_ENV}"


def _owner_name(owner: Any) -> str:
    if owner is None:
        return "another client"
    parts = [p for p in (getattr(owner, "client_name", ""), getattr(owner, "user_name", "")) if p]
    return " / ".join(parts) or "another client"


def _lease_message(exc: BaseException) -> str:
    owner = None
    res = getattr(exc, "lease_use_result", None)
    if res is not None and res.HasField("owner"):
        owner = _owner_name(res.owner)
    who = f" ({owner} took it)" if owner else ""
    return (
        f"the body lease was lost{who}: the robot no longer takes our commands; get the lease "
        "back (take_lease: true or on the tablet) and resume the mission (--resume)"
    )


def _active_endpoints(status: Any, not_named: str | None = None) -> list[Any]:
    """Endpoints of the E-Stop system that are checking in within their timeout (but those
    named ``not_named``)."""
    out = []
    for e in status.endpoints:
        if not_named is not None and e.endpoint.name == not_named:
            continue
        since = e.time_since_valid_response.seconds + e.time_since_valid_response.nanos * 1e-9
        timeout = e.endpoint.timeout.seconds + e.endpoint.timeout.nanos * 1e-9
        if e.time_since_valid_response.ByteSize() and since <= timeout:
            out.append(e)
    return out


def _motor_name(state: Any) -> str:
    from bosdyn.api import robot_state_pb2

    return {
        robot_state_pb2.PowerState.STATE_OFF: "off",
        robot_state_pb2.PowerState.STATE_ON: "on",
        robot_state_pb2.PowerState.STATE_POWERING_ON: "powering_on",
        robot_state_pb2.PowerState.STATE_POWERING_OFF: "powering_off",
        robot_state_pb2.PowerState.STATE_ERROR: "error",
    }.get(state.power_state.motor_power_state, "unknown")


def _motors_on(state: Any) -> bool:
    return _motor_name(state) == "on"


def _motor_error(state: Any) -> bool:
    return _motor_name(state) == "error"


def _battery(state: Any) -> float | None:
    for b in state.battery_states:
        if b.HasField("charge_percentage"):
            return float(b.charge_percentage.value)
    if state.power_state.HasField("locomotion_charge_percentage"):
        return float(state.power_state.locomotion_charge_percentage.value)
    return None
