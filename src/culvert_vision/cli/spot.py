"""``culvert-vision spot``: a Spot through Boston Dynamics' SDK (check, one walk, the stand-in)."""

from __future__ import annotations

import os
import secrets
import sys
import time
from pathlib import Path
from typing import Any

import typer

from culvert_vision.cli.common import console, print_json, user_errors

HostOption = typer.Option(..., "--host", help="The robot's address (or its payload port's).")
PortOption = typer.Option(None, "--port", help="Secure port (default 443).")
CaOption = typer.Option(
    None, "--ca", help="The robot's CA certificate (PEM); default: the one bosdyn-client ships."
)


def _config(host: str, port: int | None, ca: Path | None, **extra: Any) -> Any:
    from culvert_vision.robots.spot_sdk.config import SpotSdkConfig

    try:
        return SpotSdkConfig(host=host, port=port, ca_file=ca, **extra)
    except Exception as exc:  # pydantic's ValidationError: one line per problem
        raise ValueError(f"spot options: {exc}") from None


def _print_checks(checks: list[Any]) -> None:
    c = console()
    for ch in checks:
        mark = "[green]ok  [/]" if ch.ok else "[bold red]FAIL[/]"
        c.print(f"{mark} {ch.name:<15} {ch.detail}", highlight=False)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    spot_app = typer.Typer(
        help="A Spot through Boston Dynamics' Python SDK (the [spot] extra); credentials from "
        "BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD.",
        no_args_is_help=True,
    )
    app.add_typer(spot_app, name="spot")

    @spot_app.command("check")
    def check(
        host: str = HostOption,
        port: int | None = PortOption,
        ca: Path | None = CaOption,
        min_battery: float = typer.Option(30.0, "--min-battery", help="Percent."),
        estop: str = typer.Option(
            "register", "--estop", help="register | require-external (as the profile's)."
        ),
        take_lease: bool = typer.Option(False, "--take-lease", help="A held lease would be taken."),
        as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
    ) -> None:
        """Authenticate, time sync, lease availability, power, E-Stop, battery; takes nothing.
        Exit 2 naming the first check that fails."""
        from culvert_vision.mission.hardware import HardwareFault
        from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
        from culvert_vision.robots.spot_sdk.checks import first_failure, spot_preflight

        with user_errors(HardwareFault, ImportError):
            cfg = _config(host, port, ca, estop=estop, min_battery_percent=min_battery)
            base = SpotSdkBase(cfg, culvert_length_m=1.0)
            try:
                base.open_link()
                status = base.status()
            finally:
                base.disconnect()
            checks = spot_preflight(
                status,
                min_battery_percent=cfg.min_battery_percent,
                estop_policy=cfg.estop,
                need_lease_held=False,
                take_lease=take_lease,
            )
            bad = first_failure(checks)
            if as_json:
                print_json(
                    {
                        "ok": bad is None,
                        "status": status.as_dict(),
                        "checks": [vars(c) for c in checks],
                    }
                )
            else:
                _print_checks(checks)
            if bad is not None:
                raise ValueError(f"spot check failed: {bad.name}: {bad.detail}")

    @spot_app.command("walk")
    def walk(
        distance: float = typer.Option(..., "--distance", help="Metres along the body's heading."),
        host: str = HostOption,
        port: int | None = PortOption,
        ca: Path | None = CaOption,
        speed: float = typer.Option(0.3, "--speed", help="Velocity limit, m/s."),
        max_step: float = typer.Option(3.0, "--max-step", help="Longest single move, m."),
        min_battery: float = typer.Option(30.0, "--min-battery", help="Percent."),
        take_lease: bool = typer.Option(False, "--take-lease", help="Take a held lease."),
        estop: str = typer.Option("register", "--estop", help="register | require-external."),
        stay_powered: bool = typer.Option(False, "--stay-powered", help="Do not power off."),
    ) -> None:
        """One checked axial move: pre-flight, power on, stand, walk DISTANCE holding the
        heading, then print odometry before and after as JSON; power off and return the lease."""
        from culvert_vision.mission.hardware import HardwareFault
        from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
        from culvert_vision.robots.spot_sdk.checks import first_failure, spot_preflight

        with user_errors(HardwareFault, ImportError):
            if not abs(distance) > 0:
                raise ValueError(f"--distance must be non-zero, got {distance}")
            x0 = max(0.0, -distance)  # the walk is the "culvert": [0, |distance|]
            cfg = _config(
                host,
                port,
                ca,
                max_speed_m_s=speed,
                max_step_m=max_step,
                min_battery_percent=min_battery,
                take_lease=take_lease,
                estop=estop,
                start_x_m=x0,
                culvert_length_m=abs(distance),
                power_off_at_end=not stay_powered,
            )
            base = SpotSdkBase(cfg)
            base.connect()
            try:
                checks = spot_preflight(
                    base.status(),
                    min_battery_percent=cfg.min_battery_percent,
                    estop_policy=cfg.estop,
                )
                bad = first_failure(checks)
                if bad is not None:
                    raise ValueError(f"pre-flight failed: {bad.name}: {bad.detail}")
                before = _odometry(base)
                t0 = time.monotonic()
                res = base.move_to(x0 + distance)
                after = _odometry(base)
                bounds = [vars(b) for b in base.last_bounds]
            finally:
                base.disconnect()
            print_json(
                {
                    "distance_m": distance,
                    "before": before,
                    "after": after,
                    "moved_m": after["x_S"] - before["x_S"],
                    "duration_s": res.duration_s,
                    "wall_s": time.monotonic() - t0,
                    "steps": bounds,
                }
            )

    @spot_app.command("stand-in")
    def stand_in(
        port: int = typer.Option(0, "--port", help="Port on 127.0.0.1 (0: a free one)."),
        cert_dir: Path | None = typer.Option(
            None, "--cert-dir", help="Where ca.pem is written (default: a temporary folder)."
        ),
        battery: float = typer.Option(95.0, "--battery", help="Starting charge, percent."),
        external_estop: bool = typer.Option(
            False, "--external-estop", help="Pretend an operator's E-Stop is checking in."
        ),
        fault: list[str] = typer.Option(
            [],
            "--fault",
            help="NAME@SECONDS after start: estop, lease, power, robot, hang, slip, battery.",
        ),
    ) -> None:
        """A local TLS gRPC stand-in of a Spot for rehearsals: prints its port, the CA to pass
        as --ca and the credentials to export; Ctrl-C stops it."""
        from culvert_vision.robots.spot_sdk.config import PASSWORD_ENV, USERNAME_ENV
        from culvert_vision.robots.spot_sdk.standin.server import StandinServer

        with user_errors(ImportError):
            schedule = [_parse_fault(f) for f in fault]
            user = os.environ.get(USERNAME_ENV) or "operator"
            pw = os.environ.get(PASSWORD_ENV) or secrets.token_urlsafe(12)
            server = StandinServer(
                username=user,
                password=pw,
                port=port,
                cert_dir=cert_dir,
                battery_percent=battery,
                external_estop=external_estop,
            )
            server.start()
        out = sys.stdout
        out.write(f"stand-in Spot on {server.host}:{server.port}\n")
        out.write(f"CA: {server.ca_path}\n")
        if not os.environ.get(PASSWORD_ENV):
            out.write(f"export {USERNAME_ENV}={user} {PASSWORD_ENV}={pw}\n")
        out.write(
            f"try: culvert-vision spot check --host {server.host} --port {server.port} "
            f"--ca {server.ca_path}\n"
        )
        out.flush()
        t0 = time.monotonic()
        try:
            while True:
                time.sleep(0.1)
                for item in list(schedule):
                    if time.monotonic() - t0 >= item[1]:
                        _inject(server.robot, item[0])
                        out.write(f"injected fault: {item[0]}\n")
                        out.flush()
                        schedule.remove(item)
        except KeyboardInterrupt:
            pass
        finally:
            server.stop()


_FAULTS = ("estop", "lease", "power", "robot", "hang", "slip", "battery")


def _parse_fault(spec: str) -> tuple[str, float]:
    name, _, at = spec.partition("@")
    if name not in _FAULTS:
        raise ValueError(f"--fault {spec!r}: unknown fault {name!r}; allowed: {', '.join(_FAULTS)}")
    try:
        t = float(at) if at else 0.0
    except ValueError:
        raise ValueError(f"--fault {spec!r}: the time after '@' must be seconds") from None
    return name, t


def _inject(robot: Any, name: str) -> None:
    {
        "estop": robot.engage_estop,
        "lease": robot.revoke_lease,
        "power": robot.inject_power_fault,
        "robot": robot.inject_behavior_fault,
        "hang": robot.stop_answering,
        "slip": lambda: robot.set_slip(0.2),
        "battery": lambda: robot.set_battery(8.0),
    }[name]()


def _odometry(base: Any) -> dict[str, Any]:
    T_odom_body, p = base.odometry()
    return {
        "x_S": p.x,
        "y_S": p.y,
        "heading_rad": p.yaw,
        "odom": T_odom_body.as_dict(),
        "battery_percent": base.battery_percent(),
    }
