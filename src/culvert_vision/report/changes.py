"""What changed since the earlier inspection, from a revisit's close-ups: ``changes.json``,
its scoring against the simulator's aged truth, and the rows of the report's table.

Each known defect is re-measured with the condition measurement on the close-up taken from
its earlier viewpoint (in the registered frame) and compared with its earlier measurement:

* ``not_revisited``: no close-up of it in this run (infeasible, mission ended), with why;
* ``repaired``: imaged where it was (and searched around), the assessor does not confirm it
  or the measurement finds no outline;
* ``grown`` / ``shrunk``: a width (cracks, joints) that changed by more than
  ``max(2 sigma, WIDTH_MIN_MM)``, a length by more than ``max(2 sigma, LENGTH_MIN_MM)``, or an
  area by more than 2 sigma and ``AREA_MIN_REL`` of it;
* ``stable``: otherwise.

Findings of this run that are not a known defect (nor merged into one) and are confirmed are
``new``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from culvert_vision.core.defects import OM_KINDS, WIDTH_KINDS
from culvert_vision.geometry.wallpatch import WallPatch, patch_overlap
from culvert_vision.runfolder import POSITIVE_LABELS, read_run
from culvert_vision.runfolder.changes import CHANGES_JSON, CHANGES_SCHEMA, write_changes

WIDTH_MIN_MM = 0.2
LENGTH_MIN_MM = 100.0
AREA_MIN_REL = 0.25
#: The proportional part of each measurement's uncertainty (condition/measure.py's
#: width_rel_uncertainty, the length's 10 %, size_rel_uncertainty).
REL_UNC = {"width_mm": 0.15, "length_mm": 0.10, "area_m2": 0.10}
REPEAT_PX = 0.25
JOINT_MIN_REL = 0.10
#: Largest shift (share of the frame) between a pair's close-ups still read as one viewpoint.
MAX_PAIR_SHIFT = 0.04


def _condition_of(run_dir: Path, *, fresh: bool) -> dict[str, dict[str, Any]]:
    """finding id -> its condition coding (condition.json, or measured now)."""
    p = run_dir / "condition.json"
    if not fresh and p.is_file():
        doc = json.loads(p.read_text())
    else:
        from culvert_vision.condition.run import assess_run

        doc = assess_run(run_dir).to_json()
    return {str(c["finding"]): c for c in doc.get("findings", [])}


def _measured(c: dict[str, Any] | None) -> dict[str, Any] | None:
    if c is None:
        return None
    m = c.get("measurement") or {}
    return {
        "width_mm": m.get("width_mm"),
        "width_unc_mm": m.get("width_unc_mm"),
        "length_mm": m.get("length_mm"),
        "length_unc_mm": m.get("length_unc_mm"),
        "area_m2": m.get("area_m2") if m.get("found", True) else None,
        "area_unc_m2": m.get("area_unc_m2"),
        "gsd_mm": m.get("gsd_mm"),
        "condition_state": c.get("cs"),
        "closeup": m.get("closeup"),
        "truncated": m.get("truncated"),
    }


def _delta(b: dict[str, Any], a: dict[str, Any], q: str, unc_key: str) -> dict[str, Any] | None:
    """after - before of quantity ``q`` with the uncertainty of a change measured twice by
    one method from one viewpoint: the proportional (calibration) part of each figure's
    uncertainty is common to both and scales the change; the rest is independent. A width's
    independent part is REPEAT_PX of a pixel (its half-pixel is mostly blur, common too)."""
    if b.get(q) is None or a.get(q) is None:
        return None
    vb, va = float(b[q]), float(a[q])
    d = va - vb
    rel_u = REL_UNC[q]
    if q == "width_mm":
        gsd = float(a.get("gsd_mm") or b.get("gsd_mm") or 0.0)
        indep = [REPEAT_PX * gsd] * 2
    else:
        indep = [max(float(m.get(unc_key) or 0.0) - rel_u * v, 0.0) for m, v in ((b, vb), (a, va))]
    u = math.sqrt((rel_u * d) ** 2 + indep[0] ** 2 + indep[1] ** 2)
    rel = d / vb if vb > 0 else None
    return {"quantity": q, "change": d, "unc": u, "relative": rel}


def _region_delta(before: dict[str, Any], rc: Any) -> dict[str, Any]:
    """The area delta of a region change read off the aligned pair (its proportional part
    of the uncertainty, the calibration's, scales the change)."""
    d = float(rc.net_m2)
    u = math.sqrt((REL_UNC["area_m2"] * d) ** 2 + float(rc.unc_m2) ** 2)
    vb = before.get("area_m2")
    rel = d / float(vb) if vb else None
    return {"quantity": "area_m2", "change": d, "unc": u, "relative": rel}


def _only_a_bound(change: float, before: dict[str, Any], after: dict[str, Any]) -> str | None:
    """Why a change of two outlines measured each on its own says nothing (None: it does): a
    loss where only the after outline runs off its close-up (a lower bound), or a gain where
    only the before one does."""
    tb, ta = bool(before.get("truncated")), bool(after.get("truncated"))
    if change < 0 and ta and not tb:
        return "not comparable: the after outline runs off its close-up (a lower bound)"
    if change > 0 and tb and not ta:
        return "not comparable: the before outline runs off its close-up (a lower bound)"
    return None


def classify(
    kind: str | None, before: dict[str, Any], after: dict[str, Any], region: Any = None
) -> tuple[str, list[dict[str, Any]], str]:
    """(status, deltas, rule) of one known defect measured before and after; ``region``
    (a :class:`culvert_vision.condition.change.RegionChange`): the area's change as read off
    the aligned pair of close-ups, in place of the difference of the two outlines."""
    deltas = [
        d
        for d in (
            _delta(before, after, "width_mm", "width_unc_mm"),
            _delta(before, after, "length_mm", "length_unc_mm"),
            None if region is not None else _delta(before, after, "area_m2", "area_unc_m2"),
            None if region is None else _region_delta(before, region),
        )
        if d is not None
    ]
    by_q = {d["quantity"]: d for d in deltas}
    if kind in OM_KINDS:
        return "stable", deltas, "O&M observation (debris, ice): re-imaged, not measured for change"
    if kind in WIDTH_KINDS and "width_mm" in by_q:
        d = by_q["width_mm"]
        if kind == "cracking":
            lim = max(2.0 * d["unc"], WIDTH_MIN_MM)
            rule = f"width change beyond max(2 sigma, {WIDTH_MIN_MM} mm) = {lim:.2f} mm"
        else:  # a joint's gap is tens of mm, outlined to a pixel or two at each end
            lim = max(2.0 * d["unc"], WIDTH_MIN_MM, JOINT_MIN_REL * float(before["width_mm"]))
            rule = f"gap change beyond max(2 sigma, {JOINT_MIN_REL:.0%} of the gap) = {lim:.1f} mm"
        bound = _only_a_bound(d["change"], before, after) if kind != "cracking" else None
        if bound:
            return "stable", deltas, bound
        if d["change"] > lim:
            return "grown", deltas, rule
        if d["change"] < -lim:
            return "shrunk", deltas, rule
        dl = by_q.get("length_mm")
        if dl is not None and dl["change"] > max(2.0 * dl["unc"], LENGTH_MIN_MM):
            return "grown", deltas, f"length grew beyond max(2 sigma, {LENGTH_MIN_MM:.0f} mm)"
        return "stable", deltas, rule
    if "area_m2" in by_q:
        d = by_q["area_m2"]
        rel = d["relative"] or 0.0
        rule = f"area change beyond 2 sigma and {AREA_MIN_REL:.0%} of the area"
        if region is not None:
            rule += " (read off the aligned pair of close-ups)"
        elif bound := _only_a_bound(d["change"], before, after):
            return "stable", deltas, bound
        if d["change"] > 2.0 * d["unc"] and rel > AREA_MIN_REL:
            return "grown", deltas, rule
        if d["change"] < -2.0 * d["unc"] and rel < -AREA_MIN_REL:
            return "shrunk", deltas, rule
        return "stable", deltas, rule
    return "stable", deltas, "re-imaged and confirmed; no measurement to compare"


def _patch_mask(wm: Any, e: dict[str, float]) -> Any:
    """The pixels (H, W) of wall map ``wm`` inside the extent ``e`` (angles wrap)."""
    import numpy as np

    span = (e["angle_end_rad"] - e["angle_start_rad"]) % (2 * math.pi) or 2 * math.pi
    da = np.mod(wm.angle_rad - e["angle_start_rad"], 2 * math.pi)
    return wm.valid & (wm.x_m >= e["x_min_m"]) & (wm.x_m <= e["x_max_m"]) & (da <= span)


def _pair_measurer(run: Any, earlier: Any | None) -> Any:
    """f(known defect, finding, kind) -> (before, after, region change) measured on the pair
    of close-ups: the earlier one (the known defect's, in the earlier run) and this run's,
    both from one viewpoint, the same patch (the known defect's measured outline) framing the
    same window in each. Cracks and joints are re-measured in that window on both; a region's
    change is read off the aligned pair itself (:func:`culvert_vision.condition.change.
    region_change`). A missing side is None."""
    from culvert_vision.condition.config import load_condition_config
    from culvert_vision.condition.measure import OUTLINE_OF_KIND
    from culvert_vision.condition.run import (
        DEFAULT_CONDITION_CONFIG,
        _fits,
        _measure,
    )

    spec = load_condition_config(DEFAULT_CONDITION_CONFIG).measurement
    fits = _fits(run.journal)
    fits_e = {} if earlier is None else _fits(earlier.journal)
    closeups_e = (
        {}
        if earlier is None
        else {c.path: (g, c) for g in earlier.findings.findings for c in g.closeups}
    )

    def centre(e: Any) -> tuple[float, float]:
        return (0.5 * (e.x_min_m + e.x_max_m), 0.5 * (e.angle_start_rad + e.angle_end_rad))

    def measure(r: Any, fs: Any, f: Any, kind: str | None) -> Any:
        m = _measure(r, f, kind, r.rig, fs, None, spec, [], seed_xa=centre(f.extent))
        return None if m is None else dict(m.to_json())

    def pair(
        kd: dict[str, Any], f: Any, kind: str | None, stop_id: str | None = None
    ) -> tuple[Any, Any, Any]:
        e = f.extent
        if e is None or kind is None:
            return None, None, None
        # This run's close-up is the stop where the check found the earlier wall (a search
        # stop when the expected one missed it).
        mine = [c for c in f.closeups if Path(c.path).stem == stop_id] or f.closeups[:1]
        after_f = SimpleNamespace(
            id=f.id, extent=e, closeups=mine, waypoint=f.waypoint, viewpoint=None
        )
        hit = closeups_e.get(kd.get("closeup") or "")
        if hit is None or not kd.get("extent"):
            return None, measure(run, fits, f, kind), None
        g, c = hit
        before_f = SimpleNamespace(
            id=g.id,
            extent=SimpleNamespace(**kd["extent"]),
            closeups=[c],
            waypoint=g.waypoint,
            viewpoint=None,
        )
        outline = OUTLINE_OF_KIND.get(kind)
        if outline is None:
            return None, None, None
        # A search stop's close-up is another viewpoint: no pair to difference.
        same_view = mine[0].path.endswith("-S.png")
        if outline not in ("crack", "joint") and same_view:
            rc = _region_pair(earlier, fits_e, before_f, run, after_f, outline, kd)
            if rc is not None:
                return None, None, rc
        # Each outlined on its own, in the window the same patch frames in each close-up.
        return measure(earlier, fits_e, before_f, kind), measure(run, fits, after_f, kind), None

    return pair


def _region_pair(
    earlier: Any, fits_e: Any, before_f: Any, run: Any, after_f: Any, outline: str, kd: Any
) -> Any:
    """The region change of a known defect on its pair of close-ups (None: not measurable)."""
    from culvert_vision.condition.change import region_change
    from culvert_vision.condition.segment import linear_block_mean
    from culvert_vision.config.inputs import load_rgb
    from culvert_vision.errors import InputError

    circle = fits_e.get(before_f.waypoint) or next(iter(fits_e.values()), None)
    if circle is None:
        return None
    from culvert_vision.condition.run import measurement_view

    best = measurement_view(earlier, before_f, earlier.rig, circle)
    pa = run.resolve(after_f.closeups[0].path) if after_f.closeups else None
    pb = earlier.resolve(before_f.closeups[0].path)
    if best is None or pa is None or pb is None:
        return None
    _, view, (u0, v0, u1, v1) = best
    try:
        rb, ra = load_rgb(pb, "close-up"), load_rgb(pa, "close-up")
    except InputError:
        return None
    if rb.shape != ra.shape:
        return None
    from culvert_vision.condition.measure import _gsd_at_centre

    gsd0 = _gsd_at_centre(view, (u0, v0, u1, v1))
    if not math.isfinite(gsd0):
        return None
    # One block size for both (regions are read at about 1.5 mm per pixel).
    q = max(1, int(1.5 / max(gsd0, 1e-6)))
    lb = linear_block_mean(rb[v0:v1, u0:u1], q)
    la = linear_block_mean(ra[v0:v1, u0:u1], q)
    wm = view.wall_map((u0, v0, u0 + lb.shape[1] * q, v0 + lb.shape[0] * q), stride=q)
    area = wm.area_m2 * wm.valid
    rc = region_change(lb, la, outline, 5.0 / (gsd0 * q), area, _patch_mask(wm, kd["extent"]))
    H, W = rb.shape[:2]  # the viewpoints' difference, as a share of the whole frame
    if max(abs(rc.shift_px[0]) * q / W, abs(rc.shift_px[1]) * q / H) > MAX_PAIR_SHIFT:
        return None  # the viewpoints differ: parallax, not change, would fill the difference
    return rc


def _registration(journal: list[dict[str, Any]]) -> dict[str, Any] | None:
    regs = [e["event"]["registration"] for e in journal if e.get("event_type") == "Registered"]
    if not regs:
        return None
    r = regs[-1]
    return {
        "offset_m": r["offset_m"],
        "offset_unc_m": r["offset_unc_m"],
        "scale_error": r["scale_error"],
        "scale_unc": r["scale_unc"],
        "method": r["method"],
        "observations": len(r["observations"]),
        "used": r["used"],
    }


def _checks(journal: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for e in journal:
        if e.get("event_type") == "KnownChecked":
            c = e["event"]["check"]
            out.setdefault(c["roi_id"], []).append(c)
    return out


def _known_entry(
    kd: dict[str, Any],
    f: Any,
    cond: dict[str, dict[str, Any]],
    checks: list[dict[str, Any]],
    earlier: dict[str, dict[str, Any]],
    remeasure: Any = None,
) -> dict[str, Any]:
    prev = kd["previous_finding"]
    kind = kd.get("kind") or (earlier.get(prev) or {}).get("kind")
    before = _measured(earlier.get(prev)) or {}
    if not before.get("condition_state"):
        before["condition_state"] = kd.get("condition_state")
    base = {
        "previous_finding": prev,
        "track": kd.get("track"),
        "finding": None if f is None else f.id,
        "kind": kind,
        "x_m": None if f is None else f.x_m,
        "clock": None if f is None else f.clock,
        "before": before,
    }
    if f is None or not f.closeups:
        why = "no close-up: " + (
            "; ".join(f.warnings)
            if f is not None and f.warnings
            else "the mission ended before its stop"
        )
        return {**base, "status": "not_revisited", "rule": "not imaged", "why": why}
    found = [c for c in checks if c["found"]]
    best = max(checks, key=lambda c: c["score"]) if checks else None
    align = (
        None
        if best is None
        else {"shift_px": best["shift_px"], "score": best["score"], "stops_tried": len(checks)}
    )
    c_after = cond.get(f.id)
    stop = None if best is None else best["stop_id"]
    pb, pa, region = (None, None, None) if remeasure is None else remeasure(kd, f, kind, stop)
    if pa is not None:
        c_after = {**(c_after or {}), "measurement": pa}
    after = _measured(c_after) or {}
    if pb is not None:  # the earlier close-up re-measured in the same window as this one's
        before = {**before, **(_measured({"measurement": pb}) or {})}
        before["condition_state"] = (_measured(earlier.get(prev)) or {}).get(
            "condition_state"
        ) or kd.get("condition_state")
    if region is not None and before.get("area_m2") is not None:
        after = {**after, "area_m2": max(float(before["area_m2"]) + region.net_m2, 0.0)}
        after["area_unc_m2"] = _region_delta(before, region)["unc"]
    if f.label not in POSITIVE_LABELS:
        where = "where expected" if found else f"where expected nor {len(checks) - 1} stops around"
        return {
            **base,
            "after": after,
            "status": "repaired",
            "alignment": align,
            "rule": f"imaged ({where}), assessed {f.label or 'not assessed'}: absent",
        }
    status, deltas, rule = classify(kind, before, after, region)
    cs_b, cs_a = before.get("condition_state"), after.get("condition_state")
    moved = f"CS{cs_b} -> CS{cs_a}" if cs_b and cs_a and cs_b != cs_a else None
    return {
        **base,
        "after": after,
        "status": status,
        "deltas": deltas,
        "rule": rule,
        "condition_state_moved": moved,
        "alignment": align,
    }


def build_changes(run_dir: str | Path) -> dict[str, Any]:
    """The ``changes.json`` document of a revisit run (ValueError: not a revisit)."""
    d = Path(run_dir)
    run = read_run(d)
    plan = ((run.mission or {}).get("config") or {}).get("revisit")
    if not plan:
        raise ValueError(f"{d} is not a revisit (no config.revisit in mission.json)")
    source = Path(plan["source"])
    cond = _condition_of(d, fresh=False)
    earlier = _condition_of(source, fresh=False) if source.is_dir() else {}
    by_id = {f.id: f for f in run.findings.findings}
    checks = _checks(run.journal)
    remeasure = _pair_measurer(run, read_run(source) if source.is_dir() else None)
    entries = []
    for kd in plan["known"]:
        rid = "K-" + kd["previous_finding"]
        entries.append(
            _known_entry(kd, by_id.get(rid), cond, checks.get(rid, []), earlier, remeasure)
        )
    for f in run.findings.findings:
        if f.id.startswith("K-") or f.label not in POSITIVE_LABELS:
            continue
        c = cond.get(f.id)
        entries.append(
            {
                "previous_finding": None,
                "finding": f.id,
                "status": "new",
                "kind": None if c is None else c.get("kind"),
                "x_m": f.x_m,
                "clock": f.clock,
                "after": _measured(c),
                "rule": "confirmed here, not a known defect's patch",
            }
        )
    summary: dict[str, int] = {}
    for e in entries:
        summary[e["status"]] = summary.get(e["status"], 0) + 1
    return {
        "schema": CHANGES_SCHEMA,
        "mission_id": run.mission_id,
        "revisited": {
            "source": plan["source"],
            "mission": plan["source_mission"],
            "date": plan["source_date"],
            "culvert": plan.get("culvert"),
            "label": plan.get("label", ""),
        },
        "registration": _registration(run.journal),
        "entries": entries,
        "summary": summary,
    }


def write_run_changes(run_dir: str | Path) -> Path:
    """Build and write ``changes.json`` of a revisit run (validated)."""
    return write_changes(run_dir, build_changes(run_dir))


def is_revisit(run_dir: str | Path) -> bool:
    p = Path(run_dir) / "mission.json"
    try:
        return bool((json.loads(p.read_text()).get("config") or {}).get("revisit"))
    except (OSError, ValueError):
        return False


# -- scoring against the aged truth ----------------------------------------------------------


def _patch(e: Any) -> WallPatch:
    return WallPatch.of_extent(SimpleNamespace(**e) if isinstance(e, dict) else e)


def _match_truth(
    extent: Any, defects: list[dict[str, Any]], shift: float = 0.0, margin_m: float = 0.0
) -> dict[str, Any] | None:
    """The truth defect a finding's extent (shifted by ``shift`` m into the truth's x,
    widened by ``margin_m`` each side) overlaps most, or None."""
    e = {
        "x_min_m": extent.x_min_m + shift - margin_m,
        "x_max_m": extent.x_max_m + shift + margin_m,
        "angle_start_rad": extent.angle_start_rad,
        "angle_end_rad": extent.angle_end_rad,
    }
    pa = _patch(e)
    best, score = None, 0.0
    for d in defects:
        iou, inside = patch_overlap(pa, _patch({k: d[k] for k in e}))
        s = max(iou, inside)
        if s > score:
            best, score = d, s
    return best if score > 0.05 else None


def truth_status(before: dict[str, Any], after: dict[str, Any] | None) -> tuple[str, float | None]:
    """The true change of one defect (same id in both truths) and its true widening (mm)."""
    if after is None:
        return "repaired", None
    wb, wa = before.get("width_mm"), after.get("width_mm")
    if before["kind"] == "cracking" and wb is not None and wa is not None:
        dw = wa - wb
        if dw >= WIDTH_MIN_MM:
            return "grown", dw
        if dw <= -WIDTH_MIN_MM:
            return "shrunk", dw
        dl = (after["x_max_m"] - after["x_min_m"]) - (before["x_max_m"] - before["x_min_m"])
        return ("grown" if dl * 1000 >= LENGTH_MIN_MM else "stable"), dw

    def area(d: dict[str, Any]) -> float:
        return (d["x_max_m"] - d["x_min_m"]) * (d["angle_end_rad"] - d["angle_start_rad"])

    rel = area(after) / area(before) - 1.0
    if rel >= AREA_MIN_REL:
        return "grown", None
    if rel <= -AREA_MIN_REL:
        return "shrunk", None
    return "stable", None


def evaluate_changes(run_dir: str | Path) -> dict[str, Any]:
    """Score a revisit's ``changes.json`` against the earlier and the aged truth.json."""
    d = Path(run_dir)
    doc = json.loads((d / CHANGES_JSON).read_text())
    run = read_run(d)
    earlier = read_run(Path(doc["revisited"]["source"]))
    if run.truth is None or earlier.truth is None:
        raise ValueError("scoring changes needs both runs' truth.json (simulator runs)")
    t_before = {t["id"]: t for t in earlier.truth["defects"]}
    t_after = {t["id"]: t for t in run.truth["defects"]}
    robot = run.truth.get("robot") or {}
    off, se = robot.get("odometry_offset_m", 0.0), robot.get("odometry_scale_error", 0.0)
    prev = {f.id: f for f in earlier.findings.findings}
    rows, right, widening = [], 0, []
    for e in doc["entries"]:
        if e["status"] == "new":
            continue
        f = prev.get(e["previous_finding"])
        t = (
            None
            if f is None or f.extent is None
            else _match_truth(f.extent, list(t_before.values()))
        )
        if t is None:
            rows.append(
                {
                    "previous_finding": e["previous_finding"],
                    "truth": None,
                    "call": e["status"],
                    "true": None,
                    "right": False,
                }
            )
            continue
        true, dw = truth_status(t, t_after.get(t["id"]))
        ok = true == e["status"]
        right += ok
        row = {
            "previous_finding": e["previous_finding"],
            "truth": t["id"],
            "call": e["status"],
            "true": true,
            "right": ok,
        }
        wd = next((x for x in e.get("deltas", []) if x["quantity"] == "width_mm"), None)
        if dw is not None and true == "grown" and wd is not None:
            err = wd["change"] - dw
            row["widening_true_mm"], row["widening_measured_mm"] = dw, wd["change"]
            row["widening_ok"] = abs(err) <= max(0.2, 0.25 * abs(dw))
            widening.append(row)
        rows.append(row)
    new_truth = [t for i, t in t_after.items() if i not in t_before]
    by_id = {f.id: f for f in run.findings.findings}
    found_new = set()
    for e in doc["entries"]:
        f = by_id.get(e["finding"] or "")
        if e["status"] != "new" or f is None or f.extent is None:
            continue
        # This run's odometry into the truth's x: x_true = offset + x / (1 + scale error).
        mid = 0.5 * (f.extent.x_min_m + f.extent.x_max_m)
        # A new finding's patch is its proposal's, seen from metres away: 0.3 m of slack.
        t = _match_truth(f.extent, new_truth, off + mid / (1 + se) - mid, margin_m=0.3)
        if t is not None:
            found_new.add(t["id"])
    reg = doc.get("registration") or {}
    known = [r for r in rows]
    return {
        "known": len(known),
        "calls_right": right,
        "call_accuracy": right / len(known) if known else None,
        "revisited": sum(1 for r in rows if r["call"] != "not_revisited"),
        "rows": rows,
        "offset_true_m": off,
        "offset_found_m": reg.get("offset_m"),
        "offset_error_m": None if not reg else abs(reg["offset_m"] - off),
        "scale_true": se,
        "scale_found": reg.get("scale_error"),
        "widening": widening,
        "new_true": sorted(t["id"] for t in new_truth),
        "new_found": sorted(found_new),
        "new_calls": sum(1 for e in doc["entries"] if e["status"] == "new"),
    }
