"""The pre-flight step: before the robot moves, every configured backend is asked whether it
can work. A backend answers through an optional ``preflight() -> list[CheckResult]`` method
(devices, proposers, assessors); one without it is taken as ready. The first failure ends the
mission with a :class:`~culvert_vision.errors.PreflightError` (exit code 2) naming it.

Adding a check: give the backend a ``preflight()`` method (it must not move anything), or, for
a check of the robot as a whole (lease, battery, disk space, intrinsics), add a function
``(Mission) -> list[CheckResult]`` to :data:`MISSION_CHECKS`.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

from culvert_vision.app.profile import ROLES
from culvert_vision.core.ports import CheckResult
from culvert_vision.errors import PreflightError
from culvert_vision.runfolder import Entry

if TYPE_CHECKING:
    from culvert_vision.app.launch import Mission

#: Free space a run folder needs at the least, whatever the estimate says.
MIN_FREE_DISK_BYTES = 200 * 1024 * 1024
#: Bytes per pixel of a stored image, measured on culvert-110 run folders (PNG level 1: colour
#: ~1.6 B/px of 3, depth ~0.9 B/px of 2) with a margin; close-ups per waypoint as planned there
#: (8 since large ROIs are tiled: the smoke mission takes 7 a waypoint).
PNG_BYTES_PER_PX = {"rgb": 2.0, "depth": 1.2}
CLOSEUPS_PER_WAYPOINT = 8.0
DISK_MARGIN = 1.5


def estimate_run_bytes(n_waypoints: int, camera1_px: int, camera2_px: int) -> int:
    """What a run folder of ``n_waypoints`` will take on disk: a colour frame and its depth
    per waypoint, the close-ups, times a margin (pure)."""
    frame = camera1_px * (PNG_BYTES_PER_PX["rgb"] + PNG_BYTES_PER_PX["depth"])
    closeups = CLOSEUPS_PER_WAYPOINT * camera2_px * PNG_BYTES_PER_PX["rgb"]
    return int(DISK_MARGIN * n_waypoints * (frame + closeups))


def ask(name: str, obj: Any) -> list[CheckResult]:
    """``obj.preflight()`` if it has one (checks named under ``name``); a crash in a check is
    a failed check naming the exception, never an unchecked pass."""
    check = getattr(obj, "preflight", None)
    if check is None:
        return []
    try:
        results = list(check())
    except Exception as exc:  # a check that cannot run has not passed
        return [CheckResult(name, False, f"the check itself failed: {type(exc).__name__}: {exc}")]
    return [
        r if r.name.startswith(name) else CheckResult(f"{name}.{r.name}", r.ok, r.detail)
        for r in results
    ]


def backend_checks(mission: Mission) -> list[CheckResult]:
    """Each device of the robot, then the proposer and the assessor."""
    out: list[CheckResult] = []
    for role in ROLES:
        out += ask(f"device.{role}", getattr(mission.runner.robot, role))
    out += ask("vlm.proposer", mission.runner.proposer)
    out += ask("vlm.assessor", mission.runner.assessor)
    return out


def disk_space(mission: Mission) -> list[CheckResult]:
    """The run folder's disk has room for the mission's estimated size."""
    runner = mission.runner
    rig = runner.rig
    need = max(
        MIN_FREE_DISK_BYTES,
        estimate_run_bytes(
            len(runner.config.waypoints_m),
            rig.camera1.width * rig.camera1.height,
            rig.camera2.width * rig.camera2.height,
        ),
    )
    free = shutil.disk_usage(runner.run_dir).free
    ok = free >= need
    detail = f"{free / 2**20:.0f} MiB free at {runner.run_dir}, {need / 2**20:.0f} MiB needed"
    if not ok:
        detail += ": free space, or write the run elsewhere with --out"
    return [CheckResult("disk_space", ok, detail)]


def battery(mission: Mission) -> list[CheckResult]:
    """Charge at or above the profile's ``min_battery_percent`` (when it sets one)."""
    from culvert_vision.mission.hardware import BatteryReporting
    from culvert_vision.robots.safety import check_battery

    need = mission.profile.safety.min_battery_percent
    if need is None:
        return []
    base = mission.runner.robot.base
    level = base.battery_percent() if isinstance(base, BatteryReporting) else None
    r = check_battery(level, need)
    return [CheckResult(r.name, r.ok, r.detail)]


#: Checks of the mission as a whole, run after the backends' own, in this order.
MISSION_CHECKS: tuple[Callable[[Mission], list[CheckResult]], ...] = (
    backend_checks,
    battery,
    disk_space,
)


def first_failure(results: Iterable[CheckResult]) -> CheckResult | None:
    return next((r for r in results if not r.ok), None)


def run_preflight(mission: Mission) -> list[CheckResult]:
    """Run every check, journal them, and raise :class:`PreflightError` on the first failure
    (after journaling it). The robot is connected but has not moved."""
    results: list[CheckResult] = []
    for check in MISSION_CHECKS:
        results += check(mission)
        if first_failure(results) is not None:
            break  # later checks may need what failed (a key, a link)
    runner = mission.runner
    failed = first_failure(results)
    if runner.journal is not None:
        runner.journal.append(
            Entry.PREFLIGHT,
            runner.now(),
            ok=failed is None,
            checks=[{"name": r.name, "ok": r.ok, "detail": r.detail} for r in results],
        )
    if failed is not None:
        raise PreflightError(failed.name, failed.detail)
    return results


__all__ = [
    "MISSION_CHECKS",
    "ask",
    "backend_checks",
    "battery",
    "disk_space",
    "estimate_run_bytes",
    "run_preflight",
]
