"""Pre-flight checks of a Spot, as a pure function of what the robot reported.

:class:`SpotStatus` is what :meth:`SpotSdkBase.status` read from the robot (no SDK types);
:func:`spot_preflight` turns it into :class:`~culvert_vision.core.ports.CheckResult` s in a
fixed order, so that ``culvert-vision spot check`` and the mission's pre-flight step fail on the
same first problem with the same words.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from culvert_vision.core.ports import CheckResult
from culvert_vision.robots.safety import check_battery


@dataclass(frozen=True)
class SpotStatus:
    """A snapshot of a Spot's readiness. ``lease_owner`` is who holds the body lease (None:
    nobody); ``lease_held`` whether this client holds it; ``estops_engaged`` the names of the
    E-Stops asserting a stop; ``estop_endpoint_active`` whether some endpoint (the tablet, a
    remote, ours) is checking in; ``faults`` critical system faults and behaviour faults."""

    address: str
    serial: str | None
    authenticated: bool
    time_synced: bool
    clock_skew_s: float | None
    round_trip_s: float | None
    lease_owner: str | None
    lease_held: bool
    motor_power: str
    estops_engaged: tuple[str, ...]
    estop_endpoint_active: bool
    battery_percent: float | None
    faults: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["estops_engaged"] = list(self.estops_engaged)
        d["faults"] = list(self.faults)
        return d


def spot_preflight(
    status: SpotStatus,
    *,
    min_battery_percent: float,
    estop_policy: str = "register",
    need_lease_held: bool = True,
    take_lease: bool = False,
) -> list[CheckResult]:
    """The checks, in order: authenticated, time synced, lease (held, or for ``spot check``
    available to acquire or take), not E-Stopped, an E-Stop endpoint (or ours to register),
    no power or robot fault, battery above ``min_battery_percent``."""
    s = status
    out = [
        CheckResult(
            "authenticated",
            s.authenticated,
            f"authenticated to {s.address}" + (f" (robot {s.serial})" if s.serial else "")
            if s.authenticated
            else f"not authenticated to {s.address}",
        ),
        CheckResult(
            "time_sync",
            s.time_synced,
            (
                f"time synced (skew {s.clock_skew_s:+.3f} s, "
                f"round trip {1e3 * (s.round_trip_s or 0):.1f} ms)"
                if s.time_synced and s.clock_skew_s is not None
                else "time synced"
                if s.time_synced
                else "no time sync with the robot: trajectory end times would be wrong"
            ),
        ),
    ]
    if need_lease_held:
        out.append(
            CheckResult(
                "lease",
                s.lease_held,
                "body lease held"
                if s.lease_held
                else f"body lease not held (owner: {s.lease_owner or 'nobody'}): acquire it, "
                "or take it with take_lease: true / --take-lease",
            )
        )
    else:
        free = s.lease_owner is None or s.lease_held or take_lease
        out.append(
            CheckResult(
                "lease",
                free,
                f"body lease available (owner: {s.lease_owner or 'nobody'}"
                + (", will be taken)" if take_lease and s.lease_owner else ")")
                if free
                else f"body lease held by {s.lease_owner}: release it on the tablet, or take it "
                "with --take-lease",
            )
        )
    out.append(
        CheckResult(
            "estop",
            not s.estops_engaged,
            "not E-Stopped"
            if not s.estops_engaged
            else f"E-Stopped ({', '.join(s.estops_engaged)}): release the E-Stop",
        )
    )
    endpoint_ok = s.estop_endpoint_active or estop_policy == "register"
    out.append(
        CheckResult(
            "estop_endpoint",
            endpoint_ok,
            "an E-Stop endpoint is checking in"
            if s.estop_endpoint_active
            else "no E-Stop endpoint active; culvert-vision registers its own"
            if endpoint_ok
            else "no E-Stop endpoint active and the profile says estop: require-external: "
            "start the tablet's or a remote's E-Stop",
        )
    )
    out.append(
        CheckResult(
            "faults",
            not s.faults and s.motor_power != "error",
            f"no robot faults (motor power {s.motor_power})"
            if not s.faults and s.motor_power != "error"
            else f"robot faults: {'; '.join(s.faults) or 'motor power error'}",
        )
    )
    out.append(check_battery(s.battery_percent, min_battery_percent))
    return out


def first_failure(checks: list[CheckResult]) -> CheckResult | None:
    return next((c for c in checks if not c.ok), None)
