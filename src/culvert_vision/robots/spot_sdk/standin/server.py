"""A TLS gRPC stand-in for a Spot, built on the servicer bases ``bosdyn.api`` ships.

Services: Auth, Directory, RobotId, TimeSync, Lease, Power, RobotCommand, RobotState and Estop,
all on one port of 127.0.0.1 behind a certificate for ``*.spot.robot`` signed by a CA made at
start (:mod:`.certs`). The real ``bosdyn-client`` talks to it as to a robot: responses echo the
request header and carry robot-clock timestamps and ``CODE_OK``, power and command responses
carry the lease use result, every service but auth and robot-id wants a valid user token.

What the robot does is :class:`~.model.StandinRobot` (``server.robot``): its fault injection
(``engage_estop``, ``revoke_lease``, ``inject_power_fault``, ``inject_behavior_fault``,
``stop_answering``, ``set_battery``, ``set_slip``) drives tests and field rehearsals.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from culvert_vision.robots.spot_sdk.standin.certs import generate_certificates
from culvert_vision.robots.spot_sdk.standin.model import StandinRobot


class StandinServer:
    """The stand-in on ``127.0.0.1:port`` (0: a free port). Life cycle: construct, :meth:`start`
    (generates the certificates, binds), use ``host``, ``port``, ``ca_path`` and ``robot``,
    :meth:`stop`. Also a context manager."""

    host = "127.0.0.1"

    def __init__(
        self,
        *,
        username: str,
        password: str,
        port: int = 0,
        cert_dir: Path | None = None,
        max_workers: int = 32,
        **robot_options: Any,
    ) -> None:
        self.robot = StandinRobot(username=username, password=password, **robot_options)
        self._want_port = int(port)
        self._cert_dir = cert_dir
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._max_workers = max_workers
        self._server: Any = None
        self.port = 0
        self.ca_path: Path | None = None

    def start(self) -> StandinServer:
        try:
            import grpc
        except ImportError as exc:
            from culvert_vision.errors import MissingExtraError

            raise MissingExtraError("spot", "the Spot stand-in", exc.name) from exc
        if self._cert_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="spot-standin-")
            cert_dir = Path(self._tmp.name)
        else:
            cert_dir = self._cert_dir
        certs = generate_certificates(cert_dir)
        self.ca_path = certs.ca_path
        from culvert_vision.robots.spot_sdk.standin.services import servicers

        server = grpc.server(ThreadPoolExecutor(max_workers=self._max_workers))
        for servicer, add in servicers(self.robot):
            add(servicer, server)
        creds = grpc.ssl_server_credentials([(certs.key_pem, certs.cert_pem)])
        self.port = server.add_secure_port(f"{self.host}:{self._want_port}", creds)
        if not self.port:
            raise OSError(f"cannot bind the stand-in to {self.host}:{self._want_port}")
        server.start()
        self._server = server
        return self

    def stop(self) -> None:
        self.robot.resume_answering()  # release hung calls so the server can stop
        if self._server is not None:
            self._server.stop(grace=0.5).wait(2.0)
            self._server = None
        if self._tmp is not None:
            with contextlib.suppress(OSError):
                self._tmp.cleanup()
            self._tmp = None

    def wait(self) -> None:
        if self._server is not None:
            self._server.wait_for_termination()

    def __enter__(self) -> StandinServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@contextlib.contextmanager
def running_standin(**kwargs: Any) -> Iterator[StandinServer]:
    """``with running_standin(username=..., password=...) as s:`` a started stand-in."""
    server = StandinServer(**kwargs)
    server.start()
    try:
        yield server
    finally:
        server.stop()
