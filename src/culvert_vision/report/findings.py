"""``findings.csv``: the findings record as a spreadsheet table.

The record itself (pydantic models, schema, loading, validated writing) is the run folder's
format and lives in :mod:`culvert_vision.runfolder.findings`; its names are re-exported here
for code written against this module's earlier home.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from culvert_vision.runfolder.atomic import atomic_write_bytes
from culvert_vision.runfolder.codec import csv_number
from culvert_vision.runfolder.findings import (
    LABELS,
    SCHEMA_ID,
    Call,
    Closeup,
    Extent,
    Finding,
    FindingsError,
    FindingsFile,
    Label,
    Provenance,
    Summary,
    Viewpoint,
    findings_schema,
    load_findings,
    parse_findings,
    shipped_schema_path,
)

CSV_COLUMNS: tuple[str, ...] = (
    "id",
    "waypoint",
    "x_m",
    "clock",
    "clock_label",
    "kind",
    "label",
    "description",
    "rationale",
    "confidence",
    "follow_up_probability",
    "size_along_m",
    "size_around_m",
    "x_min_m",
    "x_max_m",
    "angle_start_deg",
    "angle_end_deg",
    "box_x0",
    "box_y0",
    "box_x1",
    "box_y1",
    "frame",
    "closeups",
    "viewpoint_feasible",
    "viewpoint_reason",
    "pan_deg",
    "tilt_deg",
    "proposal_backend",
    "proposal_model",
    "proposal_prompt",
    "assessment_backend",
    "assessment_model",
    "assessment_prompt",
    "merged_from",
    "warnings",
)


def _num(v: float | None, nd: int = 4) -> str:
    return csv_number(v, nd)


def finding_row(f: Finding) -> dict[str, str]:
    """One finding as a flat CSV row (strings; degrees at this edge)."""
    e, vp, pv = f.extent, f.viewpoint, f.provenance
    prop = pv.proposal if pv else None
    ass = pv.assessment if pv else None
    return {
        "id": f.id,
        "waypoint": "" if f.waypoint is None else str(f.waypoint),
        "x_m": _num(f.x_m, 3),
        "clock": _num(f.clock, 2),
        "clock_label": f.clock_label or "",
        "kind": f.kind,
        "label": f.label or "",
        "description": f.description or "",
        "rationale": f.rationale,
        "confidence": _num(f.confidence, 3),
        "follow_up_probability": _num(f.follow_up_probability, 3),
        "size_along_m": _num(f.size_m[0], 3) if f.size_m else "",
        "size_around_m": _num(f.size_m[1], 3) if f.size_m else "",
        "x_min_m": _num(e.x_min_m, 3) if e else "",
        "x_max_m": _num(e.x_max_m, 3) if e else "",
        "angle_start_deg": _num(math.degrees(e.angle_start_rad), 1) if e else "",
        "angle_end_deg": _num(math.degrees(e.angle_end_rad), 1) if e else "",
        "box_x0": _num(f.box[0]),
        "box_y0": _num(f.box[1]),
        "box_x1": _num(f.box[2]),
        "box_y1": _num(f.box[3]),
        "frame": f.frame or "",
        "closeups": ";".join(c.path for c in f.closeups),
        "viewpoint_feasible": "" if vp is None else str(vp.feasible).lower(),
        "viewpoint_reason": (vp.reason or "") if vp else "",
        "pan_deg": _num(vp.pan_deg, 2) if vp else "",
        "tilt_deg": _num(vp.tilt_deg, 2) if vp else "",
        "proposal_backend": (prop.backend or "") if prop else "",
        "proposal_model": (prop.model or "") if prop else "",
        "proposal_prompt": (prop.prompt or "") if prop else "",
        "assessment_backend": (ass.backend or "") if ass else "",
        "assessment_model": (ass.model or "") if ass else "",
        "assessment_prompt": (ass.prompt or "") if ass else "",
        "merged_from": ";".join(f.merged_from),
        "warnings": "; ".join(f.warnings),
    }


def _csv_safe(s: str) -> str:
    # A cell starting with = + - @ is a formula to a spreadsheet; VLM text is data, never code.
    return "'" + s if s[:1] in ("=", "+", "-", "@", "\t", "\r") and not _is_number(s) else s


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def write_findings_csv(
    findings: Sequence[Finding],
    path: str | Path,
    extra: Callable[[Finding], dict[str, str]] | None = None,
    extra_columns: Sequence[str] = (),
) -> Path:
    """Write findings as CSV (UTF-8 with BOM so spreadsheets detect the encoding), one row
    per finding; ``extra`` adds ``extra_columns`` to each row (the condition coding's PACP
    observation columns)."""
    p = Path(path)
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=[*CSV_COLUMNS, *extra_columns])
    w.writeheader()
    for f in findings:
        row = finding_row(f) | (extra(f) if extra else {})
        w.writerow({k: _csv_safe(v) for k, v in row.items()})
    atomic_write_bytes(p, buf.getvalue().encode("utf-8-sig"))
    return p


__all__ = [
    "CSV_COLUMNS",
    "LABELS",
    "SCHEMA_ID",
    "Call",
    "Closeup",
    "Extent",
    "Finding",
    "FindingsError",
    "FindingsFile",
    "Label",
    "Provenance",
    "Summary",
    "Viewpoint",
    "finding_row",
    "findings_schema",
    "load_findings",
    "parse_findings",
    "shipped_schema_path",
    "write_findings_csv",
]
