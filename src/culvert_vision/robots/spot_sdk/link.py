"""The link to a Spot: login, time sync, the SDK clients, the body lease with its keep-alive,
the E-Stop endpoint, and their release. :class:`SpotLink` owns every SDK object the base holds;
the walk (:mod:`.motion`) and the base (:mod:`.backend`) call the robot through it.

Every SDK exception passes through :meth:`SpotLink.sdk_errors`, which turns it into a
:class:`~culvert_vision.mission.hardware.HardwareFault` naming the cause and what to do.
:meth:`SpotLink.close` is bounded in time and returns what each release step did
(:class:`~culvert_vision.robots.spot_sdk.teardown.TeardownStep`), failures logged.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.robots.spot_sdk import state as rs
from culvert_vision.robots.spot_sdk.config import SpotCredentials, SpotSdkConfig, SpotSetupError
from culvert_vision.robots.spot_sdk.teardown import TeardownStep, run_step

_LOG = logging.getLogger("culvert_vision.robots.spot_sdk.backend")
#: bosdyn-client logs every request at DEBUG, the login's password included: its loggers for
#: our robot hang under this name, held at INFO whatever the application's level.
SDK_LOGGER = "culvert_vision.robots.spot_sdk.bosdyn"
DEVICE = rs.DEVICE


def require_sdk() -> None:
    from culvert_vision.errors import require_extra

    require_extra("spot", "the spot-sdk base (bosdyn-client 5.x)", "bosdyn.client")


def _cred_names() -> str:
    from culvert_vision.robots.spot_sdk.config import PASSWORD_ENV, USERNAME_ENV

    return f"{USERNAME_ENV} and {PASSWORD_ENV}"


class SpotLink:
    """One authenticated, time-synced connection to a Spot and what it holds (lease, E-Stop
    endpoint). Life cycle: :meth:`open` -> :meth:`acquire_lease` -> :meth:`setup_estop` ->
    calls through :attr:`clients` inside :meth:`sdk_errors` -> :meth:`close`."""

    def __init__(
        self,
        config: SpotSdkConfig,
        environ: Mapping[str, str],
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.config = config
        self._environ = environ
        self._sleep = sleep
        self.sdk: Any = None
        self.robot: Any = None
        self.clients: dict[str, Any] = {}
        self._lease_keepalive: Any = None
        self._estop_keepalive: Any = None
        self._estop_endpoint: Any = None
        #: why the lease stopped being ours (the keep-alive's failure, a refused command)
        self.lease_failure: BaseException | None = None
        self.lease: Any = None  # the body lease we hold (bosdyn.client.lease.Lease)
        self.unreachable = False
        self.authenticated = False
        #: the robot reported a power fault: power is cut at once, not powered off safely
        self.power_fault = False
        self.serial: str | None = None

    @property
    def is_open(self) -> bool:
        return self.robot is not None

    @property
    def lease_held(self) -> bool:
        return self._lease_keepalive is not None and self.lease_usable()

    # -- opening -----------------------------------------------------------------------------
    def open(self) -> None:
        """Authenticate and time-sync (what ``spot check`` needs, without taking anything)."""
        require_sdk()
        import bosdyn.client
        from bosdyn.client.auth import InvalidLoginError
        from bosdyn.client.exceptions import Error as SdkError

        cfg = self.config
        creds = SpotCredentials.from_env(self._environ)
        glob = None if cfg.ca_file is None else str(cfg.ca_file)
        self.sdk = bosdyn.client.create_standard_sdk(cfg.client_name, cert_resource_glob=glob)
        sdk_logger = logging.getLogger(SDK_LOGGER)
        sdk_logger.setLevel(max(logging.INFO, sdk_logger.level))
        self.sdk.logger = sdk_logger  # the robot's and its clients' loggers are its children
        robot = self.sdk.create_robot(cfg.host, name=cfg.host)
        if cfg.port is not None:
            robot.update_secure_channel_port(cfg.port)
        self.robot = robot
        try:
            robot.authenticate(creds.username, creds.password, timeout=cfg.rpc_timeout_s)
        except InvalidLoginError:
            self.close()
            raise SpotSetupError(
                f"the robot at {cfg.address} refused the login: check {_cred_names()}"
            ) from None
        except SdkError as exc:
            self.close()
            # the exception's own text is left out: it comes from the login request
            raise HardwareFault(
                DEVICE,
                f"cannot authenticate to {cfg.address} ({type(exc).__name__}): check the host, "
                "port and CA file (--ca) and that the robot is on",
            ) from None
        finally:
            del creds
        self.authenticated = True
        with self.sdk_errors("synchronising time"):
            self._sync_time_and_clients()

    def _sync_time_and_clients(self) -> None:
        from bosdyn.client.estop import EstopClient
        from bosdyn.client.lease import LeaseClient
        from bosdyn.client.power import PowerClient
        from bosdyn.client.robot_command import RobotCommandClient
        from bosdyn.client.robot_state import RobotStateClient

        cfg, robot = self.config, self.robot
        robot.start_time_sync()
        try:
            robot.time_sync.wait_for_sync(timeout_sec=cfg.time_sync_timeout_s)
        except Exception as exc:
            raise HardwareFault(
                DEVICE, f"no time sync with {cfg.address} within {cfg.time_sync_timeout_s} s"
            ) from exc
        for c in (LeaseClient, PowerClient, RobotCommandClient, RobotStateClient, EstopClient):
            self.clients[c.default_service_name] = robot.ensure_client(c.default_service_name)
        try:
            self.serial = str(robot.get_id().serial_number)
        except Exception as exc:  # the serial only guards a resume on another robot
            _LOG.warning("cannot read the robot's serial number (%s)", type(exc).__name__)

    def acquire_lease(self) -> None:
        """The body lease, acquired (or taken, with ``take_lease``), kept alive at 1 Hz."""
        from bosdyn.client.lease import LeaseKeepAlive, ResourceAlreadyClaimedError

        lease_client = self.clients["lease"]
        with self.sdk_errors("acquiring the body lease"):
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
                    return_at_exit=False,  # returned at close, with our timeout
                    rpc_interval_seconds=1.0,
                    on_failure_callback=self._on_lease_failure,
                    warnings=False,
                )
                self.lease = self.robot.lease_wallet.get_lease()
            except ResourceAlreadyClaimedError as exc:
                owner = rs.owner_name(getattr(exc.response, "lease_owner", None))
                raise HardwareFault(
                    DEVICE,
                    f"the body lease is held by {owner}: release it on the tablet, or take it "
                    "with take_lease: true in the profile (spot --take-lease)",
                ) from None

    def _on_lease_failure(self, exc: BaseException) -> None:
        from bosdyn.client.exceptions import LeaseUseError
        from bosdyn.client.lease import LeaseNotOwnedByWallet, NoSuchLease

        if isinstance(exc, LeaseUseError | LeaseNotOwnedByWallet | NoSuchLease):
            self.lease_failure = exc

    def setup_estop(self) -> None:
        """An E-Stop endpoint of our own when none is active (or refuse, as the profile says)."""
        from bosdyn.client.estop import EstopEndpoint, EstopKeepAlive

        client = self.clients["estop"]
        with self.sdk_errors("checking the E-Stop"):
            status = client.get_status(timeout=self.config.rpc_timeout_s)
            # an endpoint under our own name is a previous process's (a crash, a hang): it is
            # about to time out and must not be taken for the operator's
            if rs.active_endpoints(status, not_named=self.config.client_name):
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
        while rs.motors_on(self.state()) and time.monotonic() < deadline:
            self._sleep(self.config.poll_s)
        try:
            ep.force_simple_setup()
        except MotorsOnError:
            raise HardwareFault(
                DEVICE,
                "the robot's motors are on under another client's E-Stop configuration: power "
                "it off from the tablet (or start its E-Stop) before connecting",
            ) from None

    # -- using -------------------------------------------------------------------------------
    def state(self) -> Any:
        """The robot state (``bosdyn.api.RobotState``)."""
        with self.sdk_errors("reading the robot state"):
            st = self.clients["robot-state"].get_robot_state(timeout=self.config.rpc_timeout_s)
        self.unreachable = False
        return st

    def lease_usable(self) -> bool:
        from bosdyn.client.lease import LeaseState

        if self.robot is None or self.lease_failure is not None:
            return False
        try:
            st = self.robot.lease_wallet.get_lease_state()
        except Exception:
            return False
        return bool(st.lease_status == LeaseState.Status.SELF_OWNER)

    def stop_lease(self) -> Any:
        """The lease a stop command goes out with: None (the wallet's) while the lease is
        ours; after it is lost, the last one we held, since the wallet then refuses to send
        anything (the robot refuses it if another client took control)."""
        return None if self.lease_usable() or self.lease is None else self.lease.lease_proto

    @contextlib.contextmanager
    def sdk_errors(self, what: str) -> Iterator[None]:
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
            self.lease_failure = self.lease_failure or exc
            raise HardwareFault(DEVICE, f"{what}: {rs.lease_message(exc)}") from exc
        except EstoppedError as exc:
            raise HardwareFault(
                DEVICE, f"{what}: the robot is E-Stopped: release the E-Stop, then --resume"
            ) from exc
        except FaultedError as exc:
            self.power_fault = True
            raise HardwareFault(DEVICE, f"{what}: power fault reported by the robot") from exc
        except (NotPoweredOnError, BehaviorFaultError) as exc:
            raise HardwareFault(DEVICE, f"{what}: {self._diagnose(exc)}") from exc
        except RpcError as exc:
            self.unreachable = True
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
            st = self.clients["robot-state"].get_robot_state(timeout=self.config.rpc_timeout_s)
        except Exception:
            return f"{type(exc).__name__}"
        fault = rs.state_fault(st)
        if fault is not None:
            self.power_fault = self.power_fault or fault.power_fault
            return fault.message
        return f"{type(exc).__name__} (motors {rs.motor_name(st)})"

    # -- closing -----------------------------------------------------------------------------
    def close(self) -> list[TeardownStep]:
        """Release everything; bounded in time even when the robot has stopped answering (the
        SDK's keep-alive threads are joined, and some of its calls have no timeout of ours).
        Returns each release step's outcome (failures are logged as they happen)."""
        steps: list[TeardownStep] = []
        worker = threading.Thread(
            target=lambda: steps.extend(self._release_steps()), name="spot-teardown", daemon=True
        )
        worker.start()
        worker.join(timeout=4.0 * self.config.rpc_timeout_s + 3.0)
        if worker.is_alive():
            _LOG.warning("teardown: the robot link did not close in time; left to process exit")
            steps = [*steps, TeardownStep("close the robot link", "did not finish in time")]
        self.robot = None
        self.sdk = None
        self.clients = {}
        self.authenticated = False
        return steps

    def _release_steps(self) -> Iterator[TeardownStep]:
        t = self.config.rpc_timeout_s
        reachable = not self.unreachable  # else each call below would wait out its timeout
        keepalive, self._lease_keepalive = self._lease_keepalive, None
        if keepalive is not None:
            yield run_step(_LOG, "stop the lease keep-alive", keepalive.shutdown)
            if not reachable:
                yield _skipped("return the body lease")
            else:
                lease_client, robot = self.clients["lease"], self.robot
                yield run_step(
                    _LOG,
                    "return the body lease",
                    lambda: lease_client.return_lease(robot.lease_wallet.get_lease(), timeout=t),
                )
        estop_keepalive, self._estop_keepalive = self._estop_keepalive, None
        if estop_keepalive is not None:
            yield run_step(_LOG, "stop the E-Stop keep-alive", estop_keepalive.shutdown)
        ep = self._estop_endpoint
        if ep is not None and not reachable:
            yield _skipped("deregister our E-Stop endpoint")
        elif ep is not None:
            # EstopEndpoint.deregister drops its timeout: call the client with ours
            yield run_step(
                _LOG,
                "deregister our E-Stop endpoint",
                lambda: ep.client.deregister(ep._config_id, ep, timeout=t),
            )
            self._estop_endpoint = None
        robot, sdk = self.robot, self.sdk
        if robot is not None:
            yield run_step(_LOG, "stop time sync", robot.time_sync.stop)
            yield run_step(_LOG, "shut the robot object down", robot.shutdown)
        if sdk is not None:
            yield run_step(_LOG, "clear the SDK's robots", sdk.clear_robots)


def _skipped(name: str) -> TeardownStep:
    """A release step not tried: the robot stopped answering and would time each call out.
    Logged, since a lease left behind blocks the next client until it expires."""
    step = TeardownStep(name, "skipped: the robot is not answering (it expires on the robot)")
    _LOG.warning("teardown: %s", step.describe())
    return step
