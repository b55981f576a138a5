"""Aiming camera-2 at a wall point by plain geometry (no planner): for the CLI's
``--aim DEFECT``, tests and demos. The viewpoint planner (``culvert_vision.planning``) does
this properly, with coverage and self-occlusion costs."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from culvert_vision.geometry.culvert import wall_point
from culvert_vision.geometry.rig import Rig
from culvert_vision.sim.scene import INVERT_KINDS, Defect, Scene


def pan_tilt_towards(rig: Rig, p_S: ArrayLike, x_m: float) -> tuple[float, float]:
    """(pan, tilt) in rad that put ``p_S`` (3,) on camera-2's optical axis with the gimbal at
    ``x_m``. Exact when camera-2 sits on its own optical axis through the gimbal centre (the
    rig's ``t_G_C2`` along +x_G); unclamped."""
    p = np.asarray(p_S, dtype=np.float64)
    v = p - np.array([x_m, 0.0, 0.0])
    off = np.asarray(rig.t_G_C2, dtype=np.float64)
    pan = float(np.arctan2(v[1], v[0]))
    tilt = float(np.arctan2(-v[2], np.hypot(v[0], v[1])))
    if abs(off[1]) > 1e-9 or abs(off[2]) > 1e-9:
        # Off-axis mount: refine a few times with the camera centre's actual position.
        for _ in range(5):
            c = rig.camera2_centre_S(pan, tilt, x_m)
            w = p - c
            pan = float(np.arctan2(w[1], w[0]))
            tilt = float(np.arctan2(-w[2], np.hypot(w[0], w[1])))
    return pan, tilt


def defect_center_S(scene: Scene, defect: Defect) -> np.ndarray:
    """The centre of a defect's extent in the CCF (3,): on the wall, or on the water surface
    for ice and debris."""
    p = wall_point(defect.x_center_m, defect.angle_center_rad, scene.circle_S)
    if defect.kind in INVERT_KINDS and scene.config.water.depth_m > 0:
        p = np.array([p[0], p[1], max(p[2], scene.water_z_m)])
    return np.asarray(p, dtype=np.float64)


def view_defect(
    rig: Rig, scene: Scene, defect: Defect, *, max_back_m: float = 4.0, margin_rad: float = 0.02
) -> tuple[float, float, float]:
    """A (pan, tilt, x) that centres the defect in camera-2 within the gimbal's limits, from
    the nearest feasible axial position behind (or level with) the defect."""
    p = defect_center_S(scene, defect)
    (p0, p1), (t0, t1) = rig.pan_limits_rad, rig.tilt_limits_rad
    for back in np.arange(0.0, max_back_m + 1e-9, 0.05):
        x = float(p[0] - back)
        pan, tilt = pan_tilt_towards(rig, p, x)
        if p0 + margin_rad <= pan <= p1 - margin_rad and t0 + margin_rad <= tilt <= t1 - margin_rad:
            return pan, tilt, x
    raise ValueError(
        f"defect {defect.id} cannot be centred within the gimbal limits from behind it"
    )
