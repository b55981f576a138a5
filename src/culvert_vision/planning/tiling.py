"""Tiled close-ups: an ROI that no single camera-2 pose frames is covered by several.

The ROI's patch is unrolled (x along the barrel, s = arc at the culvert radius) and gridded
into cells of ``tiling.cell_m``. Candidate tiles are squares of the footprint camera-2 frames
with the margin at the standoff, shrunk by the overlap (so neighbouring images overlap by
that share), centred on a lattice over the patch and clipped to it. A greedy set cover
picks, again and again, the candidate that covers the most cells still uncovered, until the
target share is covered. The chosen tiles are planned in one batch by the viewpoint
optimiser, each as an ROI of its own; then every feasible tile's pose is checked against the
patch's cells (inside the image with the margin, within the range bounds, no ray through the
robot body) and the union of what the tiles image is the ROI's covered share. Tiles past
``tiling.max_tiles`` are listed, not planned ("tile limit"), so that the report can say why
part of the patch stays uncovered.

Pure numpy; no I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from culvert_vision.geometry.culvert import CulvertCircle, unroll, wall_point
from culvert_vision.geometry.rig import Rig
from culvert_vision.geometry.transforms import invert_transform
from culvert_vision.geometry.wallpatch import WallPatch
from culvert_vision.planning.config import PlannerConfig
from culvert_vision.planning.costs import CostModel, occluded, roi_geometry
from culvert_vision.planning.types import RoiTarget, TileResult, ViewpointResult

F64 = NDArray[np.float64]
#: Most cells a patch is gridded into (the cell grows past it).
MAX_CELLS = 6000
#: Wall points per side of a tile's target (the planner frames all of them).
TILE_POINTS = 5


@dataclass(frozen=True)
class Rect:
    """A rectangle on the unrolled wall: x (m) and arc s (m, at the culvert radius)."""

    x0: float
    x1: float
    s0: float
    s1: float

    def holds(self, x: F64, s: F64) -> NDArray[np.bool_]:
        """Which of the points (N,) lie in the rectangle (edges included, 1 um slack)."""
        e = 1e-6
        return (x >= self.x0 - e) & (x <= self.x1 + e) & (s >= self.s0 - e) & (s <= self.s1 + e)


@dataclass(frozen=True)
class Cells:
    """Cell centres of a patch grid, each (N,): x (m), s (m) and the cell's side (m)."""

    x: F64
    s: F64
    side_m: float

    @property
    def n(self) -> int:
        return int(self.x.shape[0])


def patch_rect(patch: WallPatch, radius_m: float) -> Rect:
    """The unrolled rectangle of a wall patch (s from the patch's start angle times R)."""
    return Rect(patch.x_min, patch.x_max, patch.a_start * radius_m, patch.a_end * radius_m)


def _axis_cells(lo: float, hi: float, c: float) -> F64:
    """Centres of cells of side ``c`` from ``lo`` (the last one, partial, centred on what is
    left up to ``hi``); one cell for a degenerate span."""
    n = max(1, int(np.ceil((hi - lo) / c - 1e-6)))
    centres = lo + (np.arange(n) + 0.5) * c
    centres[-1] = 0.5 * (lo + (n - 1) * c + max(hi, lo + (n - 1) * c))
    return centres


def grid_cells(rect: Rect, cell_m: float, max_cells: int = MAX_CELLS) -> Cells:
    """Cell centres covering ``rect``, cells of ``cell_m`` aligned on its start (doubled
    until there are at most ``max_cells``)."""
    if cell_m <= 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    c = cell_m
    while True:
        xs = _axis_cells(rect.x0, rect.x1, c)
        ss = _axis_cells(rect.s0, rect.s1, c)
        if xs.size * ss.size <= max_cells:
            break
        c *= 2.0
    X, S = np.meshgrid(xs, ss, indexing="ij")
    return Cells(X.ravel(), S.ravel(), c)


def candidate_tiles(rect: Rect, side_m: float, step_fraction: float = 0.25) -> list[Rect]:
    """Squares of ``side_m`` centred on a lattice over ``rect`` (step ``step_fraction`` of
    the side, anchored at the rectangle's start so that abutting tiles are candidates, plus
    one flush with its end), clipped to it; ordered by x, then s. A patch smaller than the
    side in a direction gets centres only at its middle in that direction."""
    if side_m <= 0:
        raise ValueError(f"tile side must be > 0, got {side_m}")
    h = 0.5 * side_m

    def centres(lo: float, hi: float) -> F64:
        if hi - lo <= side_m:
            return np.array([0.5 * (lo + hi)])
        step = step_fraction * side_m
        c = lo + h + step * np.arange(int(np.floor((hi - lo - side_m) / step + 1e-9)) + 1)
        return c if c[-1] >= hi - h - 1e-9 else np.append(c, hi - h)

    out = []
    for cx in centres(rect.x0, rect.x1):
        for cs in centres(rect.s0, rect.s1):
            out.append(
                Rect(
                    max(rect.x0, cx - h),
                    min(rect.x1, cx + h),
                    max(rect.s0, cs - h),
                    min(rect.s1, cs + h),
                )
            )
    return out


def greedy_cover(member: NDArray[np.bool_], target_share: float = 1.0) -> list[int]:
    """Greedy set cover: indices of rows of ``member`` (K candidates, N cells) that together
    cover at least ``target_share`` of the cells any candidate covers; each pick is the row
    covering most cells still uncovered, the first in the candidates' order (along the
    barrel) on ties."""
    if member.ndim != 2:
        raise ValueError(f"member must be (K, N), got shape {member.shape}")
    reachable = member.any(axis=0)
    goal = target_share * float(reachable.sum())
    covered = np.zeros(member.shape[1], dtype=bool)
    picks: list[int] = []
    while covered.sum() < goal - 1e-9:
        gain = (member & ~covered).sum(axis=1)
        k = int(np.argmax(gain))
        if gain[k] == 0:
            break
        picks.append(k)
        covered |= member[k]
    return picks


def tile_side_m(rig: Rig, cfg: PlannerConfig) -> float:
    """Side (m) of a square tile: what camera-2 frames inside the margin at the standoff
    across the image's short side, less the overlap."""
    cam = rig.camera2
    short = float(min(cam.width, cam.height))
    inner = short * (1.0 - 2.0 * cfg.margin_fraction)
    return inner / max(cam.fx, cam.fy) * cfg.standoff_m * (1.0 - cfg.tiling.overlap_fraction)


def cover_patch(
    rect: Rect, side_m: float, cell_m: float, target_share: float
) -> tuple[list[Rect], Cells]:
    """Tiles (ordered along the barrel, then around it) whose union covers ``target_share``
    of ``rect``'s cells, and those cells: at most ``cell_m``, a whole fraction of the
    candidates' lattice step (a quarter tile), so that every whole tile on the lattice holds
    the same number of cells and ties go to the tile that abuts the covered part."""
    # k cells a tile side, 4 * 2^m: grid_cells halves k to stay under its cap, and k stays
    # a multiple of the lattice's 4 steps a tile.
    k = 4 * 2 ** max(0, int(np.ceil(np.log2(side_m / 4 / cell_m) - 1e-9)))
    cells = grid_cells(rect, side_m / k)
    cands = candidate_tiles(rect, side_m)
    member = np.stack([c.holds(cells.x, cells.s) for c in cands])
    tiles = [cands[k] for k in greedy_cover(member, target_share)]
    tiles.sort(key=lambda t: (round(t.x0, 6), round(t.s0, 6)))
    return tiles, cells


def tile_points_S(t: Rect, circle: CulvertCircle, n: int = TILE_POINTS) -> F64:
    """An n x n grid of wall points (n*n, 3) over the tile, in the CCF."""
    X, S = np.meshgrid(np.linspace(t.x0, t.x1, n), np.linspace(t.s0, t.s1, n), indexing="ij")
    return wall_point(X.ravel(), S.ravel() / circle.radius_m, circle)


def imaged_cells(
    pose: F64, cells_S: F64, rig: Rig, cm: CostModel, cfg: PlannerConfig
) -> NDArray[np.bool_]:
    """Which wall points (N, 3) camera-2 at ``pose`` (pan, tilt, x) images: inside the image
    with the margin, within the range bounds, no ray through the robot body. (N,)."""
    T_C_S = invert_transform(rig.T_S_C2(pose[0], pose[1], pose[2]))
    p_C = cells_S @ T_C_S[:3, :3].T + T_C_S[:3, 3]
    uv, z = rig.camera2.project(p_C)
    m = cm.margin_px
    cam = rig.camera2
    with np.errstate(invalid="ignore"):
        inside = (
            (z > 0)
            & (uv[:, 0] >= m)
            & (uv[:, 0] <= cam.width - m)
            & (uv[:, 1] >= m)
            & (uv[:, 1] <= cam.height - m)
        )
    rng = np.linalg.norm(p_C, axis=1)
    q = cfg.quality
    ok = inside & (rng >= q.min_range_m) & (rng <= q.max_range_m)
    idx = np.flatnonzero(ok)
    if len(idx):
        n = len(idx)
        occ = occluded(
            np.full((n, 1), pose[0]),
            np.full((n, 1), pose[1]),
            np.full((n, 1), pose[2]),
            cells_S[idx][:, None, :],
            cells_S[idx],
            rig,
            cm,
        )[:, 0]
        ok[idx[occ]] = False
    return ok


@dataclass(frozen=True)
class TilePlan:
    """The tiles of one too-large ROI before planning: their targets (ids ``<roi>#T<k>``),
    rectangles, the patch's cells (in S, (N, 3)) and the index of the first unplanned tile."""

    roi_index: int
    targets: tuple[RoiTarget, ...]
    rects: tuple[Rect, ...]
    cells_S: F64
    cells: Cells
    n_planned: int


def prepare(
    index: int, roi: RoiTarget, circle: CulvertCircle, rig: Rig, cfg: PlannerConfig
) -> TilePlan:
    """The set cover of one ROI's patch (tiles past ``max_tiles`` kept, marked unplanned)."""
    rect = patch_rect(patch_of(roi, circle), circle.radius_m)
    tc = cfg.tiling
    side = tile_side_m(rig, cfg)
    rects, cells = cover_patch(rect, side, tc.cell_m, tc.target_share)
    targets = tuple(
        RoiTarget(f"{roi.id}#T{k + 1}", tile_points_S(t, circle)) for k, t in enumerate(rects)
    )
    cells_S = wall_point(cells.x, cells.s / circle.radius_m, circle)
    return TilePlan(index, targets, tuple(rects), cells_S, cells, min(len(rects), tc.max_tiles))


def tile_results(
    tp: TilePlan,
    planned: Sequence[ViewpointResult],
    stop_pose: dict[str, F64],
    rig: Rig,
    circle: CulvertCircle,
    cm: CostModel,
    cfg: PlannerConfig,
) -> tuple[list[TileResult], float]:
    """Per tile its result (feasible, reason, the pose of the stop that images it, the share
    of the patch that close-up covers) and the share of the patch the tiles cover together.
    ``stop_pose`` maps a tile id to its stop's pose (pan, tilt, x): a stop may serve several
    tiles (or other ROIs) from one pose."""
    covered = np.zeros(tp.cells.n, dtype=bool)
    out: list[TileResult] = []
    R = circle.radius_m
    nan = float("nan")
    for k, (t, rect) in enumerate(zip(tp.targets, tp.rects, strict=True)):
        a0, a1 = rect.s0 / R, rect.s1 / R
        if k >= tp.n_planned:
            reason = (
                f"tile limit: the patch needs more than tiling.max_tiles = {tp.n_planned} "
                "close-ups; this tile was not planned"
            )
            out.append(
                TileResult(t.id, False, reason, nan, nan, nan, rect.x0, rect.x1, a0, a1, 0.0)
            )
            continue
        v = planned[k]
        pose = stop_pose.get(t.id)
        share = 0.0
        if v.feasible and pose is not None:
            own = imaged_cells(pose, tp.cells_S, rig, cm, cfg)
            covered |= own
            share = float(own.mean())
        else:
            pose = np.array([v.pan_rad, v.tilt_rad, v.x_m])
        out.append(
            TileResult(
                t.id,
                bool(v.feasible and t.id in stop_pose),
                v.reason,
                float(pose[0]),
                float(pose[1]),
                float(pose[2]),
                rect.x0,
                rect.x1,
                a0,
                a1,
                share,
            )
        )
    return out, float(covered.mean()) if tp.cells.n else 0.0


def parent_result(
    base: ViewpointResult, tiles: list[TileResult], share: float, planned: Sequence[ViewpointResult]
) -> ViewpointResult:
    """The too-large ROI's result with its tiles: feasible when any tile is, with the first
    feasible tile's pose and terms; else infeasible, the reason naming the tiles' reasons."""
    first = next((p for p in planned if p.feasible), None)
    if first is None:
        why = sorted({(t.reason or "").split(":")[0] for t in tiles})
        reason = f"{base.reason}; none of its {len(tiles)} tiles could be imaged ({', '.join(why)})"
        return replace(base, reason=reason, tiles=tuple(tiles), covered_share=share)
    terms = dict(first.terms)
    terms.update(n_tiles=float(len(tiles)), covered_share=share)
    return replace(
        base,
        feasible=True,
        reason=None,
        pan_rad=first.pan_rad,
        tilt_rad=first.tilt_rad,
        x_m=first.x_m,
        cost=first.cost,
        terms=terms,
        tiles=tuple(tiles),
        covered_share=share,
    )


def patch_of(roi: RoiTarget, circle: CulvertCircle) -> WallPatch:
    pts, _, _ = roi_geometry(roi.points_S, circle)
    xa = unroll(pts, circle)
    return WallPatch.covering(xa[:, 0], xa[:, 1])


def fine_share(
    v: ViewpointResult, roi: RoiTarget, circle: CulvertCircle, rig: Rig, cfg: PlannerConfig
) -> float:
    """Share of the ROI's patch that camera-2 at ``v``'s pose sees at or under
    ``tiling.fine_mm_per_px`` (resolution as in the coverage map: range / (f sqrt(cos
    incidence)), inside the image with the margin, within the range bounds); cells it does
    not see count as coarse."""
    from culvert_vision.planning.coverage import View, WallGrid, view_resolution

    fine = cfg.tiling.fine_mm_per_px
    if fine is None:
        return 1.0
    p = patch_of(roi, circle)
    cell = max(cfg.tiling.cell_m, 0.02)
    nx = max(1, int(np.ceil((p.x_max - p.x_min) / cell - 1e-9)))
    n_around = max(4, int(np.ceil(2 * np.pi * circle.radius_m / cell)))
    grid = WallGrid(p.x_min, (p.x_max - p.x_min) / nx if p.x_max > p.x_min else cell, nx, n_around)
    cam = rig.camera2
    T_S_C = rig.T_S_C2(v.pan_rad, v.tilt_rad, v.x_m)
    margin = cfg.margin_fraction * min(cam.width, cam.height)
    q = cfg.quality
    res = view_resolution(View(cam, T_S_C, circle), grid, (q.min_range_m, q.max_range_m), margin)
    width = p.a_end - p.a_start
    inside = np.mod(grid.angle_centres - p.a_start, 2 * np.pi) <= width + 1e-9
    if not inside.any():  # a patch thinner than a cell: the cells nearest its middle
        mid = np.mod(p.a_start + 0.5 * width, 2 * np.pi)
        inside = np.abs(np.angle(np.exp(1j * (grid.angle_centres - mid)))) <= np.pi / n_around
    return float((res[:, inside] <= fine).mean())


def needs_tiles(
    v: ViewpointResult,
    roi: RoiTarget,
    circle: CulvertCircle,
    side_m: float,
    robot_x_m: float,
    rig: Rig,
    cfg: PlannerConfig,
) -> bool:
    """Whether tiles should image an ROI larger than one tile: when no single pose frames it
    (too large, or out of reach framing it whole), or when the single pose that does sees
    less than ``tiling.min_fine_share`` of its patch at ``tiling.fine_mm_per_px`` or finer
    (:func:`fine_share`: a long ROI framed from afar, its far end at grazing range), or, with
    ``tiling.tile_far_single_views``, whenever that pose is beyond the standoff's merge
    tolerance. ROIs whose near end
    lies more than ``tiling.max_distance_m`` ahead are left to a nearer waypoint: from afar
    their extent along the barrel is poorly known (camera-1 sees the wall at grazing angles)."""
    p = patch_of(roi, circle)
    if max(p.x_max - p.x_min, (p.a_end - p.a_start) * circle.radius_m) <= side_m:
        return False
    if p.x_min - robot_x_m > cfg.tiling.max_distance_m:
        return False
    reason = v.reason or ""
    if v.feasible:
        if cfg.tiling.tile_far_single_views:
            far = cfg.standoff_m * (1.0 + cfg.quality.merge_range_tolerance)
            return bool(v.terms.get("range_m", 0.0) > far)
        return fine_share(v, roi, circle, rig, cfg) < cfg.tiling.min_fine_share
    return reason.startswith("too large") or (
        reason.startswith("out of reach") and "frames" in reason
    )
