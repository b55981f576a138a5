"""Exports a culvert owner's tools read: PACP-style observation columns (merged into
``findings.csv``, one row per observation), the element/condition-state table
(``condition_elements.csv``) and GeoJSON of the findings (RFC 7946: WGS 84 longitude/latitude)
where the culvert's description places its portal and gives the barrel's azimuth."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from culvert_vision.condition.coding import CodedFinding
from culvert_vision.condition.run import ConditionReport
from culvert_vision.condition.states import M_PER_FT
from culvert_vision.errors import UserError
from culvert_vision.runfolder.codec import csv_number
from culvert_vision.runfolder.layout import (
    CONDITION_ELEMENTS_CSV,
    CONDITION_FILES,
    CONDITION_JSON,
    FINDINGS_GEOJSON,
)

#: PACP-style columns appended to each row of findings.csv.
PACP_COLUMNS: tuple[str, ...] = (
    "distance_m",
    "distance_ft",
    "clock_from",
    "clock_to",
    "pacp_code",
    "pacp_grade",
    "continuous",
    "continuous_start_m",
    "continuous_finish_m",
    "aashto_element",
    "aashto_defect",
    "condition_state",
    "condition_rule",
    "width_mm",
    "width_below_mm",
    "length_mm",
    "area_m2",
    "along_mm",
    "around_mm",
    "orientation",
    "closer_view",
    "kind_source",
)

ELEMENT_COLUMNS: tuple[str, ...] = (
    "element",
    "name",
    "material",
    "total_m",
    "total_ft",
    "cs1_m",
    "cs2_m",
    "cs3_m",
    "cs4_m",
    "cs1_ft",
    "cs2_ft",
    "cs3_ft",
    "cs4_ft",
    "defects",
)


def _n(v: float | None, nd: int = 3) -> str:
    return csv_number(v, nd)


def pacp_row(c: CodedFinding | None) -> dict[str, str]:
    """The PACP-style columns of one finding (blank where it has no code)."""
    if c is None:
        return dict.fromkeys(PACP_COLUMNS, "")
    m = c.measurement
    cont = c.continuous
    return {
        "distance_m": _n(c.x_m, 2),
        "distance_ft": _n(None if c.x_m is None else c.x_m / M_PER_FT, 1),
        "clock_from": _n(c.clock_from, 1),
        "clock_to": _n(c.clock_to, 1),
        "pacp_code": c.pacp or "",
        "pacp_grade": "" if c.grade is None else str(c.grade),
        "continuous": "S/F" if cont else "",
        "continuous_start_m": _n(c.x_start_m, 2) if cont else "",
        "continuous_finish_m": _n(c.x_end_m, 2) if cont else "",
        "aashto_element": "" if c.element is None else str(c.element),
        "aashto_defect": "" if c.defect is None else str(c.defect),
        "condition_state": c.state_text,
        "condition_rule": c.cs_rule,
        "width_mm": _n(m.width_mm if m else None, 2),
        "width_below_mm": _n(m.width_below_mm if m else None, 2),
        "length_mm": _n(m.length_mm if m else None, 0),
        "area_m2": _n(m.area_m2 if m else None, 4),
        "along_mm": _n(m.along_mm if m else None, 0),
        "around_mm": _n(m.around_mm if m else None, 0),
        "orientation": (m.orientation or "") if m else "",
        "closer_view": "yes" if (m and m.closer_view) else "",
        "kind_source": c.kind_source,
    }


def write_element_csv(report: ConditionReport, path: str | Path) -> Path:
    """The element x condition-state table (barrel length in m and ft per state)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8-sig") as fh:
        w = csv.DictWriter(fh, fieldnames=list(ELEMENT_COLUMNS))
        w.writeheader()
        for q in report.summary.elements:
            row = {
                "element": str(q.element),
                "name": q.name,
                "material": q.material,
                "total_m": _n(q.total_m, 2),
                "total_ft": _n(q.total_ft, 1),
                "defects": ";".join(str(d) for d in q.defects),
            }
            for k in range(4):
                row[f"cs{k + 1}_m"] = _n(q.cs_m[k], 2)
                row[f"cs{k + 1}_ft"] = _n(q.cs_ft[k], 1)
            w.writerow(row)
    tmp.replace(p)
    return p


# -- GeoJSON ---------------------------------------------------------------------------------

_EARTH_M = 6_371_008.8  # mean radius (IUGG): metres per radian on the sphere


def offset_lonlat(
    lat_deg: float, lon_deg: float, east_m: float, north_m: float
) -> tuple[float, float]:
    """(lon, lat) in degrees of a point ``east_m``, ``north_m`` from (lat, lon) (local tangent
    plane; exact enough over a culvert's length)."""
    dlat = north_m / _EARTH_M
    dlon = east_m / (_EARTH_M * math.cos(math.radians(lat_deg)))
    return (round(lon_deg + math.degrees(dlon), 8), round(lat_deg + math.degrees(dlat), 8))


def _place(site: dict[str, Any], x_m: float, left_m: float = 0.0) -> list[float]:
    az = math.radians(float(site["azimuth_deg"]))
    # +x along the azimuth; +y (left, looking along +x) is 90 deg anticlockwise of it.
    east = x_m * math.sin(az) - left_m * math.cos(az)
    north = x_m * math.cos(az) + left_m * math.sin(az)
    lon, lat = offset_lonlat(
        float(site["portal_lat_deg"]), float(site["portal_lon_deg"]), east, north
    )
    return [lon, lat]


def findings_geojson(
    report: ConditionReport, mission_id: str | None = None
) -> dict[str, Any] | None:
    """A FeatureCollection: the barrel's centreline (LineString) and one Point per placed
    finding at its distance along the barrel, offset to its side of the wall (clock 3 right,
    9 left), with its codes and measurements as properties. None without a site."""
    d = report.culvert
    if d is None or not d.site:
        return None
    site = d.site
    feats: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "geometry": {
                "type": "LineString",
                "coordinates": [_place(site, 0.0), _place(site, d.length_m)],
            },
            "properties": {
                "kind": "barrel",
                "structure_id": site.get("structure_id") or "",
                "length_m": d.length_m,
                "diameter_m": d.diameter_m,
                "azimuth_deg": site["azimuth_deg"],
            },
        }
    ]
    R = d.diameter_m / 2
    for c in report.coded:
        if c.x_m is None:
            continue
        left = 0.0
        if c.clock_from is not None and c.clock_to is not None:
            mid = 0.5 * (c.clock_from + c.clock_to)
            if c.clock_to < c.clock_from:
                mid = (mid + 6) % 12
            left = -R * math.sin(mid / 12 * 2 * math.pi)
        m = c.measurement
        feats.append(
            {
                "type": "Feature",
                "id": c.finding_id,
                "geometry": {"type": "Point", "coordinates": _place(site, c.x_m, left)},
                "properties": {
                    "finding": c.finding_id,
                    "label": c.label,
                    "kind": c.kind,
                    "pacp_code": c.pacp,
                    "pacp_grade": c.grade,
                    "aashto_element": c.element,
                    "aashto_defect": c.defect,
                    "condition_state": c.state_text or None,
                    "distance_m": round(c.x_m, 3),
                    "distance_ft": round(c.x_m / M_PER_FT, 2),
                    "clock_from": c.clock_from,
                    "clock_to": c.clock_to,
                    "width_mm": None if m is None else m.width_mm,
                    "width_below_mm": None if m is None else m.width_below_mm,
                    "area_m2": None if m is None else m.area_m2,
                },
            }
        )
    return {
        "type": "FeatureCollection",
        "name": mission_id or site.get("structure_id") or "findings",
        "features": feats,
    }


def write_geojson(
    report: ConditionReport, path: str | Path, mission_id: str | None = None
) -> Path | None:
    """Write ``findings.geojson``; None (nothing written) when the culvert has no site."""
    gj = findings_geojson(report, mission_id)
    if gj is None:
        return None
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(gj, indent=1), encoding="utf-8")
    tmp.replace(p)
    return p


def write_condition_json(report: ConditionReport, path: str | Path) -> Path:
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(
        json.dumps(report.to_json(), indent=1, allow_nan=False, default=_jsonable), encoding="utf-8"
    )
    tmp.replace(p)
    return p


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    raise TypeError(f"not JSON-able: {type(v).__name__}")


def remove_condition_files(run_dir: Path) -> list[str]:
    """Remove the condition coding's derived files of a run folder; the names removed."""
    out = []
    for name in CONDITION_FILES:
        p = Path(run_dir) / name
        if p.is_file():
            p.unlink()
            out.append(name)
    return out


def code_run_for_report(
    run: Any,
    config: str | Path | None = None,
    culvert: str | Path | None = None,
    warn: Callable[[str], None] | None = None,
    crack_model: str | Path | None = None,
) -> tuple[ConditionReport | None, tuple[Any, ...]]:
    """For the report: the run's condition coding, its files written beside the report, and
    (row function, columns) that add the PACP columns to findings.csv. A config error is the
    user's (raised); a coding failure on the data is noted (its earlier files removed) and the
    report goes on without it; a close-up that cannot be read costs only its finding's
    measurement. ``warn`` is told each of these, for the console."""
    from culvert_vision.condition.config import DEFAULT_CONDITION_CONFIG, load_condition_config
    from culvert_vision.condition.run import assess_run

    cfg = load_condition_config(config or DEFAULT_CONDITION_CONFIG)
    try:
        rep = assess_run(run.path, config=cfg, culvert=culvert, crack_model=crack_model)
    except UserError:
        raise  # the user's to fix (a culvert file with a typo): never a silent note
    except (ValueError, OSError, KeyError) as exc:
        # Files of an earlier coding would be read as this run's: removed, never left stale.
        removed = remove_condition_files(run.path)
        note = f"condition coding failed: {exc}" + (
            f" (removed the earlier {', '.join(removed)})" if removed else ""
        )
        run.notes.append(note)
        if warn is not None:
            warn(note)
        return None, ()
    write_condition_json(rep, run.path / CONDITION_JSON)
    write_element_csv(rep, run.path / CONDITION_ELEMENTS_CSV)
    if write_geojson(rep, run.path / FINDINGS_GEOJSON, run.mission_id) is None:
        (run.path / FINDINGS_GEOJSON).unlink(missing_ok=True)
        run.notes.append("no GeoJSON: the culvert's description gives no portal site")
    if warn is not None:  # a close-up lost: the console says so, as the report does beside it
        for n in rep.notes:
            if "cannot be read" in n or "cannot be decoded" in n:
                warn(n)
    coded = rep.by_finding()
    return rep, (lambda f: pacp_row(coded.get(f.id)), PACP_COLUMNS)
