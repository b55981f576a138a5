"""Condition coding against the simulator's truth: per true defect, the matched finding's
measured crack width, sizes and condition state against the defect's own (``truth.json``), and
the shares that agree. Sizes are compared with what the close-up could see of the defect (its
pixels in the close-up's truth mask, mapped to the wall with the true culvert), so a defect
larger than one close-up is not counted as an error of measurement."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.condition.run import ConditionReport
from culvert_vision.condition.wallmap import wall_at
from culvert_vision.core.defects import WIDTH_KINDS
from culvert_vision.errors import UserError

#: Crack widths agree within max(WIDTH_ABS_MM, WIDTH_REL x truth); sizes within SIZE_REL.
WIDTH_ABS_MM = 0.3
WIDTH_REL = 0.2
SIZE_REL = 0.2


def _rate(flags: Sequence[bool]) -> float | None:
    return None if not flags else float(np.mean(flags))


def width_verdict(
    truth_mm: float | None, measured_mm: float | None, below_mm: float | None
) -> tuple[bool | None, str]:
    """Whether a measured crack width agrees with the truth: within max(0.3 mm, 20 %) where
    measured; where reported below resolution, whether the truth is indeed under the bound."""
    if truth_mm is None:
        return None, "no true width"
    if measured_mm is not None:
        ok = abs(measured_mm - truth_mm) <= max(WIDTH_ABS_MM, WIDTH_REL * truth_mm)
        return ok, "measured"
    if below_mm is not None:
        return truth_mm < below_mm, "below resolution"
    return False, "not measured"


def _truth_in_closeup(
    run: Path,
    closeup: str,
    window: Sequence[int],
    defect_id: str,
    truth: dict[str, Any],
    finding: Any,
    rig: Any,
) -> dict[str, float] | None:
    """Along, around (mm) and area (m^2) of the defect's pixels inside the measured window of
    the close-up, from the simulator's close-up truth and the true culvert."""
    from culvert_vision.geometry.culvert import CulvertCircle
    from culvert_vision.runfolder.images import read_truth

    tp = run / (closeup[: -len(".png")] + ".truth.npz")
    if not tp.is_file():
        return None
    try:
        t = read_truth(tp)
    except (OSError, ValueError, KeyError):
        return None
    ids = list(t.get("defect_ids") or [])
    mask = t.get("defect_mask")
    if defect_id not in ids or mask is None:
        return None
    u0, v0, u1, v1 = (int(v) for v in window)
    sub = np.asarray(mask)[v0:v1:2, u0:u1:2] == ids.index(defect_id) + 1
    if sub.sum() < 4:
        return None
    c = next(cu for cu in finding.closeups if cu.path == closeup)
    T = rig.T_S_C2(
        math.radians(c.pan_deg), math.radians(c.tilt_deg), float(t.get("x_true_m", c.x_m))
    )
    cu = truth["culvert"]
    circle = CulvertCircle(
        float(cu["radius_m"]), float(cu.get("center_y_m", 0)), float(cu.get("center_z_m", 0))
    )
    rr, cc = np.nonzero(sub)
    from culvert_vision.condition.run import _camera_of

    cam = _camera_of(c, rig, (mask.shape[1], mask.shape[0]))
    uv = np.stack([u0 + cc * 2 + 1.0, v0 + rr * 2 + 1.0], -1)
    x, ang, area, _, ok = wall_at(cam, T, circle, uv)
    x, ang, area = x[ok], ang[ok], area[ok] * 4
    a0 = float(np.median(ang))
    ang = a0 + np.mod(ang - a0 + math.pi, 2 * math.pi) - math.pi
    lo_x, hi_x = np.percentile(x, [0.5, 99.5])
    lo_a, hi_a = np.percentile(ang, [0.5, 99.5])
    return {
        "along_mm": float(hi_x - lo_x) * 1000,
        "around_mm": float(hi_a - lo_a) * circle.radius_m * 1000,
        "area_m2": float(area.sum()),
    }


def truth_condition_state(cfg: Any, d: dict[str, Any], radius_m: float) -> tuple[int | None, str]:
    """A true defect's condition state: as its scene states it, else what the thresholds give
    its true dimensions and observations (an O&M kind has none)."""
    from culvert_vision.condition.coding import truth_state

    if d.get("condition_state") is not None:
        return int(d["condition_state"]), "scene"
    try:
        across = 1000.0 * max(
            float(d["x_max_m"]) - float(d["x_min_m"]),
            (float(d["angle_end_rad"]) - float(d["angle_start_rad"])) * radius_m,
        )
    except (KeyError, TypeError, ValueError):
        across = None
    cs, rule = truth_state(
        cfg,
        kind=str(d.get("kind")),
        material=d.get("material"),
        width_mm=d.get("width_mm"),
        depth_mm=d.get("depth_mm"),
        across_mm=across,
        observations=list(d.get("observations") or []),
    )
    return cs, f"thresholds: {rule}"


def evaluate_condition(
    run_dir: str | Path,
    report: ConditionReport,
    matches: Sequence[dict[str, Any]],
    truth: dict[str, Any],
) -> dict[str, Any]:
    """Per-defect measurement error and condition-state agreement (see the module doc)."""
    from culvert_vision.runfolder import rig_of_run
    from culvert_vision.runfolder.findings import load_findings

    run = Path(run_dir)
    rig, _ = rig_of_run(run)
    findings = {f.id: f for f in load_findings(run).findings}
    coded = report.by_finding()
    best: dict[str, dict[str, Any]] = {}
    for m in matches:
        c = coded.get(m["finding"])
        if c is None or c.label not in ("Confirmed", "Partially Confirmed"):
            continue
        cur = best.get(m["defect"])
        if cur is None or m["iou"] > cur["iou"]:
            best[m["defect"]] = m
    rows: list[dict[str, Any]] = []
    cs_ok: list[bool] = []
    w_ok: list[bool] = []
    size_ok: list[bool] = []
    for d in truth.get("defects", []):
        did = str(d.get("id"))
        tcs, tsrc = truth_condition_state(report.config, d, float(truth["culvert"]["radius_m"]))
        row: dict[str, Any] = {
            "defect": did,
            "kind": d.get("kind"),
            "truth_cs": tcs,
            "truth_cs_source": tsrc,
            "truth_width_mm": d.get("width_mm"),
        }
        match = best.get(did)
        if match is None:
            row["finding"] = None
            row["note"] = "no confirmed finding matches this defect"
            rows.append(row)
            continue
        c = coded[match["finding"]]
        meas = c.measurement
        row.update(
            {
                "finding": c.finding_id,
                "kind_found": c.kind,
                "pacp": c.pacp,
                "cs": c.cs,
                "cs_range": list(c.cs_range) if c.cs_range else None,
            }
        )
        if tcs is not None:
            lo, hi = c.cs_range or (c.cs, c.cs)
            agree = c.cs is not None and lo is not None and hi is not None and lo <= tcs <= hi
            row["cs_agree"] = bool(agree)
            cs_ok.append(bool(agree))
        if meas is not None and meas.found:
            row["width_mm"] = meas.width_mm
            row["width_below_mm"] = meas.width_below_mm
            if d.get("kind") in WIDTH_KINDS:  # crack widths and joint gaps
                ok, how = width_verdict(d.get("width_mm"), meas.width_mm, meas.width_below_mm)
                row["width_ok"], row["width_how"] = ok, how
                if meas.width_mm is not None and d.get("width_mm"):
                    err = meas.width_mm - float(d["width_mm"])
                    row["width_error_mm"] = err
                    row["width_error_pct"] = 100 * err / float(d["width_mm"])
                if ok is not None:
                    w_ok.append(ok)
            elif meas.area_m2 is not None and meas.closeup and meas.window:
                ts = _truth_in_closeup(
                    run, meas.closeup, meas.window, did, truth, findings[c.finding_id], rig
                )
                if ts is not None:
                    errs = {}
                    for k in ("along_mm", "around_mm", "area_m2"):
                        mv = getattr(meas, k)
                        row[f"truth_{k}"], row[k] = ts[k], mv
                        errs[k] = 100 * (mv - ts[k]) / ts[k] if ts[k] > 0 else None
                        row[f"{k}_error_pct"] = errs[k]
                    ok = all(
                        e is not None and abs(e) <= 100 * SIZE_REL
                        for e in (errs["along_mm"], errs["around_mm"])
                    )
                    row["size_ok"] = ok
                    size_ok.append(ok)
        rows.append(row)
    return {
        "defects": rows,
        "cs_agreement": _rate(cs_ok),
        "cs_compared": len(cs_ok),
        "width_within_tolerance": _rate(w_ok),
        "widths_compared": len(w_ok),
        "size_within_20pct": _rate(size_ok),
        "sizes_compared": len(size_ok),
        "tolerance": {
            "width": f"max({WIDTH_ABS_MM} mm, {WIDTH_REL:.0%})",
            "size": f"{SIZE_REL:.0%}",
        },
        "summary": report.summary.to_json(),
    }


def evaluation_text(ev: dict[str, Any]) -> list[str]:
    """Lines for the CLI: the per-defect table and the shares that agree."""

    def f(v: Any, nd: int = 2) -> str:
        return "–" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))

    out = [
        "condition (vs truth): "
        f"states agree {f(ev['cs_agreement'])} of {ev['cs_compared']}, "
        f"crack widths within {ev['tolerance']['width']} {f(ev['width_within_tolerance'])} of "
        f"{ev['widths_compared']}, sizes within {ev['tolerance']['size']} "
        f"{f(ev['size_within_20pct'])} of {ev['sizes_compared']}",
        f"  {'defect':7s} {'kind':24s} {'finding':9s} {'code':5s} {'CS':5s} {'true':4s} "
        f"{'width mm':>16s} {'along/around mm (truth)':>26s}",
    ]
    for r in ev["defects"]:
        rng = r.get("cs_range")
        cs = (
            "–"
            if r.get("cs") is None
            else (f"{rng[0]}-{rng[1]}" if rng and rng[0] != rng[1] else str(r["cs"]))
        )
        if r.get("width_mm") is not None:
            w = f"{r['width_mm']:.2f} ({f(r.get('truth_width_mm'))})"
        elif r.get("width_below_mm") is not None:
            w = f"<{r['width_below_mm']:.2f} ({f(r.get('truth_width_mm'))})"
        else:
            w = "–"
        sz = (
            f"{r['along_mm']:.0f}/{r['around_mm']:.0f} "
            f"({r['truth_along_mm']:.0f}/{r['truth_around_mm']:.0f})"
            if r.get("truth_along_mm") is not None
            else "–"
        )
        out.append(
            f"  {r['defect']:7s} {r['kind']!s:24s} {r.get('finding') or '–'!s:9s} "
            f"{r.get('pacp') or '–'!s:5s} {cs:5s} {f(r.get('truth_cs')):4s} {w:>16s} {sz:>26s}"
        )
    return out


def dumps(ev: dict[str, Any]) -> str:
    return json.dumps(ev, indent=1, default=str)


def evaluate_condition_run(
    run: Path, matches: Sequence[dict[str, Any]], truth: dict[str, Any], report: Any = None
) -> dict[str, Any]:
    """:func:`evaluate_condition` for a run folder, coding it first unless ``report`` is
    given; a failure is returned as ``{"error": ...}`` so the rest of the evaluation stands."""
    from culvert_vision.condition.run import assess_run

    try:
        rep = report if report is not None else assess_run(run)
        return evaluate_condition(run, rep, matches, truth)
    except UserError:
        raise
    except (ValueError, OSError, KeyError) as exc:
        return {"error": f"condition coding failed: {exc}"}
