"""Two-stage viewpoint optimiser (paper III-C), batched over ROIs.

Stage 1 evaluates J1 on a grid over (pan, tilt, x) for all ROIs at once. The grid's axial
coordinate is relative to each ROI's centre (x = x_roi + delta), so one set of rotations and
offsets serves the whole batch and the camera-frame points separate into
``R^T (p - x_roi e_x) - delta R^T e_x - t_C``: a rotation per grid orientation and a
broadcast subtraction per offset. The per-point work runs in float32, points first (long
vector reductions), in chunks of orientations small enough to stay in cache (40k elements:
~160 kB per array, whatever the number of ROIs). Poses outside the travel window are masked.
The best grid pose whose rays to the ROI miss the robot's body seeds stage 2, L-BFGS-B on J2
(J1 plus the move and translation terms against the seed) with a gradient from one
vectorised evaluation of the seven central-difference poses.

A pose counts as imaging an ROI when every point lies inside the image with the margin, no
ray to the ROI crosses the body keep-out, the range lies within the quality bounds and the
view is not too oblique. When the cost's optimum misses a bound, the best grid pose that meets
them all is refined instead; when none does, the ROI is infeasible and the reason names the
first bound that no pose meets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.geometry.rig import Rig
from culvert_vision.planning._threads import single_blas_thread
from culvert_vision.planning.config import PlannerConfig
from culvert_vision.planning.costs import (
    J1_TERMS,
    CostModel,
    RoiBatch,
    camera_axis_S,
    camera_centre_S,
    image_terms,
    make_batch,
    occluded,
    pose_terms,
    roi_geometry,
    rotation_S_C2,
    weighted,
)
from culvert_vision.planning.types import PlanResult, RoiTarget, Stop, ViewpointResult

F64 = NDArray[np.float64]
#: Added to J2 for a pose whose rays to the ROI cross the body keep-out.
OCCLUSION_PENALTY = 1e3
#: Grid poses whose occlusion is checked before falling back to checking them all.
TOP_K = 64
#: Elements per stage-1 chunk (ROIs x orientations x offsets x points), bounding memory.
CHUNK_ELEMENTS = 40_000


@dataclass(frozen=True)
class Grid:
    """Stage-1 grid: pans (Np,), tilts (Nt,), axial offsets from the ROI centre (Nx,)."""

    pans: F64
    tilts: F64
    deltas: F64

    @classmethod
    def build(cls, rig: Rig, cfg: PlannerConfig, refine: int = 1) -> Grid:
        g = cfg.grid

        def axis(lo: float, hi: float, step: float) -> F64:
            n = max(2, int(np.ceil((hi - lo) / step * refine - 1e-9)) + 1)
            return np.linspace(lo, hi, n)

        pans = axis(*rig.pan_limits_rad, np.deg2rad(g.pan_step_deg))
        tilts = axis(*rig.tilt_limits_rad, np.deg2rad(g.tilt_step_deg))
        deltas = axis(-cfg.quality.max_range_m, g.x_ahead_m, g.x_step_m)
        return cls(pans, tilts, deltas)

    @property
    def shape(self) -> tuple[int, int, int]:
        return (len(self.pans), len(self.tilts), len(self.deltas))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


@dataclass
class GridEval:
    """Stage-1 results per ROI and grid pose (R, No, Nx) with No = Np * Nt orientations."""

    pan: F64  # (No,)
    tilt: F64  # (No,)
    x: F64  # (R, Nx) absolute axial positions
    j1: F64  # (R, No, Nx), inf outside the travel window
    edge: F64 | None  # (R, No, Nx) smallest margin of the (subsampled) points, px
    range_m: F64  # (R, No, Nx)
    cos_obl: F64  # (R, No) cosine between the optical axis and -normal
    in_window: NDArray[np.bool_]  # (R, Nx)


def evaluate_grid(
    batch: RoiBatch,
    grid: Grid,
    window: tuple[float, float],
    cm: CostModel,
    *,
    want_edge: bool = False,
    dtype: type = np.float32,
) -> GridEval:
    """J1 over the grid for every ROI of the batch (vectorised, chunked over orientations).

    The per-point work runs in ``dtype`` (float32 by default: the grid only seeds stage 2,
    and every reported figure is recomputed in float64); J1 itself is stored as float64.
    """
    P, T = np.meshgrid(grid.pans, grid.tilts, indexing="ij")
    pan, tilt = P.ravel(), T.ravel()
    Rot = rotation_S_C2(pan, tilt)  # (No, 3, 3)
    xc = batch.centre[:, 0]  # (R,)
    p_loc = batch.points.copy()
    p_loc[..., 0] -= xc[:, None]
    x_abs = xc[:, None] + grid.deltas[None, :]  # (R, Nx)
    in_window = (x_abs >= window[0] - 1e-9) & (x_abs <= window[1] + 1e-9)
    t_C = [float(v) for v in cm.t_C]
    nR, nO, nX, nM = batch.n, len(pan), len(grid.deltas), batch.points.shape[1]
    j1 = np.empty((nR, nO, nX))
    edge = np.empty((nR, nO, nX)) if want_edge else None
    chunk = max(1, CHUNK_ELEMENTS // max(1, nR * nX * nM))
    # Layout (M, R, k, Nx): points first, so the reductions over them are long vector ops.
    w_pts: NDArray[Any] = batch.weights.T[:, :, None, None].astype(dtype)
    d: NDArray[Any] = grid.deltas.astype(dtype)
    w = [float(v) for v in cm.w]
    for k0 in range(0, nO, chunk):
        Rk = Rot[k0 : k0 + chunk]  # (k, 3, 3)
        # A[j] (M, R, k) = p_loc . column j;  b[:, j] (k,) = e_x . column j.
        A = np.einsum("rmi,kij->jmrk", p_loc, Rk).astype(dtype)[..., None]
        b = Rk[:, 0, :].astype(dtype)[:, None, :] * d[None, :, None]  # (k, Nx, 3)
        X = A[0] - (b[..., 0] + t_C[0])
        Y = A[1] - (b[..., 1] + t_C[1])
        Z = A[2] - (b[..., 2] + t_C[2])
        cov, ctr, size, e = image_terms(X, Y, Z, w_pts, cm, axis=0, want_edge=want_edge)
        j1[:, k0 : k0 + chunk] = w[0] * cov + w[1] * ctr + w[2] * size
        if edge is not None and e is not None:
            edge[:, k0 : k0 + chunk] = e
    # Orientation-only and offset-only terms, broadcast.
    zc = camera_axis_S(pan, tilt)  # (No, 3)
    cos_obl = -(batch.normal @ zc.T)  # (R, No)
    obl = (1.0 - cos_obl) ** 2
    C0 = camera_centre_S(pan, tilt, np.zeros_like(pan), cm)  # (No, 3) at x = 0
    rel = batch.centre[:, None, None, :] - C0[None, :, None, :]  # (R, No, 1, 3)
    rel = np.broadcast_to(rel, (nR, nO, nX, 3)).copy()
    rel[..., 0] -= x_abs[:, None, :]
    range_m = np.linalg.norm(rel, axis=-1)
    rterm = ((range_m - cm.standoff_m) / cm.standoff_m) ** 2
    j1 += w[3] * obl[:, :, None] + w[4] * rterm
    j1[~np.broadcast_to(in_window[:, None, :], j1.shape)] = np.inf
    return GridEval(pan, tilt, x_abs, j1, edge, range_m, cos_obl, in_window)


# -- stage 2 ---------------------------------------------------------------------------------


@dataclass
class _Problem:
    """One ROI's stage-2 problem in scaled variables (pan/dpan, tilt/dtilt, x/dx)."""

    batch: RoiBatch  # a single ROI
    cm: CostModel
    rig: Rig
    scale: F64  # (3,)
    seed: F64  # (3,) unscaled
    w_move: float
    w_trans: float
    h: F64  # (3,) finite-difference steps, unscaled

    def j1_and_occ(self, poses: F64) -> tuple[F64, NDArray[np.bool_]]:
        """J1 (K,) and occlusion (K,) at unscaled poses (K, 3)."""
        pan, tilt, x = poses[None, :, 0], poses[None, :, 1], poses[None, :, 2]
        terms, _ = pose_terms(pan, tilt, x, self.batch, self.cm)
        occ = occluded(pan, tilt, x, self.batch.points, self.batch.centre, self.rig, self.cm)
        return weighted(terms, self.cm)[0], occ[0]

    def moves(self, q: F64) -> tuple[float, F64]:
        """Move + translation terms (weighted) and their gradient in unscaled units."""
        dv = (q - self.seed) / self.scale
        wv = np.array([self.w_move, self.w_move, self.w_trans])
        return float(np.sum(wv * dv * dv)), 2.0 * wv * dv / self.scale

    def fun(self, z: F64) -> tuple[float, F64]:
        q = z * self.scale
        poses = np.repeat(q[None, :], 7, axis=0)
        for i in range(3):
            poses[1 + 2 * i, i] += self.h[i]
            poses[2 + 2 * i, i] -= self.h[i]
        j1, occ = self.j1_and_occ(poses)
        j1 = j1 + OCCLUSION_PENALTY * occ
        grad = np.array([(j1[1 + 2 * i] - j1[2 + 2 * i]) / (2 * self.h[i]) for i in range(3)])
        m, gm = self.moves(q)
        return float(j1[0] + m), (grad + gm) * self.scale

    def j2(self, q: F64) -> float:
        j1, occ = self.j1_and_occ(q[None, :])
        return float(j1[0] + OCCLUSION_PENALTY * occ[0] + self.moves(q)[0])


def refine(
    batch1: RoiBatch,
    seed: F64,
    bounds: list[tuple[float, float]],
    rig: Rig,
    cm: CostModel,
    cfg: PlannerConfig,
) -> tuple[F64, float, float]:
    """Stage 2 for one ROI from ``seed`` (pan, tilt, x). Returns the pose, J2 there and J2 at
    the seed; the returned pose is the seed whenever L-BFGS-B does not improve J2."""
    tol = cfg.tolerances
    scale = np.array([np.deg2rad(tol.pan_deg), np.deg2rad(tol.tilt_deg), tol.x_m])
    h = np.array([cfg.stage2.fd_step_rad, cfg.stage2.fd_step_rad, cfg.stage2.fd_step_m])
    prob = _Problem(
        batch1, cm, rig, scale, seed.copy(), cfg.weights.move, cfg.weights.translation, h
    )
    j_seed = prob.j2(seed)
    if cfg.stage2.max_iter == 0:
        return seed, j_seed, j_seed
    sb = [(lo / s, hi / s) for (lo, hi), s in zip(bounds, scale, strict=True)]
    # Keep the finite-difference poses inside the bounds (they need not be, but the limits
    # are the limits).
    z0 = np.clip(seed / scale, [b[0] for b in sb], [b[1] for b in sb])
    with single_blas_thread():
        res = minimize(
            prob.fun,
            z0,
            jac=True,
            method="L-BFGS-B",
            bounds=sb,
            options={"maxiter": cfg.stage2.max_iter, "ftol": 1e-12, "gtol": 1e-9},
        )
    q = np.asarray(res.x) * scale
    j = prob.j2(q)
    if not np.isfinite(j) or j > j_seed:
        return seed, j_seed, j_seed
    return q, j, j_seed


# -- checks and reasons ----------------------------------------------------------------------


@dataclass(frozen=True)
class _Quality:
    """Quality figures of K poses for all of one ROI's points: arrays of shape (K,)."""

    edge_px: F64
    range_m: F64
    obliquity_deg: F64
    occluded: NDArray[np.bool_]
    j1: F64
    terms: F64  # (5, K)


def _quality(poses: F64, pts: F64, centre: F64, normal: F64, rig: Rig, cm: CostModel) -> _Quality:
    """Quality of poses (K, 3) (or one pose (3,)) for all of an ROI's clipped points (M, 3)."""
    q = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    b = RoiBatch(pts[None], np.full((1, len(pts)), 1.0 / len(pts)), centre[None], normal[None])
    pan, tilt, x = q[None, :, 0], q[None, :, 1], q[None, :, 2]
    terms, edge = pose_terms(pan, tilt, x, b, cm)
    occ = occluded(pan, tilt, x, b.points, b.centre, rig, cm)
    C = camera_centre_S(pan, tilt, x, cm)[0]
    zc = camera_axis_S(pan, tilt)[0]
    cos_obl = np.clip(-(zc @ normal), -1.0, 1.0)
    return _Quality(
        edge_px=edge[0],
        range_m=np.linalg.norm(centre[None, :] - C, axis=-1),
        obliquity_deg=np.rad2deg(np.arccos(cos_obl)),
        occluded=occ[0],
        j1=weighted(terms, cm)[0],
        terms=terms[:, 0, :],
    )


def _failures(q: _Quality, cm: CostModel, cfg: PlannerConfig) -> list[str | None]:
    """Per pose, the first quality bound it misses (a reason code), or None."""
    qb = cfg.quality
    checks = (
        (q.edge_px < cm.margin_px - 0.5, "out of reach"),
        (q.occluded, "occluded by the robot body"),
        (q.range_m < qb.min_range_m, "too close"),
        (q.range_m > qb.max_range_m, "too far"),
        (q.obliquity_deg > qb.max_obliquity_deg, "too oblique"),
    )
    out: list[str | None] = []
    for k in range(len(q.j1)):
        out.append(next((code for bad, code in checks if bad[k]), None))
    return out


def _best_on_segments(
    start: F64,
    ends: list[F64],
    pts: F64,
    centre: F64,
    normal: F64,
    rig: Rig,
    cm: CostModel,
    cfg: PlannerConfig,
    n: int = 33,
) -> F64:
    """The lowest-J1 pose meeting every quality bound on the segments from ``start`` (which
    meets them) towards each of ``ends``: where the soft coverage's optimum sits just past the
    margin, this finds the pose at the margin."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    poses = np.concatenate([start[None]] + [start + t * (e - start) for e in ends])
    q = _quality(poses, pts, centre, normal, rig, cm)
    ok = np.array([f is None for f in _failures(q, cm, cfg)])
    if not ok.any():
        return start
    j = np.where(ok, q.j1, np.inf)
    return np.asarray(poses[int(np.argmin(j))])


def _qualified_grid(
    ev: GridEval,
    r: int,
    batch: RoiBatch,
    rig: Rig,
    cm: CostModel,
    cfg: PlannerConfig,
    window: tuple[float, float],
) -> tuple[NDArray[np.bool_] | None, str | None]:
    """The grid poses of ROI r that meet every quality bound, or None and the reason."""
    qb = cfg.quality
    win = np.broadcast_to(ev.in_window[r][None, :], ev.j1[r].shape)
    span = f"x in [{window[0]:.2f}, {window[1]:.2f}] m"
    if not win.any():
        return None, (
            f"out of reach: no pose within the travel window {span} is within "
            f"{qb.max_range_m:.2f} m of the ROI"
        )
    assert ev.edge is not None
    frames = win & (ev.edge[r] >= cm.margin_px - 0.5)
    if not frames.any():
        pts = batch.points[r]
        extent = float(np.max(np.linalg.norm(pts[:, None] - pts[None], axis=-1)))
        fov_m = (cm.scale_px - 2 * cm.margin_px) / max(cm.fx, cm.fy) * qb.max_range_m
        if extent > fov_m:
            return None, (
                f"too large: the ROI spans {extent:.2f} m; camera-2 frames at most "
                f"{fov_m:.2f} m with the margin at the {qb.max_range_m:.2f} m maximum range"
            )
        return None, (
            "out of reach: no pose within the gimbal limits and the travel window "
            f"{span} frames the whole ROI with the margin"
        )
    io, ix = np.nonzero(frames)
    occ = np.zeros(len(io), dtype=bool)
    step = 4096
    for s in range(0, len(io), step):
        sl = slice(s, s + step)
        occ[sl] = occluded(
            ev.pan[io[sl]][None],
            ev.tilt[io[sl]][None],
            ev.x[r][ix[sl]][None],
            batch.points[r : r + 1],
            batch.centre[r : r + 1],
            rig,
            cm,
        )[0]
    ok = ~occ
    if not ok.any():
        return None, (
            "occluded by the robot body: every pose that frames the ROI looks through the "
            "body keep-out"
        )
    rng = ev.range_m[r][io, ix]
    ok &= rng >= qb.min_range_m
    if not ok.any():
        return None, (
            f"too close: every unobstructed pose that frames the ROI is nearer than "
            f"{qb.min_range_m:.2f} m"
        )
    ok &= rng <= qb.max_range_m
    if not ok.any():
        return None, (
            f"too far: every unobstructed pose that frames the ROI is farther than "
            f"{qb.max_range_m:.2f} m"
        )
    obl = np.rad2deg(np.arccos(np.clip(ev.cos_obl[r][io], -1.0, 1.0)))
    ok &= obl <= qb.max_obliquity_deg
    if not ok.any():
        return None, (
            f"too oblique: every usable pose views the ROI more than "
            f"{qb.max_obliquity_deg:.0f} deg off its normal"
        )
    mask = np.zeros(ev.j1[r].shape, dtype=bool)
    mask[io[ok], ix[ok]] = True
    return mask, None


def _seed_from_grid(
    ev: GridEval, r: int, batch: RoiBatch, rig: Rig, cm: CostModel, mask: NDArray[np.bool_] | None
) -> F64 | None:
    """Best unoccluded grid pose of ROI r (within ``mask`` if given), or None."""
    j = ev.j1[r].ravel()
    if mask is not None:
        j = np.where(mask.ravel(), j, np.inf)
    finite = np.isfinite(j)
    if not finite.any():
        return None
    nX = ev.j1.shape[2]
    k = min(TOP_K, int(finite.sum()))
    cand = np.argpartition(j, k - 1)[:k] if k < len(j) else np.arange(len(j))
    cand = cand[np.argsort(j[cand])]
    cand = cand[np.isfinite(j[cand])]
    for attempt in (cand, np.flatnonzero(finite)):
        io, ix = np.divmod(attempt, nX)
        occ = occluded(
            ev.pan[io][None],
            ev.tilt[io][None],
            ev.x[r][ix][None],
            batch.points[r : r + 1],
            batch.centre[r : r + 1],
            rig,
            cm,
        )[0]
        free = np.flatnonzero(~occ)
        if len(free):
            best = attempt[free[np.argmin(j[attempt[free]])]]
            bo, bx = divmod(int(best), nX)
            return np.array([ev.pan[bo], ev.tilt[bo], ev.x[r][bx]])
    return None


# -- public API ------------------------------------------------------------------------------


def travel_window(robot_x_m: float, cfg: PlannerConfig) -> tuple[float, float]:
    """The axial interval the planner may choose x from."""
    t = cfg.travel
    return (robot_x_m - t.reverse_tolerance_m, robot_x_m + t.max_advance_m)


def _result(
    roi_id: str,
    pose: F64,
    pts: F64,
    centre: F64,
    normal: F64,
    reason: str | None,
    rig: Rig,
    cm: CostModel,
) -> ViewpointResult:
    q = _quality(pose, pts, centre, normal, rig, cm)
    t = {name: float(v) for name, v in zip(J1_TERMS, q.terms[:, 0], strict=True)}
    t.update(
        range_m=float(q.range_m[0]),
        obliquity_deg=float(q.obliquity_deg[0]),
        min_margin_px=float(q.edge_px[0]),
    )
    return ViewpointResult(
        roi_id,
        reason is None,
        reason,
        float(pose[0]),
        float(pose[1]),
        float(pose[2]),
        float(q.j1[0]),
        t,
    )


#: Keys of ``ViewpointResult.terms``: the J1 terms, then diagnostics.
TERM_KEYS: tuple[str, ...] = (*J1_TERMS, "range_m", "obliquity_deg", "min_margin_px")


def _infeasible(roi_id: str, reason: str) -> ViewpointResult:
    """No pose to report at all: NaN pose, cost and terms (null in JSON), same keys."""
    nan = float("nan")
    return ViewpointResult(roi_id, False, reason, nan, nan, nan, nan, dict.fromkeys(TERM_KEYS, nan))


def plan_batch(
    rois: Sequence[RoiTarget],
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    cfg: PlannerConfig,
) -> list[ViewpointResult]:
    """Viewpoints for ROIs (input order); never raises for an infeasible ROI."""
    cm = CostModel.build(rig, cfg)
    window = travel_window(robot_x_m, cfg)
    out: list[ViewpointResult | None] = [None] * len(rois)
    live = [i for i, r in enumerate(rois) if len(r.points_S) > 0]
    for i, roi in enumerate(rois):
        if len(roi.points_S) == 0:
            out[i] = _infeasible(roi.id, "no points: the ROI has no 3D points to plan for")
    if live:
        batch = make_batch([rois[i].points_S for i in live], circle, cfg.max_points)
        grid = Grid.build(rig, cfg)
        ev = evaluate_grid(batch, grid, window, cm)
        bounds = [rig.pan_limits_rad, rig.tilt_limits_rad, window]
        for r, i in enumerate(live):
            out[i] = _plan_one(rois[i], r, batch, ev, grid, window, bounds, circle, rig, cm, cfg)
    return [o for o in out if o is not None]


def _plan_one(
    roi: RoiTarget,
    r: int,
    batch: RoiBatch,
    ev: GridEval,
    grid: Grid,
    window: tuple[float, float],
    bounds: list[tuple[float, float]],
    circle: CulvertCircle,
    rig: Rig,
    cm: CostModel,
    cfg: PlannerConfig,
) -> ViewpointResult:
    pts, centre, normal = roi_geometry(roi.points_S, circle)
    one = batch.take([r])

    def meets(pose: F64) -> bool:
        return _failures(_quality(pose, pts, centre, normal, rig, cm), cm, cfg)[0] is None

    seed = _seed_from_grid(ev, r, batch, rig, cm, None)
    pose = None
    if seed is not None:
        pose, _, _ = refine(one, seed, bounds, rig, cm, cfg)
        if meets(pose):
            return _result(roi.id, pose, pts, centre, normal, None, rig, cm)
    # The cost's optimum misses a quality bound: look for grid poses that meet them all
    # (the grid again for this ROI alone, now with every pose's margin).
    ev1 = evaluate_grid(one, grid, window, cm, want_edge=True)
    mask, reason = _qualified_grid(ev1, 0, one, rig, cm, cfg, window)
    if mask is not None:
        seed2 = _seed_from_grid(ev1, 0, one, rig, cm, mask)
        if seed2 is not None and meets(seed2):
            pose2, _, _ = refine(one, seed2, bounds, rig, cm, cfg)
            if meets(pose2):
                return _result(roi.id, pose2, pts, centre, normal, None, rig, cm)
            ends = [pose2] if pose is None else [pose2, pose]
            best = _best_on_segments(seed2, ends, pts, centre, normal, rig, cm, cfg)
            return _result(roi.id, best, pts, centre, normal, None, rig, cm)
        reason = "out of reach: no grid pose meets every quality bound with all ROI points"
    attempt = pose if pose is not None else seed
    if attempt is None:
        return _infeasible(roi.id, reason or "out of reach")
    return _result(roi.id, attempt, pts, centre, normal, reason or "out of reach", rig, cm)


def _tile_too_large(
    rois: Sequence[RoiTarget],
    results: list[ViewpointResult],
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    cfg: PlannerConfig,
) -> tuple[list[Any], list[RoiTarget], list[ViewpointResult]]:
    """Tile every ROI that no single close-up frames (all tiles of all of them planned in one
    batch). Returns each tiled ROI's tile plan with its tiles' results, and the targets and
    results the schedule is built from (tiles in place of their ROI)."""
    from culvert_vision.planning import tiling

    side = tiling.tile_side_m(rig, cfg)
    big = [
        i
        for i, v in enumerate(results)
        if cfg.tiling.enabled and tiling.needs_tiles(v, rois[i], circle, side, robot_x_m, rig, cfg)
    ]
    if not big:
        return [], list(rois), results
    plans = [tiling.prepare(i, rois[i], circle, rig, cfg) for i in big]
    planned = plan_batch(
        [t for tp in plans for t in tp.targets[: tp.n_planned]], circle, robot_x_m, rig, cfg
    )
    s_rois = [r for i, r in enumerate(rois) if i not in big]
    s_results = [v for i, v in enumerate(results) if i not in big]
    tiled: list[Any] = []
    k = 0
    for tp in plans:
        mine = planned[k : k + tp.n_planned]
        k += tp.n_planned
        tiled.append((tp, mine))
        s_rois += tp.targets[: tp.n_planned]
        s_results += mine
    return tiled, s_rois, s_results


def _finish_tiles(
    rois: Sequence[RoiTarget],
    results: list[ViewpointResult],
    tiled: list[Any],
    schedule: list[Stop],
    circle: CulvertCircle,
    rig: Rig,
    cfg: PlannerConfig,
) -> tuple[list[ViewpointResult], list[Stop]]:
    """The tiled ROIs' results from the poses of the stops that image their tiles (a stop
    may frame several tiles), and the schedule with tile ids replaced by their ROI's."""
    from culvert_vision.planning import tiling

    if not tiled:
        return results, schedule
    cm = CostModel.build(rig, cfg)
    stop_pose = {i: np.array([s.pan_rad, s.tilt_rad, s.x_m]) for s in schedule for i in s.roi_ids}
    out = list(results)
    parent: dict[str, str] = {}
    single: list[Stop] = []
    for tp, mine in tiled:
        tiles, share = tiling.tile_results(tp, mine, stop_pose, rig, circle, cm, cfg)
        own = results[tp.roi_index]
        parent.update({t.id: rois[tp.roi_index].id for t in tp.targets})
        if own.feasible and share < cfg.tiling.min_share_over_single:
            # The single (far) view frames all of it; tiles would leave part out: keep it.
            drop = {t.id for t in tp.targets}
            schedule = [s for s in schedule if not set(s.roi_ids) <= drop]
            single.append(Stop(own.x_m, own.pan_rad, own.tilt_rad, (own.id,)))
            continue
        out[tp.roi_index] = tiling.parent_result(own, tiles, share, mine)
    stops = [_stop_for_parents(s, parent) for s in schedule] + single
    return out, sorted(stops, key=lambda s: s.x_m)


def _stop_for_parents(stop: Stop, parent: dict[str, str]) -> Stop:
    """A stop of the schedule with tile ids replaced by their ROI's (each id once)."""
    ids = tuple(dict.fromkeys(parent.get(i, i) for i in stop.roi_ids))
    return stop if ids == stop.roi_ids else Stop(stop.x_m, stop.pan_rad, stop.tilt_rad, ids)


def plan_viewpoints(
    rois: Sequence[RoiTarget],
    circle: CulvertCircle,
    robot_x_m: float,
    rig: Rig,
    config: PlannerConfig | None = None,
) -> PlanResult:
    """Camera-2 viewpoints for ROIs and the visit schedule (stops by ascending x).

    ``rois`` carry CCF points; each is clipped onto ``circle``. The robot is at ``robot_x_m``
    and may travel within the configured window. Infeasible ROIs come back with
    ``feasible=False`` and a reason; nothing here raises for geometry that cannot be imaged.
    """
    from culvert_vision.planning.schedule import build_schedule

    cfg = config or PlannerConfig()
    ids = [r.id for r in rois]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ValueError(f"ROI ids must be unique; repeated: {dup}")
    with single_blas_thread():
        results = plan_batch(rois, circle, robot_x_m, rig, cfg)
        tiled, s_rois, s_results = _tile_too_large(rois, results, circle, robot_x_m, rig, cfg)
        schedule: list[Stop] = build_schedule(s_rois, s_results, circle, robot_x_m, rig, cfg)
        results, schedule = _finish_tiles(rois, results, tiled, schedule, circle, rig, cfg)
    settings = cfg.settings()
    grid = Grid.build(rig, cfg)
    settings.update(
        grid_sizes={"pan": grid.shape[0], "tilt": grid.shape[1], "x": grid.shape[2]},
        grid_poses=grid.size,
        travel_window_m=list(travel_window(robot_x_m, cfg)),
        robot_x_m=robot_x_m,
    )
    return PlanResult(results, schedule, settings)
