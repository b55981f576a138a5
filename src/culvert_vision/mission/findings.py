"""``findings.json`` from the controller's state (pure; the runner writes it through
:func:`culvert_vision.runfolder.write_findings`, which validates it first).

One finding per primary ROI, built in stages: its close-ups, its warnings (why it was not
assessed, what was repaired or clamped), its viewpoint and provenance; then the summary."""

from __future__ import annotations

import math
from typing import Any

from culvert_vision.geometry.culvert import format_clock
from culvert_vision.mission.controller import MissionState
from culvert_vision.mission.records import CaptureRecord, RoiRecord, TileRecord, ViewpointRecord
from culvert_vision.runfolder.layout import FINDINGS_SCHEMA


def _num(v: float | None) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return float(v)


def _captures(state: MissionState, r: RoiRecord) -> list[CaptureRecord]:
    """The close-ups taken of the ROI, in stop order."""
    return [c for s in state.stops_for(r.id) if (c := state.captures.get(s.id)) is not None]


def _closeup_json(c: CaptureRecord) -> dict[str, Any]:
    return {
        "path": c.path,
        "sha256": c.sha256,
        "pan_deg": math.degrees(c.pan_rad),
        "tilt_deg": math.degrees(c.tilt_rad),
        "x_m": c.x_m,
    }


def _warnings(
    state: MissionState, r: RoiRecord, captures: list[CaptureRecord], status: str
) -> list[str]:
    """What a reader of the finding must know: repairs, the fallback, clamps, and why it was
    not assessed."""
    prop = state.proposals.get(r.waypoint)
    a = state.assessments.get(r.id)
    vp = state.viewpoint(r.id)
    warnings = list(r.hypothesis.warnings) + list(r.warnings)
    if prop is not None and prop.role == "fallback":
        first = state.proposal_attempts.get(r.waypoint, ())
        why = next(
            (f"{p.failure_kind}: {p.failure_message}" for p in first if not p.ok),
            "VLM disabled",
        )
        warnings.append(f"proposed by the offline fallback ({why})")
    for c in captures:
        warnings += list(c.warnings)
    if vp is not None and not vp.feasible:
        warnings.append(f"viewpoint infeasible: {vp.reason}")
    if vp is not None and vp.tiles:
        warnings += _tile_warnings(vp)
    if a is None:
        if not r.placed:
            warnings.append("not assessed: the ROI could not be placed on the wall")
        elif vp is not None and not vp.feasible:
            warnings.append("not assessed: no close-up")
        elif status != "completed":
            warnings.append("not assessed: mission interrupted")
    elif not a.ok:
        warnings.append(f"assessment failed ({a.failure_kind}): {a.failure_message}")
    return warnings


#: Share of a tiled ROI's patch under which the finding says what stays uncovered and why.
TILE_COVER_GOAL = 0.9


def _tile_warnings(vp: ViewpointRecord) -> list[str]:
    """How much of a tiled ROI's patch its close-ups cover and, per tile that covers nothing,
    why (gimbal limit, occlusion, range, tile limit)."""
    share = vp.covered_share or 0.0
    n_ok = sum(1 for t in vp.tiles if t.feasible)
    out = [f"tiled: {n_ok} of {len(vp.tiles)} tiles imaged, {share:.0%} of the patch covered"]
    if share < TILE_COVER_GOAL:
        out += [f"tile {t.id} not imaged: {t.reason}" for t in vp.tiles if not t.feasible]
    return out


def _tile_json(t: TileRecord) -> dict[str, Any]:
    e = t.extent
    return {
        "id": t.id,
        "feasible": t.feasible,
        "reason": t.reason,
        "pan_deg": _num(math.degrees(t.pan_rad)),
        "tilt_deg": _num(math.degrees(t.tilt_rad)),
        "x_m": _num(t.x_m),
        "extent": {
            "x_min_m": e.x_min_m,
            "x_max_m": e.x_max_m,
            "angle_start_rad": e.angle_start_rad,
            "angle_end_rad": e.angle_end_rad,
        },
        "covered_share": t.covered_share,
    }


def _viewpoint_json(vp: ViewpointRecord | None) -> dict[str, Any] | None:
    if vp is None:
        return None
    out: dict[str, Any] = {
        "feasible": vp.feasible,
        "reason": vp.reason,
        "pan_deg": math.degrees(vp.pan_rad),
        "tilt_deg": math.degrees(vp.tilt_rad),
        "x_m": vp.x_m,
        "cost": _num(vp.cost),
        "terms": {k: _num(v) for k, v in vp.terms.items()},
    }
    if vp.tiles:
        out["tiles"] = [_tile_json(t) for t in vp.tiles]
        out["covered_share"] = _num(vp.covered_share)
    return out


def _finding(
    state: MissionState, r: RoiRecord, merged_from: list[str], status: str
) -> dict[str, Any]:
    h = r.hypothesis
    prop = state.proposals.get(r.waypoint)
    frame = state.frames.get(r.waypoint)
    a = state.assessments.get(r.id)
    captures = _captures(state, r)
    ext = r.extent
    return {
        "id": r.id,
        "x_m": None if r.center_S is None else r.center_S[0],
        "clock": r.clock_h,
        "clock_label": None if r.clock_h is None else format_clock(r.clock_h),
        "label": None if a is None else a.label,
        "description": "" if a is None else a.description,
        "waypoint": r.waypoint,
        "frame": None if frame is None else frame.path,
        "box": list(h.box),
        "rationale": h.rationale,
        "confidence": h.confidence,
        "follow_up_probability": h.follow_up_probability,
        "center_S": None if r.center_S is None else list(r.center_S),
        "extent": None
        if ext is None
        else {
            "x_min_m": ext.x_min_m,
            "x_max_m": ext.x_max_m,
            "angle_start_rad": ext.angle_start_rad,
            "angle_end_rad": ext.angle_end_rad,
        },
        "size_m": None if r.size_m is None else list(r.size_m),
        "closeups": [_closeup_json(c) for c in captures],
        "viewpoint": _viewpoint_json(state.viewpoint(r.id)),
        "provenance": {
            "proposal": None
            if prop is None
            else {"backend": prop.backend, "model": prop.model, "prompt": prop.prompt},
            "assessment": None
            if a is None
            else {"backend": a.backend, "model": a.model, "prompt": a.prompt},
        },
        "merged_from": sorted(merged_from),
        "warnings": _warnings(state, r, captures, status),
    }


def _summary(
    state: MissionState, n_findings: int, status: str, sim_time_s: float, wall_time_s: float
) -> dict[str, Any]:
    xs = [f.x_m for f in state.frames.values()]
    return {
        "status": status,
        "waypoints": len(state.frames),
        "waypoints_planned": state.n_waypoints,
        "length_covered_m": max([max(xs, default=0.0)] + [c.x_m for c in state.captures.values()]),
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "rois": len(state.rois),
        "findings": n_findings,
        "merged": len(state.merged_into),
        "closeups": len(state.captures),
        "assessed": sum(1 for a in state.assessments.values() if a.ok),
        "warnings": list(state.warnings),
    }


def build_findings(
    state: MissionState,
    *,
    mission_id: str,
    scene: str | None,
    status: str,
    sim_time_s: float,
    wall_time_s: float,
    extra_summary: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One finding per primary ROI (ROIs seen again later are listed in ``merged_from``)."""
    merged_from: dict[str, list[str]] = {}
    for later, primary in state.merged_into.items():
        merged_from.setdefault(primary, []).append(later)
    findings = [
        _finding(state, r, merged_from.get(r.id, []), status)
        for r in sorted(state.primary_rois(), key=lambda r: (r.waypoint, r.index))
    ]
    summary = _summary(state, len(findings), status, sim_time_s, wall_time_s)
    if extra_summary:
        summary.update(extra_summary)
    return {
        "schema": FINDINGS_SCHEMA,
        "mission_id": mission_id,
        "scene": scene,
        "findings": findings,
        "summary": summary,
    }
