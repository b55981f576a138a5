"""Shared by ``offline_inspection.py`` (the benchmark) and ``tools/offline_training.py`` (the
learned stages): scenes, frames along them, ROIs placed on the wall as the mission places them
(depth fusion + the unrolled patch) and matched to the truth with the evaluation's rule
(``report.evaluation.match_matrix``: IoU >= 0.1 or the ROI's centre inside the defect), and
close-ups aimed at an ROI.

Seeds: generated scenes of seeds 1000-1999 are the training set; the benchmark's held-out
scenes use seeds 2001-2006, the proposer's operating point (``min_probability``) is chosen on
seeds 2007-2022 (``tools/offline_training.py operating-point``), and ``culvert-110`` is never
trained or tuned on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

import numpy as np

TRAIN_SEEDS = range(1001, 1101)
HELD_OUT_SEEDS = (2001, 2002, 2003, 2004, 2005, 2006)
#: Neither trained on nor held out: where the operating point is chosen.
TUNING_SEEDS = tuple(range(2007, 2023))


def scene_for(name: str) -> Any:
    """``culvert-110`` or ``generated:SEED`` (40 m, 10 defects)."""
    from culvert_vision.sim import generate_scene, load_scene

    if name.startswith("generated:"):
        return generate_scene(int(name.split(":", 1)[1]), length_m=40.0, n_defects=10)
    return load_scene(name)


def make_robot(scene: Any, rig: Any, seed: int, closeup_scale: int = 4) -> Any:
    from culvert_vision.sim import make_sim_robot

    c2 = rig.camera2
    if closeup_scale > 1:
        rig = dataclasses.replace(
            rig, camera2=c2.scaled(c2.width // closeup_scale, c2.height // closeup_scale)
        )
    robot = make_sim_robot(scene, rig, seed=seed)
    robot.connect()
    return robot, rig


def frames(robot: Any, xs: np.ndarray) -> Iterator[Any]:
    for x in xs:
        robot.base.move_to(float(x))
        robot.lights.all_off()
        robot.lights.set_flood(True)
        yield robot.camera1.capture()


def truth_patches(scene: Any) -> tuple[list[Any], list[str]]:
    from culvert_vision.geometry.wallpatch import WallPatch

    pats = [
        WallPatch.normalised(d.x_min_m, d.x_max_m, d.angle_start_rad, d.angle_end_rad)
        for d in scene.defects
    ]
    return pats, [d.id for d in scene.defects]


def place(box: tuple[float, ...], frame: Any, scene: Any) -> Any:
    """The ROI's wall patch as the mission places it (None when it cannot be placed)."""
    from culvert_vision.geometry.wallpatch import WallPatch
    from culvert_vision.mission.analysis import patch_extent
    from culvert_vision.perception.fusion import DegenerateBoxError, fuse_box

    try:
        fused = fuse_box(
            box,
            frame.depth,
            frame.camera,
            frame.T_S_C1,
            circle=scene.circle_S,
            water_z_m=scene.water_z_m if scene.config.water.depth_m > 0 else None,
        )
    except DegenerateBoxError:
        return None
    if fused.outline_S is None or len(fused.outline_S) == 0:
        return None
    e = patch_extent(np.asarray(fused.outline_S), scene.circle_S)
    return WallPatch.normalised(e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad)


def match(patch: Any, defects: list[Any], ids: list[str]) -> list[str]:
    """Ids of the true defects this patch matches (the evaluation's rule)."""
    from culvert_vision.report.evaluation import match_matrix

    if patch is None:
        return []
    m, _ = match_matrix([patch], [patch.centre], defects)
    return [ids[j] for j in np.flatnonzero(m[0])]


def closeup(robot: Any, rig: Any, patch: Any, scene: Any) -> Any | None:
    """Camera-2 aimed at the centre of a wall patch from the nearest feasible gimbal position
    0.8-4 m behind it (the planner does this properly); None when nothing is feasible."""
    from culvert_vision.geometry.culvert import wall_point
    from culvert_vision.sim.aim import pan_tilt_towards

    xc, ac = patch.centre
    p = wall_point(xc, ac, scene.circle_S)
    if scene.config.water.depth_m > 0:
        p = np.array([p[0], p[1], max(p[2], scene.water_z_m)])
    (p0, p1), (t0, t1) = rig.pan_limits_rad, rig.tilt_limits_rad
    for back in np.arange(0.8, 4.0, 0.1):
        x = float(p[0] - back)
        if x < 0:
            break
        if x > scene.length_m:  # placed beyond the far portal: nowhere to stand
            continue
        pan, tilt = pan_tilt_towards(rig, p, x)
        if p0 + 0.02 <= pan <= p1 - 0.02 and t0 + 0.02 <= tilt <= t1 - 0.02:
            robot.base.move_to(x)
            robot.pan_tilt.command(pan, tilt)
            robot.lights.all_off()
            robot.lights.set_inspection(True)
            c = robot.camera2.capture()
            robot.lights.all_off()
            return c
    return None
