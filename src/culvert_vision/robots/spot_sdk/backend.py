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
  E-Stop endpoint released, time sync stopped; each release step's failure is logged and kept
  (:meth:`SpotSdkBase.teardown_failures`) for the mission's journal.

The concerns live apart: :mod:`.link` (login, time sync, lease, E-Stop endpoint, SDK errors,
release), :mod:`.motion` (stand, the walk with its watchdog, stop, power off), :mod:`.state`
(what a robot state message says); this class is the mission's base over them.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path

from culvert_vision.core.ports import CheckResult
from culvert_vision.errors import UserError
from culvert_vision.mission.hardware import HardwareFault, MoveResult
from culvert_vision.robots.safety import AxialMoveBound, bound_axial_move
from culvert_vision.robots.spot_sdk import state as rs
from culvert_vision.robots.spot_sdk.checks import SpotStatus
from culvert_vision.robots.spot_sdk.config import SpotSdkConfig, SpotSetupError
from culvert_vision.robots.spot_sdk.frames import SE2, anchor_from_body, body_in_culvert
from culvert_vision.robots.spot_sdk.link import DEVICE, SpotLink
from culvert_vision.robots.spot_sdk.motion import SpotMotion
from culvert_vision.robots.spot_sdk.teardown import TeardownStep, failures

_LOG = logging.getLogger(__name__)
ANCHOR_SCHEMA = "culvert-vision/spot-anchor/1"
#: the anchor's name in a run folder
ANCHOR_FILE = "spot-sdk-anchor.json"


class SpotConnectError(HardwareFault, UserError):
    """The robot cannot be used as configured, found while connecting and before anything
    moved (unreachable, the lease held elsewhere, no E-Stop endpoint): a user error (one line,
    exit code 2), and a HardwareFault to code that handles device faults."""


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
        self.link = SpotLink(config, os.environ if environ is None else environ, sleep)
        self.motion = SpotMotion(self.link, sleep)
        self._connected = False
        self.T_odom_S: SE2 | None = None
        #: the bounds of the last move's steps (what was actually commanded), for journals
        self.last_bounds: list[AxialMoveBound] = []
        #: what the last release of the link did, step by step
        self.teardown: list[TeardownStep] = []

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
                self.link.acquire_lease()
                self.link.setup_estop()
                self._anchor()
            except BaseException:
                self._close_link()
                raise
        except SpotConnectError:
            raise
        except HardwareFault as exc:
            raise SpotConnectError(DEVICE, str(exc).removeprefix(f"{DEVICE}: ")) from None
        self._connected = True

    def open_link(self) -> None:
        """Authenticate and time-sync (what ``spot check`` needs, without taking anything)."""
        self.link.open()

    def disconnect(self) -> None:
        """Stop, power off (safe; cut at once after a power fault), return the lease, release
        the E-Stop endpoint. Best effort on a robot that has stopped answering; what failed is
        logged and kept in :attr:`teardown`."""
        if not self.link.is_open:
            self._connected = False
            return
        link, motion = self.link, self.motion
        if motion.standing and not link.unreachable and link.lease_usable():
            motion.stop_quietly()
        if self.config.power_off_at_end:
            motion.power_off()
        self._close_link()
        self._connected = False

    def teardown_failures(self) -> list[str]:
        """The release steps of the last disconnect that failed, described (for the journal)."""
        return failures(self.teardown)

    def _close_link(self) -> None:
        self.teardown = self.link.close()
        self.motion.standing = False

    def _anchor(self) -> None:
        """The culvert frame S in odom: read from the anchor file (a resumed mission) or set
        from where the body stands now, and written there."""
        T_odom_body = rs.odom_T_body(self.link.state())
        path = self.anchor_path
        if path is not None and path.exists():
            self.T_odom_S = self._read_anchor(path)
            _LOG.info("culvert frame from %s", path)
            return
        self.T_odom_S = anchor_from_body(T_odom_body, self.config.start_x_m)
        if path is not None:
            self._write_anchor(path, self.T_odom_S)

    def _read_anchor(self, path: Path) -> SE2:
        try:
            doc = json.loads(path.read_text())
            if doc.get("schema") != ANCHOR_SCHEMA:
                raise ValueError(f"schema {doc.get('schema')!r} is not {ANCHOR_SCHEMA!r}")
            T = SE2.from_dict(doc["T_odom_S"])
        except (ValueError, KeyError, TypeError) as exc:
            raise SpotSetupError(f"{path}: not a spot-sdk anchor file ({exc})") from None
        serial, ours = doc.get("robot_serial"), self.link.serial
        if serial and ours and serial != ours:
            raise SpotSetupError(
                f"{path} anchors the culvert frame on robot {serial}, this is {ours}: "
                "a mission resumes on the robot that started it"
            )
        return T

    def _write_anchor(self, path: Path, T_odom_S: SE2) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        doc = {
            "schema": ANCHOR_SCHEMA,
            "robot_serial": self.link.serial,
            "T_odom_S": T_odom_S.as_dict(),
            "start_x_m": self.config.start_x_m,
            "note": "the culvert frame S in the robot's odom frame (odom resets when the robot "
            "reboots: a resumed mission needs the same boot)",
        }
        tmp.write_text(json.dumps(doc, indent=2) + "\n")
        os.replace(tmp, path)

    def ensure_standing(self) -> None:
        """Power on (if the motors are off) and stand: the robot moves."""
        self._require()
        self.motion.ensure_standing()

    # -- AxialBase -------------------------------------------------------------------------------
    def pose_S(self) -> SE2:
        """The body's pose in the culvert frame (x along the axis, y lateral, yaw heading)."""
        return self.odometry()[1]

    def pose_x(self) -> float:
        return self.pose_S().x

    def odometry(self) -> tuple[SE2, SE2]:
        """(``T_odom_body``, ``T_S_body``): the body in odom, as the robot reports it, and in
        the culvert frame."""
        self._require()
        assert self.T_odom_S is not None
        T_odom_body = rs.odom_T_body(self.link.state())
        return T_odom_body, body_in_culvert(self.T_odom_S, T_odom_body)

    def battery_percent(self) -> float | None:
        self._require()
        return rs.battery(self.link.state())

    def move_to(self, x_m: float) -> MoveResult:
        """Walk to ``x_m`` along the culvert axis in steps of at most ``max_step_m``."""
        self._require()
        if not math.isfinite(float(x_m)):
            raise HardwareFault(DEVICE, f"target x must be finite, got {x_m}")
        self.ensure_standing()
        assert self.T_odom_S is not None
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
            self.motion.step(self.T_odom_S, bound)
            if bound.final:
                break
        return MoveResult(x_m=self.pose_x(), duration_s=time.monotonic() - t0)

    def stop(self) -> None:
        """Stop at once (and sit, with ``safe_state: sit``). Raises HardwareFault when the
        robot cannot be told (the robot stops by itself when its trajectory's end time passes)."""
        if not self.link.is_open or not self.motion.commanded:
            return  # we never moved it: there is nothing of ours to stop
        self.motion.send_stop()
        if self.config.safe_state == "sit":
            self.motion.sit()

    # -- state and pre-flight --------------------------------------------------------------------
    def status(self) -> SpotStatus:
        """What pre-flight needs, read from the robot (after :meth:`open_link`)."""
        link = self.link
        if not link.is_open:
            raise HardwareFault(DEVICE, "not linked: call connect() (or open_link()) first")
        cfg = self.config
        st = link.state()
        with link.sdk_errors("reading the E-Stop status"):
            es = link.clients["estop"].get_status(timeout=cfg.rpc_timeout_s)
        with link.sdk_errors("listing leases"):
            leases = link.clients["lease"].list_leases(timeout=cfg.rpc_timeout_s)
        owner = None
        for r in leases:
            if r.resource == "body" and (r.lease_owner.client_name or r.lease_owner.user_name):
                owner = rs.owner_name(r.lease_owner)
        ts = link.robot.time_sync
        skew = rtt = None
        if ts.has_established_time_sync:
            ep = ts.endpoint
            skew = ep.clock_skew.seconds + ep.clock_skew.nanos * 1e-9
            rt = ep.round_trip_time
            rtt = None if rt is None else rt.seconds + rt.nanos * 1e-9
        return SpotStatus(
            address=cfg.address,
            serial=link.serial,
            authenticated=link.authenticated,
            time_synced=bool(ts.has_established_time_sync),
            clock_skew_s=skew,
            round_trip_s=rtt,
            lease_owner=owner,
            lease_held=link.lease_held,
            motor_power=rs.motor_name(st),
            estops_engaged=rs.estops_engaged(st),
            estop_endpoint_active=bool(rs.active_endpoints(es)),
            battery_percent=rs.battery(st),
            faults=rs.fault_list(st),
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

    def _require(self) -> None:
        if not self._connected:
            raise HardwareFault(DEVICE, "not connected: call connect() first")
