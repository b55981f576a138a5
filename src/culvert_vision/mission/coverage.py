"""The coverage document of a mission (``coverage.json``) from the controller's state: the
camera-1 frames and camera-2 close-ups with their poses, on the culvert section fitted at
their waypoint (pure; the runner writes it through :mod:`culvert_vision.runfolder.coverage`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.controller import MissionState
from culvert_vision.planning.coverage import (
    THRESHOLDS_MM,
    View,
    WallGrid,
    best_resolution,
    shares,
    under_water,
)
from culvert_vision.runfolder.coverage import grid_value
from culvert_vision.runfolder.layout import COVERAGE_SCHEMA

#: Camera-2's usable range (m): what its lens focuses over (the planner's quality bounds).
CAMERA2_RANGE_M = (0.25, 1.6)


def _circle(state: MissionState, waypoint: int) -> CulvertCircle:
    fit = state.fits.get(waypoint)
    if fit is None:
        c = state.config
        return CulvertCircle(c.nominal_radius_m, c.nominal_center_y_m, c.nominal_center_z_m)
    return CulvertCircle(fit.radius_m, fit.center_y_m, fit.center_z_m)


def _sized(cam: PinholeCamera, w: int, h: int) -> PinholeCamera:
    return cam if (cam.width, cam.height) == (w, h) else cam.scaled(w, h)


def mission_views(state: MissionState, rig: Rig) -> tuple[list[View], list[View]]:
    """The camera-1 and camera-2 views of the mission (frames, then close-ups)."""
    cam1 = [
        View(_sized(rig.camera1, f.width, f.height), np.asarray(f.T_S_C1), _circle(state, k))
        for k, f in sorted(state.frames.items())
    ]
    wp_of_stop = {s.id: s.waypoint for p in state.plans.values() for s in p.stops}
    cam2 = [
        View(
            _sized(rig.camera2, c.width, c.height),
            np.asarray(c.T_S_C2),
            _circle(state, wp_of_stop.get(sid, 0)),
        )
        for sid, c in sorted(state.captures.items())
    ]
    return cam1, cam2


def coverage_doc(
    state: MissionState, rig: Rig, cell_x_m: float = 0.1, n_around: int = 72
) -> dict[str, Any]:
    """``coverage.json`` (see :mod:`culvert_vision.runfolder.coverage`) of the mission so far."""
    grid = WallGrid.of_length(state.config.length_m, cell_x_m, n_around)
    cam1, cam2 = mission_views(state, rig)
    water = [f.water_z_m for f in state.fits.values() if f.water_z_m is not None]
    ref = _circle(state, min(state.fits)) if state.fits else _circle(state, -1)
    wet = under_water(grid, ref, float(np.median(water)) if water else None)
    wall = np.broadcast_to(~wet[None, :], (grid.nx, grid.n_around))
    cameras: dict[str, Any] = {}
    for name, views, rng in (
        ("camera1", cam1, rig.depth_range_m),
        ("camera2", cam2, CAMERA2_RANGE_M),
    ):
        best = best_resolution(views, grid, (float(rng[0]), float(rng[1])))
        cameras[name] = {
            "images": len(views),
            "best_mm": [[grid_value(v) for v in row] for row in best],
            "shares": shares(best, wall),
        }
    return {
        "schema": COVERAGE_SCHEMA,
        "grid": {
            "x0_m": grid.x0_m,
            "cell_x_m": grid.cell_x_m,
            "nx": grid.nx,
            "n_around": grid.n_around,
        },
        "under_water": [bool(w) for w in wet],
        "thresholds_mm": list(THRESHOLDS_MM),
        "cameras": cameras,
    }
