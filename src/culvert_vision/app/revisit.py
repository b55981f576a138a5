"""``inspect --revisit RUN_DIR``: the earlier run folder read into a
:class:`~culvert_vision.mission.revisit.RevisitPlan`, refused (a user error, before anything
connects or moves) when it is unreadable, of another culvert, or flown with another rig.

A known defect is a Confirmed or Partially Confirmed finding with a wall patch and a close-up;
its kind and last measurement come from the run's ``condition.json`` when the report wrote
one, and the close-up kept is the one the measurement used (else the first)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from culvert_vision.errors import InputError, UserError
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.mission.records import Extent
from culvert_vision.mission.revisit import KnownDefect, Pace, ReferenceFrame, RevisitPlan
from culvert_vision.runfolder import POSITIVE_LABELS, read_run, rig_to_json

#: How much a known defect's measured patch is widened each side for its new close-up.
GROWTH_MARGIN = 0.25
#: A close-up stop beyond the settle: camera-2's capture, the gimbal's settle, the gait's
#: stop and start (s), for the revisit agenda's forecast.
STOP_OVERHEAD_S = 1.5
#: condition.json measurement keys carried as a known defect's last measurement.
MEASURED_KEYS = (
    "width_mm", "width_unc_mm", "width_below_mm", "length_mm", "length_unc_mm", "area_m2",
    "area_unc_m2", "along_mm", "around_mm", "size_unc_mm", "gsd_mm",
)  # fmt: skip


def _rig_differences(a: Rig, b: Rig) -> list[str]:
    ja, jb = rig_to_json(a), rig_to_json(b)
    out = []
    for key in sorted(set(ja) | set(jb)):
        if key in ("schema", "name", "source", "note"):
            continue
        if ja.get(key) != jb.get(key):
            out.append(key)
    return out


def _condition(run_dir: Path) -> dict[str, dict[str, Any]]:
    p = run_dir / "condition.json"
    if not p.is_file():
        return {}
    try:
        doc = json.loads(p.read_text())
        return {str(c["finding"]): c for c in doc.get("findings", [])}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _reference_frames(journal: list[dict[str, Any]]) -> tuple[ReferenceFrame, ...]:
    fits: dict[int, dict[str, Any]] = {}
    frames: dict[int, dict[str, Any]] = {}
    for e in journal:
        ev = e.get("event") or {}
        if e.get("event_type") == "FrameCaptured":
            frames[int(ev["frame"]["waypoint"])] = ev["frame"]
        elif e.get("event_type") == "Analysed":
            fits[int(ev["waypoint"])] = ev["fit"]
    out = []
    for k, f in sorted(frames.items()):
        fit = fits.get(k)
        if fit is None:
            continue
        T = tuple(tuple(float(v) for v in row) for row in f["T_S_C1"])
        out.append(
            ReferenceFrame(
                k,
                float(f["x_m"]),
                str(f["path"]),
                int(f["width"]),
                int(f["height"]),
                T,
                float(fit["radius_m"]),
                float(fit["center_y_m"]),
                float(fit["center_z_m"]),
            )
        )
    return tuple(out)


def _measured_extent(m: dict[str, Any]) -> Extent | None:
    """The patch the earlier close-up's measurement outlined, widened by GROWTH_MARGIN each
    side (the defect may have grown): tighter than the proposal's patch seen from metres away,
    so the new close-up is measured in a window centred on the defect."""
    keys = ("x_min_m", "x_max_m", "angle_start_rad", "angle_end_rad")
    if not m.get("found") or not all(isinstance(m.get(k), int | float) for k in keys):
        return None
    x0, x1, a0, a1 = (float(m[k]) for k in keys)
    dx = max(0.05, GROWTH_MARGIN * (x1 - x0))
    da = max(math.radians(5.0), GROWTH_MARGIN * (a1 - a0))
    return Extent(
        x0 - dx, x1 + dx, (a0 - da) % (2 * math.pi), (a0 - da) % (2 * math.pi) + (a1 - a0) + 2 * da
    )


def _known(f: Any, cond: dict[str, Any] | None) -> KnownDefect | None:
    if f.label not in POSITIVE_LABELS or f.extent is None or not f.closeups:
        return None
    m = (cond or {}).get("measurement") or {}
    used = m.get("closeup")
    c = next((c for c in f.closeups if c.path == used), f.closeups[0])
    if c.pan_deg is None or c.tilt_deg is None or c.x_m is None:
        return None
    e = _measured_extent(m) or Extent(
        f.extent.x_min_m, f.extent.x_max_m, f.extent.angle_start_rad, f.extent.angle_end_rad
    )
    center = f.center_S or (0.5 * (e.x_min_m + e.x_max_m), 0.0, 0.0)
    return KnownDefect(
        previous_finding=f.id,
        kind=(cond or {}).get("kind"),
        label=f.label,
        rationale=f.rationale,
        extent=e,
        center_S=(float(center[0]), float(center[1]), float(center[2])),
        clock_h=f.clock,
        pan_rad=math.radians(c.pan_deg),
        tilt_rad=math.radians(c.tilt_deg),
        x_m=float(c.x_m),
        closeup=c.path,
        measurement={k: m.get(k) for k in MEASURED_KEYS if isinstance(m.get(k), int | float)},
        condition_state=(cond or {}).get("cs"),
        box=tuple(float(v) for v in f.box),  # type: ignore[arg-type]
    )


def _distinct(known: list[KnownDefect]) -> tuple[KnownDefect, ...]:
    """One known defect per wall patch: an earlier run that found the same defect from two
    waypoints (a patch mostly inside the other's) keeps the confirmed, larger one."""
    rank = {"Confirmed": 0, "Partially Confirmed": 1}
    order = sorted(known, key=lambda k: (rank.get(k.label or "", 2), -_area(k)))
    kept: list[KnownDefect] = []
    for k in order:
        pk = WallPatch.of_extent(k.extent)
        if all(max(patch_overlap(pk, WallPatch.of_extent(o.extent))) < 0.5 for o in kept):
            kept.append(k)
    return tuple(sorted(kept, key=lambda k: k.x_m))


def _area(k: KnownDefect) -> float:
    e = k.extent
    return (e.x_max_m - e.x_min_m) * (e.angle_end_rad - e.angle_start_rad)


def load_revisit_plan(
    run_dir: str | Path,
    rig: Rig,
    culvert: str | None,
    *,
    tracks: dict[str, str] | None = None,
    label: str = "",
    new_stop_lag: int = 1,
    paced: bool = True,
) -> RevisitPlan:
    """The known defects of the earlier run ``run_dir``; a :class:`UserError` when it cannot
    be revisited by this mission (unreadable, another culvert, another rig). ``tracks``
    (finding id -> archive track key) keeps only the findings of open tracks, named so."""
    d = Path(run_dir).resolve()
    try:
        run = read_run(d)
    except UserError as exc:
        raise InputError(f"--revisit {run_dir}: cannot read the earlier run: {exc}") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"--revisit {run_dir}: the earlier run is unreadable: {exc}") from None
    earlier = run.scene
    if culvert is not None and earlier is not None and earlier != culvert:
        raise InputError(
            f"--revisit {run_dir}: the earlier run inspected culvert {earlier!r}, this mission "
            f"inspects {culvert!r}; revisit a run of the same culvert"
        )
    if run.rig_note is None:
        diff = _rig_differences(run.rig, rig)
        if diff:
            raise InputError(
                f"--revisit {run_dir}: the earlier run flew another rig (differs in "
                f"{', '.join(diff)}); close-ups are compared viewpoint for viewpoint, so fly "
                "the same rig (--rig, --camera-scale) or inspect afresh"
            )
    cond = _condition(d)
    known = _distinct(
        [k for f in run.findings.findings if (k := _known(f, cond.get(f.id))) is not None]
    )
    if tracks is not None:
        known = tuple(
            dataclasses.replace(k, track=tracks[k.previous_finding])
            for k in known
            if k.previous_finding in tracks
        )
    if not known:
        raise InputError(
            f"--revisit {run_dir}: the earlier run has no confirmed finding with a close-up "
            "to revisit; inspect afresh"
        )
    started = run.started()
    return RevisitPlan(
        source=str(d),
        source_mission=run.mission_id,
        source_date="" if started is None else started.strftime("%Y-%m-%d %H:%M UTC"),
        culvert=earlier,
        known=known,
        frames=_reference_frames(run.journal),
        label=label or f"run {run.mission_id}",
        new_stop_lag=new_stop_lag,
        # a close-up stop: the settle, camera-2's capture and the gait's stop and start
        pace=Pace(rig.base_speed_m_s, rig.settle_s + STOP_OVERHEAD_S) if paced else None,
    )
