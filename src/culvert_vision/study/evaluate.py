"""One job of the rig study: a rig design in one culvert (a diameter and a generated scene),
measured with the real planner (``planning.plan_viewpoints``, tiles included) on the
simulator's generated scenes and its timing model.

Figures of a job:

- ``reachable_share``: share of the wall above the water that camera-2 can image at or under
  the target resolution: a ring of small wall patches planned one by one (the barrel is the
  same along x, so one ring stands for the whole wall).
- ``defect_res_*_mm``, ``defect_obl_*_deg``: resolution (mm of wall per pixel at the patch's
  centre) and obliquity of the close-ups of the scene's defects (tiles included), median and
  90th percentile; ``defects_imaged``: share of defects with at least one close-up.
- ``tiles_per_defect``, ``closeups_per_m``: the effort.
- ``field_time_s``: walking (with the gait's start/stop per move, the paper's reverse moves),
  frames, slews, settling and captures of the whole scene, by the simulator's timing model.
- ``camera1_share_5mm``: share of the wall camera-1 sees at <= 5 mm/px from the waypoints.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from culvert_vision.core.defects import INVERT_KINDS
from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import CulvertCircle, wall_point
from culvert_vision.geometry.rig import Rig
from culvert_vision.planning import PlannerConfig, RoiTarget, load_planner_config, plan_viewpoints
from culvert_vision.planning.coverage import View, WallGrid, best_resolution, under_water
from culvert_vision.study.config import Lens, StudyConfig

#: Cells of the reachability ring around the wall.
RING_CELLS = 24
#: Side (m) of a ring cell's patch.
RING_PATCH_M = 0.04


def design_rig(base: Rig, d: dict[str, Any]) -> Rig:
    """The base rig with a design's gimbal limits, lenses, settle time and speed."""
    lens: Lens = d["lens"]
    f2 = lens.fx_px
    cam2 = PinholeCamera(
        lens.width_px, lens.height_px, f2, f2, lens.width_px / 2, lens.height_px / 2
    )
    c1 = base.camera1
    f1 = 0.5 * c1.width / math.tan(math.radians(d["camera1_hfov_deg"]) / 2)
    cam1 = PinholeCamera(c1.width, c1.height, f1, f1, c1.cx, c1.cy)
    pan, tilt = math.radians(d["pan_limit_deg"]), math.radians(d["tilt_limit_deg"])
    return dataclasses.replace(
        base,
        camera1=cam1,
        camera2=cam2,
        pan_limits_rad=(-pan, pan),
        tilt_limits_rad=(-tilt, tilt),
        settle_s=float(d["settle_s"]),
        base_speed_m_s=float(d["speed_m_s"]),
        name="study",
    )


@functools.lru_cache(maxsize=1)
def _shipped_study_planner() -> PlannerConfig:
    """The study's planner of the shipped config, read once a worker process."""
    return study_planner(load_planner_config())


def study_planner(cfg: PlannerConfig | None = None) -> PlannerConfig:
    """The shipped planner with a coarser stage-1 grid (6 deg, 0.1 m) and a shorter stage 2:
    the study plans thousands of patches; the figures it compares move little with the grid."""
    c = cfg or load_planner_config()
    return c.model_copy(
        update={
            "grid": c.grid.model_copy(
                update={"pan_step_deg": 6.0, "tilt_step_deg": 6.0, "x_step_m": 0.1}
            ),
            "stage2": c.stage2.model_copy(update={"max_iter": 10}),
        }
    )


def culvert_of(diameter_m: float, d: dict[str, Any]) -> CulvertCircle:
    """The culvert seen from the gimbal (the CCF's origin): centre below it by the mount's
    height over the invert less the radius, beside it by the lateral offset."""
    r = 0.5 * diameter_m
    return CulvertCircle(r, -float(d["mount_lateral_m"]), r - float(d["mount_height_m"]))


def resolution_at(
    rig: Rig, pose: tuple[float, float, float], p_S: np.ndarray, circle: CulvertCircle
) -> tuple[float, float]:
    """Resolution (mm/px) and obliquity (deg) of camera-2 at ``pose`` on the wall point p_S."""
    C = rig.camera2_centre_S(*pose)
    d = p_S - C
    rng = float(np.linalg.norm(d))
    n = np.array([0.0, circle.center_y_m - p_S[1], circle.center_z_m - p_S[2]])
    n /= max(float(np.linalg.norm(n)), 1e-12)
    cos_inc = max(-float(d @ n) / max(rng, 1e-9), 1e-3)
    f = rig.camera2.fx
    return rng / (f * math.sqrt(cos_inc)) * 1000.0, math.degrees(math.acos(min(cos_inc, 1.0)))


def _patch(circle: CulvertCircle, x: float, a: float, side: float, n: int = 3) -> np.ndarray:
    da = side / circle.radius_m
    X, A = np.meshgrid(
        np.linspace(x - side / 2, x + side / 2, n), np.linspace(a - da / 2, a + da / 2, n)
    )
    return wall_point(X.ravel(), A.ravel(), circle)


def reachable_share(
    rig: Rig, circle: CulvertCircle, water_z_m: float, target_mm: float, pcfg: PlannerConfig
) -> tuple[float, list[float]]:
    """Share of the ring's wall cells (above the water) camera-2 images at <= target, and each
    cell's best resolution (inf: unreachable)."""
    grid = WallGrid(0.0, 1.0, 1, RING_CELLS)
    wet = under_water(grid, circle, water_z_m)
    angles = grid.angle_centres
    x = 2.0
    rois = [
        RoiTarget(f"c{j}", _patch(circle, x, float(a), RING_PATCH_M)) for j, a in enumerate(angles)
    ]
    res = plan_viewpoints(rois, circle, x - 0.5, rig, pcfg).rois
    best = []
    for a, v in zip(angles, res, strict=True):
        if not v.feasible:
            best.append(math.inf)
            continue
        r, _ = resolution_at(
            rig, (v.pan_rad, v.tilt_rad, v.x_m), wall_point(x, float(a), circle), circle
        )
        best.append(r)
    b = np.asarray(best)
    dry = ~wet
    return float(((b <= target_mm) & dry).sum() / max(int(dry.sum()), 1)), best


def _scene_defects(cfg: StudyConfig, diameter_m: float, seed: int) -> list[Any]:
    return list(
        _wall_defects(
            seed, cfg.scene_length_m, cfg.defects_per_scene, diameter_m, cfg.water_depth_m
        )
    )


@functools.lru_cache(maxsize=16)
def _wall_defects(
    seed: int, length_m: float, n_defects: int, diameter_m: float, water_depth_m: float
) -> tuple[Any, ...]:
    """The wall defects of a generated scene (every geometry's job of one diameter and seed
    shares it: generated once a worker process)."""
    from culvert_vision.sim.scene import generate_scene

    sc = generate_scene(
        seed,
        length_m=length_m,
        n_defects=n_defects,
        diameter_m=diameter_m,
        water_depth_m=water_depth_m,
    )
    return tuple(d for d in sc.defects if d.kind not in INVERT_KINDS)


def _defect_target(df: Any, circle: CulvertCircle, n: int = 5) -> RoiTarget:
    X, A = np.meshgrid(
        np.linspace(df.x_min_m, df.x_max_m, n), np.linspace(df.angle_start_rad, df.angle_end_rad, n)
    )
    return RoiTarget(df.id, wall_point(X.ravel(), A.ravel(), circle))


def _field_time(
    rig: Rig, stops: list[tuple[float, float, float]], frames_x: list[float], length_m: float
) -> float:
    """The simulator's timing model over the visits in order (frames and stops by x)."""
    from culvert_vision.sim.robot import SimOptions

    o = SimOptions()
    t, x, pan, tilt = 0.0, 0.0, 0.0, 0.0
    events = sorted(
        [(fx, "frame", 0.0, 0.0) for fx in frames_x] + [(s[2], "stop", s[0], s[1]) for s in stops]
    )
    for ex, kind, p, q in events:
        dist = abs(ex - x)
        if dist > 1e-6:
            t += dist / rig.base_speed_m_s + o.gait_overhead_s
            x = ex
        if kind == "frame":
            t += o.camera1_capture_s
            continue
        swing = max(abs(p - pan), abs(q - tilt))
        t += swing / rig.slew_rad_s + (o.mech_settle_s if swing > 0 else 0.0)
        t += rig.settle_s + o.camera2_capture_s
        pan, tilt = p, q
    return t + abs(length_m - x) / rig.base_speed_m_s


def _camera1_share(
    rig: Rig, circle: CulvertCircle, frames_x: list[float], length_m: float, water_z: float
) -> float:
    views = [View(rig.camera1, rig.T_S_C1(fx), circle) for fx in frames_x]
    grid = WallGrid.of_length(length_m, 0.25, RING_CELLS)
    best = best_resolution(views, grid, rig.depth_range_m)
    dry = ~under_water(grid, circle, water_z)
    wall = np.broadcast_to(dry[None, :], best.shape)
    return float(((best <= 5.0) & wall).sum() / max(int(wall.sum()), 1))


#: Design keys that change only the field time (settle, speed): designs differing in them
#: share one planning job.
TIME_KEYS: tuple[str, ...] = ("settle_s", "speed_m_s")


def evaluate_job(job: dict[str, Any], cfg: StudyConfig, base: Rig) -> list[dict[str, Any]]:
    """The figures of the designs of one job in one culvert (``job``: ``designs``, sharing
    all but the time keys; ``diameter_m``; ``scene_seed``), one dict per design."""
    d = job["designs"][0]
    rig = design_rig(base, d)
    pcfg = _shipped_study_planner()
    circle = culvert_of(job["diameter_m"], d)
    water_z = circle.center_z_m - circle.radius_m + cfg.water_depth_m
    share, _ = reachable_share(rig, circle, water_z, cfg.target.mm_per_px, pcfg)
    defects = _scene_defects(cfg, job["diameter_m"], job["scene_seed"])
    L = cfg.scene_length_m
    frames_x = [float(x) for x in np.arange(0.0, L - 1e-9, cfg.waypoint_spacing_m)]
    res_mm: list[float] = []
    obl: list[float] = []
    tiles: list[int] = []
    stops: list[tuple[float, float, float]] = []
    for x0 in frames_x:
        mine = [df for df in defects if x0 <= df.x_min_m < x0 + cfg.waypoint_spacing_m]
        if not mine:
            continue
        plan = plan_viewpoints([_defect_target(df, circle) for df in mine], circle, x0, rig, pcfg)
        stops += [(s.pan_rad, s.tilt_rad, s.x_m) for s in plan.schedule]
        for df, v in zip(mine, plan.rois, strict=True):
            _defect_views(df, v, rig, circle, res_mm, obl, tiles)

    def pct(v: list[float], q: float) -> float | None:
        return float(np.percentile(v, q)) if v else None

    common = {
        "reachable_share": share,
        "defects": len(defects),
        "defects_imaged": len(tiles) / max(len(defects), 1),
        "defect_res_median_mm": pct(res_mm, 50),
        "defect_res_p90_mm": pct(res_mm, 90),
        "defect_obl_median_deg": pct(obl, 50),
        "defect_obl_p90_deg": pct(obl, 90),
        "tiles_per_defect": float(np.mean(tiles)) if tiles else 0.0,
        "closeups_per_m": len(stops) / L,
        "camera1_share_5mm": _camera1_share(rig, circle, frames_x, L, water_z),
    }
    out = []
    for dd in job["designs"]:
        r = design_rig(base, dd)
        out.append({**common, "field_time_s": float(_field_time(r, stops, frames_x, L))})
    return out


def _defect_views(
    df: Any,
    v: Any,
    rig: Rig,
    circle: CulvertCircle,
    res_mm: list[float],
    obl: list[float],
    tiles: list[int],
) -> None:
    """Append the resolution and obliquity of a defect's close-ups (each tile at its own
    centre) and its number of close-ups, if it has any."""
    poses = [(t.pan_rad, t.tilt_rad, t.x_m) for t in v.tiles if t.feasible]
    if not v.tiles and v.feasible:
        poses = [(v.pan_rad, v.tilt_rad, v.x_m)]
    if not poses:
        return
    tiles.append(len(poses))
    c = wall_point(df.x_center_m, df.angle_center_rad, circle)
    for p in poses:
        at = c if len(poses) == 1 else _tile_centre(v, p, circle)
        r, o = resolution_at(rig, p, at, circle)
        res_mm.append(r)
        obl.append(o)


def _tile_centre(v: Any, pose: tuple[float, float, float], circle: CulvertCircle) -> np.ndarray:
    t = next(t for t in v.tiles if (t.pan_rad, t.tilt_rad, t.x_m) == pose)
    return wall_point(
        0.5 * (t.x_min_m + t.x_max_m), 0.5 * (t.angle_start_rad + t.angle_end_rad), circle
    )
