"""``culvert-vision plan ROIS.json``: camera-2 viewpoints and the visit schedule for ROIs.

Input (JSON): ``{"culvert": {"radius_m", "center_y_m", "center_z_m"}, "robot_x_m": x,
"rois": [{"id": "...", "points_S": [[x, y, z], ...]}]}`` with points in the CCF. Output
(``--json``): ``{"rois": [...], "settings": {...}, "schedule": [...]}``, degrees for angles.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from culvert_vision.cli.common import console, print_json, user_errors
from culvert_vision.config.inputs import read_json
from culvert_vision.errors import InputError


def parse_plan_request(data: Any, source: str = "input") -> tuple[Any, float, list[Any]]:
    """(CulvertCircle, robot_x_m, [RoiTarget]) from the parsed input JSON; ValueError names
    the key that is wrong and what it should be."""
    from culvert_vision.geometry.culvert import CulvertCircle
    from culvert_vision.planning.types import RoiTarget

    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a JSON object with culvert, robot_x_m and rois")
    unknown = sorted(set(data) - {"culvert", "robot_x_m", "rois"})
    if unknown:
        raise InputError(f"{source}: unknown key(s) {unknown}; allowed: culvert, robot_x_m, rois")
    cul = data.get("culvert")
    keys = ("radius_m", "center_y_m", "center_z_m")
    if not isinstance(cul, dict) or any(k not in cul for k in keys):
        raise InputError(f"{source}: 'culvert' must be an object with {', '.join(keys)}")
    try:
        circle = CulvertCircle(*(float(cul[k]) for k in keys))
        robot_x = float(data.get("robot_x_m", 0.0))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: culvert / robot_x_m must be numbers: {exc}") from None
    rois_in = data.get("rois")
    if not isinstance(rois_in, list):
        raise InputError(f"{source}: 'rois' must be a list of {{'id', 'points_S'}} objects")
    rois = []
    for i, r in enumerate(rois_in):
        if not isinstance(r, dict) or "points_S" not in r:
            raise InputError(f"{source}: rois[{i}] must be an object with 'id' and 'points_S'")
        rid = str(r.get("id", f"roi-{i}"))
        try:
            rois.append(RoiTarget(rid, r["points_S"]))
        except (TypeError, ValueError) as exc:
            raise InputError(f"{source}: rois[{i}] ({rid!r}): {exc}") from None
    return circle, robot_x, rois


def plan_cmd(
    rois_json: Path = typer.Argument(..., help="ROIs JSON (culvert, robot_x_m, rois)."),
    rig: Path | None = typer.Option(None, "--rig", help="Rig YAML (default: the Spot rig)."),
    config: Path | None = typer.Option(
        None, "--config", help="Planner YAML (default: configs/planner.yaml)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Plan camera-2 viewpoints (pan, tilt, x) for ROIs and the visit schedule."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.planning import load_planner_config, plan_viewpoints

    with user_errors():
        data = read_json(rois_json, "ROIs JSON")
        circle, robot_x, rois = parse_plan_request(data, str(rois_json))
        the_rig = load_rig(rig)
        cfg = load_planner_config(config)
        result = plan_viewpoints(rois, circle, robot_x, the_rig, cfg)
    out = result.to_json()
    if as_json:
        print_json(out)
        return
    c = console()
    c.print(
        f"[bold]{len(result.rois)} ROI(s)[/], robot at x = {robot_x:.2f} m, standoff "
        f"{cfg.standoff_m:.2f} m"
    )
    for r in result.rois:
        if r.feasible:
            c.print(
                f"  {r.id}: pan {r.pan_deg:6.1f} deg  tilt {r.tilt_deg:6.1f} deg  "
                f"x {r.x_m:6.2f} m  range {r.terms['range_m']:.2f} m  "
                f"view {r.terms['obliquity_deg']:.0f} deg off normal  cost {r.cost:.3f}"
            )
        else:
            c.print(f"  {escape(str(r.id))}: [red]infeasible[/]: {escape(str(r.reason))}")
    c.print(f"[bold]schedule[/] ({len(result.schedule)} stop(s)):")
    for i, s in enumerate(result.schedule, 1):
        c.print(
            f"  {i}. x {s.x_m:6.2f} m  pan {s.pan_deg:6.1f} deg  tilt {s.tilt_deg:6.1f} deg"
            f"  -> {', '.join(s.roi_ids)}"
        )


def register(app: typer.Typer) -> None:
    """Add ``plan`` to the app."""
    app.command("plan")(plan_cmd)
