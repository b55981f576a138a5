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

HostOption = typer.Option(
    None, "--host", help="The robot's address (or its payload port's); default: the profile's."
)
PortOption = typer.Option(None, "--port", help="Secure port (default: the profile's, or 443).")
CaOption = typer.Option(
    None, "--ca", help="The robot's CA certificate (PEM); default: the profile's, or the SDK's."
)
RobotOption = typer.Option(
    None,
    "--robot",
    help="A robot profile (name in configs/robots/ or YAML path) whose spot-sdk base to use.",
)

MinBatteryOption = typer.Option(
    None, "--min-battery", help="Percent (default: the profile's, or 30)."
)
EstopOption = typer.Option(
    None, "--estop", help="register | require-external (default: the profile's)."
)
JsonOption = typer.Option(False, "--json", help="Machine-readable output.")


def _config(
    robot: str | None, host: str | None, port: int | None, ca: Path | None, **flags: Any
) -> Any:
    """The base's config: a profile's spot-sdk base (``--robot``) and its safety block, then
    the flags given on the command line (None: not given)."""
    from pydantic import ValidationError

    from culvert_vision.errors import ConfigError, InputError
    from culvert_vision.robots.spot_sdk.config import SpotSdkConfig, config_from_profile

    values: dict[str, Any] = {}
    if robot is not None:
        from culvert_vision.app.profile import load_robot_profile

        profile = load_robot_profile(robot)
        spec = profile.spec("base")
        if spec.backend != "spot-sdk":
            raise ConfigError(
                f"{profile.source}: devices.base.backend is '{spec.backend}', not 'spot-sdk': "
                "spot commands need a profile whose base is the Spot SDK"
            )
        where = profile.source or str(robot)
        cfg = config_from_profile(spec.options, profile.safety.model_dump(), where=where)
        values = cfg.model_dump()
    given = {"host": host, "port": port, "ca_file": ca, **flags}
    values.update({k: v for k, v in given.items() if v is not None})
    if not values.get("host"):
        raise InputError("give the robot: --host HOST, or --robot PROFILE")
    try:
        return SpotSdkConfig(**values)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'options'}: {e['msg']}" for e in exc.errors()
        )
        raise ConfigError(f"spot options: {problems}") from None


def _print_checks(checks: list[Any]) -> None:
    c = console()
    for ch in checks:
        mark = "[green]ok  [/]" if ch.ok else "[bold red]FAIL[/]"
        c.print(f"{mark} {ch.name:<15} {ch.detail}", highlight=False)


def _need_spot() -> None:
    from culvert_vision.errors import require_extra

    require_extra("spot", "culvert-vision spot", "bosdyn.client", "grpc", "cryptography")


def check_cmd(
    host: str | None = HostOption,
    port: int | None = PortOption,
    ca: Path | None = CaOption,
    robot: str | None = RobotOption,
    min_battery: float | None = MinBatteryOption,
    estop: str | None = EstopOption,
    take_lease: bool = typer.Option(False, "--take-lease", help="A held lease would be taken."),
    as_json: bool = JsonOption,
) -> None:
    """Authenticate, time sync, lease availability, power, E-Stop, battery; takes nothing.
    Exit 2 naming the first check that fails."""
    from culvert_vision.errors import PreflightError
    from culvert_vision.mission.hardware import HardwareFault
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
    from culvert_vision.robots.spot_sdk.checks import first_failure, spot_preflight

    with user_errors(HardwareFault, ImportError):
        _need_spot()
        cfg = _config(robot, host, port, ca, estop=estop, min_battery_percent=min_battery)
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
            take_lease=take_lease or cfg.take_lease,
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
            raise PreflightError(bad.name, bad.detail)


def walk_cmd(
    distance: float = typer.Option(..., "--distance", help="Metres along the body's heading."),
    host: str | None = HostOption,
    port: int | None = PortOption,
    ca: Path | None = CaOption,
    robot: str | None = RobotOption,
    speed: float | None = typer.Option(
        None, "--speed", help="Velocity limit, m/s (default: the profile's, or 0.3)."
    ),
    max_step: float | None = typer.Option(
        None, "--max-step", help="Longest single move, m (default: the profile's, or 3)."
    ),
    min_battery: float | None = MinBatteryOption,
    take_lease: bool = typer.Option(False, "--take-lease", help="Take a held lease."),
    estop: str | None = EstopOption,
    stay_powered: bool = typer.Option(False, "--stay-powered", help="Do not power off."),
) -> None:
    """One checked axial move: pre-flight, power on, stand, walk DISTANCE holding the
    heading, then print odometry before and after as JSON; power off and return the lease."""
    from culvert_vision.errors import InputError
    from culvert_vision.mission.hardware import HardwareFault

    with user_errors(HardwareFault, ImportError):
        _need_spot()
        if not abs(distance) > 0:
            raise InputError(f"--distance must be a non-zero number of metres, got {distance}")
        x0 = max(0.0, -distance)  # the walk is the "culvert": [0, |distance|]
        cfg = _config(
            robot,
            host,
            port,
            ca,
            max_speed_m_s=speed,
            max_step_m=max_step,
            min_battery_percent=min_battery,
            take_lease=take_lease or None,
            estop=estop,
            start_x_m=x0,
            culvert_length_m=abs(distance),
            power_off_at_end=not stay_powered,
        )
        print_json(_walk_once(cfg, x0, distance))


def _walk_once(cfg: Any, x0: float, distance: float) -> dict[str, Any]:
    """Connect, pre-flight, move from X0 by DISTANCE, disconnect; the walk's JSON record."""
    from culvert_vision.errors import PreflightError
    from culvert_vision.robots.spot_sdk.backend import SpotSdkBase
    from culvert_vision.robots.spot_sdk.checks import first_failure, spot_preflight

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
            raise PreflightError(bad.name, bad.detail)
        before = _odometry(base)
        t0 = time.monotonic()
        res = base.move_to(x0 + distance)
        after = _odometry(base)
        bounds = [vars(b) for b in base.last_bounds]
    finally:
        base.disconnect()
    return {
        "distance_m": distance,
        "before": before,
        "after": after,
        "moved_m": after["x_S"] - before["x_S"],
        "duration_s": res.duration_s,
        "wall_s": time.monotonic() - t0,
        "steps": bounds,
    }


def stand_in_cmd(
    port: int = typer.Option(
        50051, "--port", help="Port on 127.0.0.1 (0: a free one); spot-sdk-sim uses 50051."
    ),
    cert_dir: Path = typer.Option(
        Path("spot-standin"),
        "--cert-dir",
        help="Where ca.pem is written (spot-sdk-sim reads spot-standin/ca.pem).",
    ),
    battery: float = typer.Option(95.0, "--battery", help="Starting charge, percent."),
    external_estop: bool = typer.Option(
        False, "--external-estop", help="Pretend an operator's E-Stop is checking in."
    ),
    fault: list[str] = typer.Option(
        [],
        "--fault",
        help="NAME@SECONDS after start (repeatable): estop, lease, power, robot, hang, "
        "slip, blocked, battery.",
    ),
) -> None:
    """A local TLS gRPC stand-in of a Spot for rehearsals: prints its port, the CA to pass
    as --ca and the credentials to export; Ctrl-C stops it."""
    from culvert_vision.config.inputs import check_number, check_output_dir
    from culvert_vision.robots.spot_sdk.config import PASSWORD_ENV, USERNAME_ENV

    with user_errors(ImportError):
        check_number(port, "--port", minimum=0, maximum=65535)
        check_number(battery, "--battery", minimum=0, maximum=100, unit="%")
        check_output_dir(cert_dir, "--cert-dir")
        _need_spot()
        from culvert_vision.robots.spot_sdk.standin.server import StandinServer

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
    out.write(f"CA: {Path(str(server.ca_path)).resolve()}\n")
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


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    spot_app = typer.Typer(
        help="A Spot through Boston Dynamics' Python SDK (the [spot] extra); credentials from "
        "BOSDYN_CLIENT_USERNAME / BOSDYN_CLIENT_PASSWORD.",
        no_args_is_help=True,
    )
    app.add_typer(spot_app, name="spot")
    spot_app.command("check")(check_cmd)
    spot_app.command("walk")(walk_cmd)
    spot_app.command("stand-in")(stand_in_cmd)


_FAULTS = ("estop", "lease", "power", "robot", "hang", "slip", "blocked", "battery")


def _parse_fault(spec: str) -> tuple[str, float]:
    from culvert_vision.errors import InputError

    name, _, at = spec.partition("@")
    if name not in _FAULTS:
        raise InputError(f"--fault {spec!r}: unknown fault {name!r}; allowed: {', '.join(_FAULTS)}")
    try:
        t = float(at) if at else 0.0
    except ValueError:
        raise InputError(f"--fault {spec!r}: the time after '@' must be seconds") from None
    return name, t


def _inject(robot: Any, name: str) -> None:
    {
        "estop": robot.engage_estop,
        "lease": robot.revoke_lease,
        "power": robot.inject_power_fault,
        "robot": robot.inject_behavior_fault,
        "hang": robot.stop_answering,
        "slip": lambda: robot.set_slip(0.2),
        "blocked": robot.set_blocked,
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
