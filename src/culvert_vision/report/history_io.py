"""The rim of the repeat-inspection history: run folders to :class:`RunRecord`, and
:func:`history_of_runs` (read, track, return). The tracking itself is pure, in
:mod:`~culvert_vision.report.history`.

Per run it reads ``findings.json``, ``mission.json`` (rig, start time), ``journal.jsonl``
(camera-1 frames with their recorded ``T_S_C1``, close-ups with ``T_S_C2`` or pan/tilt/x, the
culvert fits) and ``truth.json`` where a simulator left one (only for the culvert circle when no
fit was journalled; ground truth never decides a status).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig
from culvert_vision.report.history import (
    History,
    HistoryConfig,
    HistoryError,
    RunRecord,
    View,
    track_history,
)
from culvert_vision.runfolder import Entry, RunFolder, read_run
from culvert_vision.runfolder.integrity import records_under

DEFAULT_RADIUS_M = 0.6


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else None


def _transform(v: Any) -> np.ndarray | None:
    try:
        T = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return T if T.shape == (4, 4) and np.all(np.isfinite(T)) else None


def _sized(cam: PinholeCamera, rec: dict[str, Any]) -> PinholeCamera:
    w, h = rec.get("width"), rec.get("height")
    if isinstance(w, int) and isinstance(h, int) and (w, h) != (cam.width, cam.height):
        return cam.scaled(w, h)
    return cam


def run_circle(run: RunFolder) -> tuple[CulvertCircle, str]:
    """The culvert circle of a run: median of the journalled fits, else truth.json (simulator),
    else the mission's nominal circle, else a 0.6 m radius on the axis; and where it came from."""
    fits = [
        r
        for e in run.journal
        if e.get("type") == Entry.FUSION
        for r in records_under(e, "fit")
        if r.get("source", "fit") == "fit" and _num(r.get("radius_m"))
    ]
    if fits:
        med = [
            float(np.median([float(r.get(k) or 0.0) for r in fits]))
            for k in ("radius_m", "center_y_m", "center_z_m")
        ]
        return CulvertCircle(*med), f"median of {len(fits)} journalled fits"
    c = (run.truth or {}).get("culvert")
    if isinstance(c, dict) and _num(c.get("radius_m")):
        return (
            CulvertCircle(
                float(c["radius_m"]),
                float(c.get("center_y_m") or 0.0),
                float(c.get("center_z_m") or 0.0),
            ),
            "truth.json",
        )
    cfg = (run.mission or {}).get("config") or {}
    if isinstance(cfg, dict) and _num(cfg.get("nominal_radius_m")):
        return (
            CulvertCircle(
                float(cfg["nominal_radius_m"]),
                float(cfg.get("nominal_center_y_m") or 0.0),
                float(cfg.get("nominal_center_z_m") or 0.0),
            ),
            "mission.json nominal circle",
        )
    return CulvertCircle(DEFAULT_RADIUS_M, 0.0, 0.0), f"default {DEFAULT_RADIUS_M} m radius"


def proposed_waypoints(journal: Sequence[dict[str, Any]]) -> set[Any] | None:
    """Waypoints whose camera-1 frame a proposer answered on without failure (any role: the
    offline fallback counts); None when the journal records no proposals at all."""
    seen = False
    ok: set[Any] = set()
    for e in journal:
        if e.get("type") != Entry.PROPOSAL:
            continue
        for r in records_under(e, "proposal"):
            seen = True
            if not r.get("failure_kind") and "waypoint" in r:
                ok.add(r["waypoint"])
    return ok if seen else None


def run_views(run: RunFolder, rig: Rig) -> list[View]:
    """Every image of a run with its camera pose: camera-1 frames a proposer answered on and
    camera-2 close-ups from the journal (recorded transforms where present, else the rig at the
    recorded pan/tilt/x), and close-ups listed in findings.json the journal did not describe."""
    views: dict[str, View] = {}
    answered = proposed_waypoints(run.journal)
    for e in run.journal:
        for r in records_under(e, "frame"):
            path, x = r.get("path"), _num(r.get("x_m"))
            if not isinstance(path, str) or path in views:
                continue
            # A frame no proposer answered on (interrupted run, failed call) looked at nothing.
            if answered is not None and r.get("waypoint") not in answered:
                continue
            T = _transform(r.get("T_S_C1"))
            if T is None and x is not None:
                T = rig.T_S_C1(x)
            if T is not None:
                views[path] = View("frame", path, T, _sized(rig.camera1, r))
        for r in records_under(e, "capture"):
            path = r.get("path")
            if not isinstance(path, str) or path in views:
                continue
            T = _transform(r.get("T_S_C2"))
            pan, tilt, x = _num(r.get("pan_rad")), _num(r.get("tilt_rad")), _num(r.get("x_m"))
            if T is None and pan is not None and tilt is not None and x is not None:
                T = rig.T_S_C2(pan, tilt, x)
            if T is not None:
                views[path] = View("closeup", path, T, _sized(rig.camera2, r))
    for f in run.findings.findings:
        for c in f.closeups:
            if c.path in views or c.pan_deg is None or c.tilt_deg is None or c.x_m is None:
                continue
            T = rig.T_S_C2(math.radians(c.pan_deg), math.radians(c.tilt_deg), c.x_m)
            views[c.path] = View("closeup", c.path, T, rig.camera2)
    return list(views.values())


def read_history_run(run_dir: str | Path) -> RunRecord:
    """A run folder as the tracking's input (raises FindingsError / FileNotFoundError)."""
    run = read_run(run_dir)
    circle, source = run_circle(run)
    notes = [f"culvert circle: {source}"] + ([run.rig_note] if run.rig_note else [])
    views = run_views(run, run.rig)
    if not views:
        notes.append("no images with a pose found: every track it does not see is 'not revisited'")
    return RunRecord(
        name=run.mission_id,
        findings=list(run.findings.findings),
        circle=circle,
        views=views,
        started=run.started(),
        scene=run.scene,
        path=str(run.path),
        notes=notes,
    )


def history_of_runs(
    run_dirs: Sequence[str | Path],
    config: HistoryConfig | None = None,
    *,
    reorder: bool = True,
    any_culvert: bool = False,
) -> History:
    """Read run folders of one culvert and track their findings (see history.py). Runs naming
    different scenes are refused unless ``any_culvert``; radii that differ by more than 10 %
    are noted."""
    if len(run_dirs) < 2:
        raise HistoryError(
            f"history needs two or more run folders of the same culvert; got {len(run_dirs)}"
        )
    runs = [read_history_run(d) for d in run_dirs]
    scenes = {r.scene for r in runs if r.scene}
    if len(scenes) > 1 and not any_culvert:
        raise HistoryError(
            "the runs are of different culverts (scenes "
            + ", ".join(sorted(scenes))
            + "); pass runs of one culvert, or --any-culvert if they are the same one"
        )
    h = track_history(runs, config, reorder=reorder)
    radii = [r.circle.radius_m for r in runs]
    if max(radii) > 1.1 * min(radii):
        h.notes.append(
            "culvert radii differ by more than 10 % between runs "
            f"({', '.join(f'{x:.3f}' for x in radii)} m): are these the same culvert?"
        )
    return h
