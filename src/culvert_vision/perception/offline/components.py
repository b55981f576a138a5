"""Candidate regions: the wall fit and residual cue, anomalous pixels to regions, what is
measured about each (size, place on the wall, rationale)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from culvert_vision.geometry.camera import PinholeCamera
from culvert_vision.geometry.culvert import (
    CulvertCircle,
    CulvertFitError,
    estimate_water_z,
    fit_culvert,
    format_clock,
    radial_offset,
    wall_angle,
)
from culvert_vision.geometry.transforms import apply_transform
from culvert_vision.geometry.wallpatch import WallPatch
from culvert_vision.perception.offline.appearance import _normalized_box, _ranged, colour_name
from culvert_vision.perception.offline.config import Anomaly, OfflineConfig
from culvert_vision.perception.offline.wall import (
    WallModel,
    wall_model,
)


# -- the analysis -----------------------------------------------------------------------------
@dataclass
class _Analysis:
    """Per-pixel maps at the working resolution (h, w)."""

    lab: NDArray[np.float64]  # (h, w, 3), light-corrected
    assess: NDArray[np.bool_]  # (h, w): pixels that can be judged (exposed, not glare)
    cues: dict[str, NDArray[np.float64]]  # cue -> excess z (>= 0) map
    points_S: NDArray[np.float64] | None = None  # (h, w, 3), NaN where no depth
    depth: NDArray[np.float64] | None = None  # (h, w)
    circle: CulvertCircle | None = None
    offset_m: NDArray[np.float64] | None = None  # (h, w) radial offset from the wall
    weight: NDArray[np.float64] | None = None  # (h, w) score weight (range), None = 1
    range_m: NDArray[np.float64] | None = None  # (h, w) measured or modelled range
    model: WallModel | None = None
    background_lab: tuple[float, float, float] | None = None  # median L, a, b of ``assess``
    meta: dict[str, Any] = field(default_factory=dict)


def _geometry(
    depth_w: NDArray[np.float64],
    camera_w: PinholeCamera,
    T_S_C1: NDArray[np.float64],
    circle: CulvertCircle | None,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> tuple[
    NDArray[np.float64],
    CulvertCircle | None,
    NDArray[np.float64] | None,
    dict[str, NDArray[np.float64]],
]:
    h, w = depth_w.shape
    lo, hi = cfg.depth_range_m
    ok = np.isfinite(depth_w) & (depth_w >= lo) & (depth_w <= hi)
    uv = camera_w.pixel_grid(1).reshape(-1, 2)
    d = np.where(ok, depth_w, np.nan).reshape(-1)
    pts_S = np.full((h * w, 3), np.nan)
    okf = ok.reshape(-1)
    if np.any(okf):
        pts_S[okf] = apply_transform(T_S_C1, camera_w.backproject(uv[okf], d[okf]))
    pts_S = pts_S.reshape(h, w, 3)
    empty: dict[str, NDArray[np.float64]] = {}
    if circle is None:
        near = ok & (depth_w <= cfg.geometry_max_depth_m)
        cand = pts_S[near]
        if len(cand) >= 50:
            rng = np.random.default_rng(cfg.seed)
            if len(cand) > cfg.fit_points:
                cand = cand[rng.choice(len(cand), cfg.fit_points, replace=False)]
            try:
                fit = fit_culvert(
                    cand, rng=rng, iterations=cfg.fit_iterations, max_scoring_points=len(cand)
                )
                circle = fit.circle
                meta["culvert_fit"] = {
                    "radius_m": round(fit.radius_m, 4),
                    "rms_m": round(fit.rms_m, 4),
                    "arc_deg": round(fit.arc_deg, 1),
                    "inliers": fit.n_inliers,
                }
                rms = fit.rms_m
            except CulvertFitError as exc:
                meta["culvert_fit"] = {"error": str(exc)}
                return pts_S, None, None, empty
        else:
            meta["culvert_fit"] = {
                "error": f"only {len(cand)} depth points within {cfg.geometry_max_depth_m} m"
            }
            return pts_S, None, None, empty
    else:
        rms = 0.0
        meta["culvert_fit"] = {"given": True, "radius_m": circle.radius_m}
    offset = np.full((h, w), np.nan)
    good = ok & (depth_w <= cfg.geometry_max_depth_m)
    if np.any(good):
        offset[good] = radial_offset(pts_S[good], circle)
    # Residuals of patches, not pixels: stereo noise (growing as z^2) averages down over a
    # patch while a step, a hole or a bulge does not.
    k = cfg.patch_px
    off_p = _normalized_box(np.nan_to_num(offset), good, k) if k > 1 else np.nan_to_num(offset)
    n_eff = float(k * k)
    tol = np.maximum(
        np.maximum(
            cfg.wall_residual_base_m, cfg.wall_residual_k_per_m * depth_w**2 / np.sqrt(n_eff)
        ),
        cfg.wall_residual_rms_factor * rms,
    )
    with np.errstate(invalid="ignore"):
        behind = np.where(good, np.clip((off_p - tol) / tol, 0.0, 20.0), 0.0)
        inside = np.where(good, np.clip((-off_p - tol) / tol, 0.0, 20.0), 0.0)
    # Each excess is in units of the tolerance, comparable to the appearance z excesses.
    behind = np.nan_to_num(behind) * 4.0
    inside = np.nan_to_num(inside) * 4.0
    return pts_S, circle, offset, {"behind_wall": behind, "protrudes": inside}


def pooled_cues(
    offset: NDArray[np.float64],
    depth_w: NDArray[np.float64],
    cfg: OfflineConfig,
    rms_m: float,
) -> dict[str, NDArray[np.float64]]:
    """Residual cues (h, w) over patches ``pooled_px`` wide: a shallow spall or a low bulge
    (1-3 cm over a hand's width of wall) is under the per-patch tolerance, but its mean over
    a larger patch is far above that patch's noise. Tolerance: ``pooled_min_m``, the stereo
    noise of the patch mean, and ``pooled_rms_factor`` x the fit's rms (structure the circle
    cannot follow, corrugations)."""
    good = np.isfinite(offset)
    k = cfg.pooled_px
    off_p = _normalized_box(np.nan_to_num(offset), good, k)
    cover = _normalized_box(good.astype(np.float64), np.ones_like(good), k)
    tol = np.maximum(
        np.maximum(cfg.pooled_min_m, cfg.wall_residual_k_per_m * np.nan_to_num(depth_w) ** 2 / k),
        cfg.pooled_rms_factor * rms_m,
    )
    use = good & (cover >= 0.5)
    with np.errstate(invalid="ignore"):
        behind = np.where(use, np.clip((off_p - tol) / tol, 0.0, 20.0), 0.0)
        inside = np.where(use, np.clip((-off_p - tol) / tol, 0.0, 20.0), 0.0)
    return {"behind_wall": np.nan_to_num(behind) * 4.0, "protrudes": np.nan_to_num(inside) * 4.0}


def ring_cues(
    offset: NDArray[np.float64],
    pts_S: NDArray[np.float64],
    circle: CulvertCircle,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> dict[str, NDArray[np.float64]]:
    """The ring residual (:func:`_ring_residual`) as the geometric cues (h, w) it stands for:
    behind the wall where the band lies behind it, proud where in front. Kept apart from the
    per-patch cues so that a ring does not join, and re-box, the regions it crosses."""
    ring = _ring_residual(offset, pts_S, circle, cfg, meta)
    return {
        "behind_wall": np.where(offset > 0, ring, 0.0),
        "protrudes": np.where(offset < 0, ring, 0.0),
    }


def _ring_residual(
    offset: NDArray[np.float64],
    pts_S: NDArray[np.float64],
    circle: CulvertCircle,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> NDArray[np.float64]:
    """Excess (h, w) of rings of wall whose residual, pooled round the culvert, stands off
    the wall beside them: a joint offset's step or an open joint shifts a whole band of
    constant x by 1-3 cm, under the per-patch tolerance but far above the noise of medians
    over many pixels. Bands ``ring_bin_m`` wide along x (in two phases); in each, the residual
    less the median of the bands around it (``ring_context_bins`` each side, the adjacent
    ones left out) is pooled in 15-degree sectors of wall; a band counts when sectors of one
    sign, each clearing ``ring_min_dev_m`` and 4 standard errors of its own pixels, cover
    ``ring_min_arc_deg``: a ring, not a local bump (which the per-patch cue judges). The
    band's pixels off the wall on that side get 4 x the band's shift over the floor."""
    h, w = offset.shape
    out = np.zeros((h, w))
    ok = np.isfinite(offset) & np.isfinite(pts_S[..., 0])
    if np.count_nonzero(ok) < 100:
        return out
    x = pts_S[..., 0][ok]
    off = offset[ok]
    ang = wall_angle(pts_S[ok], circle)
    flat_idx = np.flatnonzero(ok)
    sector = np.floor(np.mod(ang, 2 * np.pi) / np.radians(15.0)).astype(np.int64)
    k = cfg.ring_context_bins
    rings: list[dict[str, Any]] = []
    # Two phases of the bands: a ring cut in two by a band edge is whole in the other.
    for phase in (0.0, 0.5):
        b = np.floor((x - x.min()) / cfg.ring_bin_m + phase).astype(np.int64)
        nb = int(b.max()) + 1
        order = np.argsort(b, kind="stable")
        starts = np.searchsorted(b[order], np.arange(nb + 1))
        med = np.full(nb, np.nan)
        for i in range(nb):
            v = off[order[starts[i] : starts[i + 1]]]
            if v.size >= cfg.ring_min_px:
                med[i] = np.median(v)
        for i in range(nb):
            if not np.isfinite(med[i]):
                continue
            ctx = np.concatenate([med[max(0, i - k) : max(0, i - 1)], med[i + 2 : i + k + 1]])
            ctx = ctx[np.isfinite(ctx)]
            if ctx.size < 2:
                continue
            sel = order[starts[i] : starts[i + 1]]
            sv, ss = off[sel] - float(np.median(ctx)), sector[sel]
            # Per sector: the median shift, counted where it clears the floor and 4 standard
            # errors of its own pixels (the noise grows with range).
            signs = []
            for q in np.unique(ss):
                v = sv[ss == q]
                if v.size < 5:
                    continue
                m = float(np.median(v))
                sem = 1.4826 * float(np.median(np.abs(v - m))) / np.sqrt(v.size)
                if abs(m) >= max(cfg.ring_min_dev_m, 4.0 * sem):
                    signs.append(np.sign(m))
            if not signs:
                continue
            sgn = 1.0 if sum(signs) >= 0 else -1.0
            n_arc = sum(1 for q in signs if q == sgn)
            if n_arc * 15.0 < cfg.ring_min_arc_deg:
                continue
            dev = float(np.median(sv[np.sign(sv) == sgn]))
            px = flat_idx[sel][(np.sign(sv) == sgn) & (np.abs(sv) >= cfg.ring_min_dev_m)]
            out.flat[px] = np.maximum(out.flat[px], 4.0 * abs(dev) / cfg.ring_min_dev_m)
            rings.append({"x_m": round(float(np.median(x[sel])), 3), "dev_m": round(dev, 4),
                          "arc_deg": n_arc * 15.0})  # fmt: skip
    if rings:
        meta["ring_residual"] = rings
    return out


def _model(
    depth_w: NDArray[np.float64],
    pts_S: NDArray[np.float64],
    cam_w: PinholeCamera,
    T: NDArray[np.float64],
    circle: CulvertCircle,
    cfg: OfflineConfig,
    meta: dict[str, Any],
) -> tuple[WallModel, NDArray[np.float64]]:
    """The modelled culvert (wall, water) and each pixel's range: measured where stereo
    ranged it, modelled where it did not."""
    ranged = _ranged(depth_w, cfg)
    near = ranged & (depth_w <= cfg.geometry_max_depth_m)
    water_z = estimate_water_z(pts_S[near], circle)
    model = wall_model(cam_w, T, circle, water_z)
    meta["water_z_m"] = None if water_z is None else round(water_z, 3)
    range_m = np.where(ranged, depth_w, model.range_m)
    return model, range_m


def _box_iou_or_near(a: NDArray[np.float64], b: NDArray[np.float64], gap: float) -> bool:
    return bool(
        a[0] - gap <= b[2] and b[0] - gap <= a[2] and a[1] - gap <= b[3] and b[1] - gap <= a[3]
    )


def _components(an: _Analysis, cfg: OfflineConfig) -> list[Anomaly]:
    names = list(an.cues)
    stack = np.stack([an.cues[n] for n in names], 0)  # (C, h, w)
    total = stack.max(axis=0)
    h, w = total.shape
    # Smooth before thresholding: scattered specks (noise, aliasing of fine texture) fall
    # below the floor, coherent regions stay, and a crack broken into dashes stays one.
    smooth = ndimage.gaussian_filter(total, cfg.smooth_px)
    mask = ndimage.binary_fill_holes(smooth > cfg.score_floor)
    labels, n = ndimage.label(mask)
    if n == 0:
        return []
    min_px = max(4, int(cfg.min_area_fraction * h * w))
    objs = ndimage.find_objects(labels)
    # Regions: [x0, y0, x1, y1] in working pixels, the component pixels, per-cue sums.
    regions: list[dict[str, Any]] = []
    idx = np.arange(1, n + 1)
    areas = ndimage.sum_labels(np.ones_like(total), labels, idx)
    wstack = stack if an.weight is None else stack * an.weight[None]
    cue_sums = np.stack([ndimage.sum_labels(wstack[c], labels, idx) for c in range(len(names))], -1)
    for i, sl in enumerate(objs):
        if sl is None or areas[i] < min_px:
            continue
        regions.append(
            {
                "box": np.array(
                    [sl[1].start, sl[0].start, sl[1].stop, sl[0].stop], dtype=np.float64
                ),
                "labels": [i + 1],
                "cues": cue_sums[i].copy(),
                "area": float(areas[i]),
            }
        )
    # Merge regions that touch or nearly touch (a crack broken into pieces is one crack).
    gap = cfg.merge_gap_fraction * max(w, h)
    merged = True
    while merged and len(regions) > 1:
        merged = False
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                a, b = regions[i], regions[j]
                union = np.concatenate(
                    [np.minimum(a["box"][:2], b["box"][:2]), np.maximum(a["box"][2:], b["box"][2:])]
                )
                u_area = (union[2] - union[0]) * (union[3] - union[1]) / (w * h)
                if (
                    _box_iou_or_near(a["box"], b["box"], gap)
                    and u_area <= cfg.max_merged_area_fraction
                ):
                    a["box"] = union
                    a["labels"] += b["labels"]
                    a["cues"] = a["cues"] + b["cues"]
                    a["area"] += b["area"]
                    del regions[j]
                    merged = True
                    break
            if merged:
                break
    # Score: summed excess z over the region per 1000 pixels of the frame (size and strength).
    for r in regions:
        r["score"] = float(r["cues"].sum() / (h * w) * 1000.0)
    regions.sort(key=lambda r: -r["score"])
    # The learned stage knows culvert frames only (depth, pose and a wall fit): a plain photo
    # is judged by the hand-set score.
    learned = an.model is not None and cfg.learned
    floor = cfg.candidate_min_score if learned else cfg.min_score
    regions = [r for r in regions if r["score"] >= floor]
    keep = cfg.max_candidates if learned else cfg.max_rois
    regions = _one_per_ring(regions, labels, names, an)[:keep]
    out = []
    for r in regions:
        comp = np.isin(labels, r["labels"])
        arc_deg = _arc_deg(an, comp)
        if arc_deg is not None and arc_deg > cfg.ring_arc_deg:
            comp = _ring_piece(an, comp, total, cfg.ring_piece_deg)
            ys, xs = np.nonzero(comp)
            r = {**r, "box": np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)}
        pad_x, pad_y = cfg.pad_fraction * w, cfg.pad_fraction * h
        x0, y0, x1, y1 = r["box"]
        box = (
            float(np.clip((x0 - pad_x) / w, 0, 1)),
            float(np.clip((y0 - pad_y) / h, 0, 1)),
            float(np.clip((x1 + pad_x) / w, 0, 1)),
            float(np.clip((y1 + pad_y) / h, 0, 1)),
        )
        cues = {names[c]: float(r["cues"][c]) for c in range(len(names)) if r["cues"][c] > 0}
        meas = _measure(an, comp, box, cues)
        meas.update(_region_stats(an, comp, r, h * w, total))
        if arc_deg is not None:
            meas["arc_deg"] = round(arc_deg, 1)
        patch = _wall_patch(an, comp)
        if patch is not None:
            meas["patch"] = [round(patch.x_min, 3), round(patch.x_max, 3),
                             round(patch.a_start, 4), round(patch.a_end, 4)]  # fmt: skip
        out.append(
            Anomaly(
                box=box,
                score=r["score"],
                cues=cues,
                rationale=_rationale(meas, cues),
                measurements=meas,
            )
        )
    return out


def _wall_patch(an: _Analysis, comp: NDArray[np.bool_]) -> WallPatch | None:
    """The patch of wall (culvert frame S, unrolled) a region shows, from the modelled
    surface of its pixels (ranged or not): x from the 5th to the 95th percentile, the arc
    that covers their wall angles; pixels on the water count as the invert (6 o'clock).
    What the cross-view match compares between two waypoints."""
    if an.model is None:
        return None
    x = an.model.x_m[comp]
    ang = np.where(an.model.surface[comp] == 2, np.pi, an.model.angle_rad[comp])
    ok = np.isfinite(x) & np.isfinite(ang)
    if np.count_nonzero(ok) < 3:
        return None
    x, ang = x[ok], ang[ok]
    lo, hi = np.percentile(x, [5.0, 95.0])
    arc = WallPatch.covering(x, ang)
    return WallPatch(float(lo), float(hi), arc.a_start, arc.a_end)


def _arc_deg(an: _Analysis, comp: NDArray[np.bool_]) -> float | None:
    """How far round the wall a region runs (degrees, 5th to 95th percentile of its pixels'
    modelled wall angles about their circular mean); None off the wall or without a model."""
    if an.model is None:
        return None
    ang = an.model.angle_rad[comp]
    ang = ang[np.isfinite(ang)]
    if ang.size < 5:
        return None
    ref = float(np.angle(np.mean(np.exp(1j * ang))))
    rel = np.angle(np.exp(1j * (ang - ref)))
    return float(np.degrees(np.percentile(rel, 95) - np.percentile(rel, 5)))


def _ring_piece(
    an: _Analysis, comp: NDArray[np.bool_], total: NDArray[np.float64], piece_deg: float
) -> NDArray[np.bool_]:
    """The part (h, w) of a region that runs round the culvert (a ring joint, an offset) lying
    in one ``piece_deg`` sector of wall: of the sectors holding at least half the most anomaly
    any sector holds, the one whose box edge lies on the wall nearest the ring's own x (the
    modelled x along the box's boundary spreads least), not cut by the frame's edge. Why:
    the box around a whole ring is mostly nearer wall (its corners) and far interior, so the
    ROI placed from its boundary lands in front of the joint; the box of a piece where the
    ring runs square to the image has the ring along its edges."""
    assert an.model is not None
    ang = np.where(comp, an.model.angle_rad, np.nan)
    ok = comp & np.isfinite(ang)
    a, m = ang[ok], total[ok]
    half = np.radians(piece_deg) / 2.0
    centres = np.radians(np.arange(0.0, 360.0, piece_deg / 4.0))
    mass = np.array(
        [float(m[np.abs(np.angle(np.exp(1j * (a - c)))) <= half].sum()) for c in centres]
    )
    x_ring = float(np.nanmedian(an.model.x_m[ok])) if np.any(ok) else 0.0
    best, best_spread = comp, np.inf
    for c, mc in zip(centres, mass, strict=True):
        if mc < 0.5 * mass.max() or mc <= 0:
            continue
        with np.errstate(invalid="ignore"):
            piece = ok & (np.abs(np.angle(np.exp(1j * (ang - c)))) <= half)
        if np.count_nonzero(piece) < 4:
            continue
        ys, xs = np.nonzero(piece)
        y0, y1, x0, x1 = ys.min(), ys.max(), xs.min(), xs.max()
        edge = np.concatenate(
            [
                an.model.x_m[y0, x0 : x1 + 1],
                an.model.x_m[y1, x0 : x1 + 1],
                an.model.x_m[y0 : y1 + 1, x0],
                an.model.x_m[y0 : y1 + 1, x1],
            ]
        )
        edge = edge[np.isfinite(edge)]
        if edge.size == 0:
            continue
        spread = float(np.percentile(np.abs(edge - x_ring), 90))
        h, w = comp.shape
        if y0 == 0 or x0 == 0 or y1 == h - 1 or x1 == w - 1:
            spread += 1.0  # cut by the frame's edge: the ring runs on out of view
        if spread < best_spread:
            best, best_spread = piece, spread
    return np.asarray(best, dtype=bool)


def _one_per_ring(
    regions: list[dict[str, Any]],
    labels: NDArray[np.int_],
    names: list[str],
    an: _Analysis,
    ring_dx_m: float = 0.2,
) -> list[dict[str, Any]]:
    """Keep one region per ring of geometric anomaly: a joint offset or an open joint runs
    round the culvert and shows as several pieces (left wall, right wall, crown), each of
    which would take a slot. Regions are best first; a mostly geometric region whose median
    x lies within ``ring_dx_m`` of a kept geometric region's is dropped."""
    if an.points_S is None or len(regions) < 2:
        return regions
    geo = [names.index(n) for n in ("behind_wall", "protrudes") if n in names]
    if not geo:
        return regions
    kept: list[dict[str, Any]] = []
    ring_x: list[float] = []
    for r in regions:
        share = float(r["cues"][geo].sum()) / max(float(r["cues"].sum()), 1e-9)
        if share < 0.5:
            kept.append(r)
            continue
        x = an.points_S[..., 0][np.isin(labels, r["labels"])]
        x = x[np.isfinite(x)]
        if x.size == 0:
            kept.append(r)
            continue
        xm = float(np.median(x))
        if any(abs(xm - q) < ring_dx_m for q in ring_x):
            continue
        ring_x.append(xm)
        kept.append(r)
    return kept


def _region_stats(
    an: _Analysis,
    comp: NDArray[np.bool_],
    region: dict[str, Any],
    n_px: int,
    total: NDArray[np.float64],
) -> dict[str, Any]:
    """What the learned stage reads about a region beyond its cues: size, fill, range, where
    it lies against the water line, how much of it stereo ranged."""
    area = float(np.count_nonzero(comp))
    x0, y0, x1, y1 = region["box"]
    h, w = comp.shape
    out: dict[str, Any] = {
        "n_px": n_px,
        "area_frac": round(area / n_px, 6),
        "fill": round(area / max((x1 - x0) * (y1 - y0), 1.0), 4),
        "radius_frac": round(
            float(np.hypot((x0 + x1) / 2 / w - 0.5, ((y0 + y1) / 2 / h - 0.5) * h / w)), 4
        ),
    }
    if an.range_m is not None:
        r = an.range_m[comp]
        r = r[np.isfinite(r)]
        out["range_m"] = round(float(np.median(r)), 3) if r.size else None
    if an.depth is not None:
        out["ranged_frac"] = round(float(np.mean(np.isfinite(an.depth[comp]))), 3)
    if an.model is not None:
        out["water_frac"] = round(float(np.mean(an.model.surface[comp] == 2)), 3)
        wl = an.model.waterline_m[comp]
        wl = wl[np.isfinite(wl)]
        out["waterline_m"] = round(float(np.median(wl)), 3) if wl.size else None
    out["peak_excess"] = round(float(total[comp].max()) if area else 0.0, 3)
    return out


def _where_in_frame(box: tuple[float, float, float, float]) -> str:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    row = "upper" if cy < 1 / 3 else ("lower" if cy > 2 / 3 else "middle")
    col = "left" if cx < 1 / 3 else ("right" if cx > 2 / 3 else "centre")
    if row == "middle" and col == "centre":
        return "in the centre of the frame"
    if row == "middle":
        return f"on the {col} of the frame"
    if col == "centre":
        return f"in the {row} centre of the frame"
    return f"in the {row} {col} of the frame"


def _measure(
    an: _Analysis,
    comp: NDArray[np.bool_],
    box: tuple[float, float, float, float],
    cues: dict[str, float],
) -> dict[str, Any]:
    meas: dict[str, Any] = {
        "box_frac": [round(box[2] - box[0], 3), round(box[3] - box[1], 3)],
        "where": _where_in_frame(box),
    }
    lab = an.lab
    sel = comp & an.assess
    if np.count_nonzero(sel) and an.background_lab is not None:
        # The frame's background: the median over every assessable pixel, taken once per
        # frame (a region is a small part of it).
        bg = an.background_lab
        L_bg = bg[0]
        meas["colour"] = colour_name(
            float(np.median(lab[..., 0][sel])) - L_bg,
            float(np.median(lab[..., 1][sel]) - bg[1]),
            float(np.median(lab[..., 2][sel]) - bg[2]),
        )
        meas["dL"] = round(float(np.median(lab[..., 0][sel])) - L_bg, 1)
    if an.points_S is not None:
        pts = an.points_S[comp]
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) >= 5:
            x = pts[:, 0]
            along = float(np.percentile(x, 95) - np.percentile(x, 5))
            meas["x_m"] = round(float(np.median(x)), 2)
            if an.circle is not None:
                ang = wall_angle(pts, an.circle)
                # Circular spread around the median direction (wrap at the crown).
                ref = float(np.angle(np.mean(np.exp(1j * ang))))
                rel = np.angle(np.exp(1j * (ang - ref)))
                around = float(
                    (np.percentile(rel, 95) - np.percentile(rel, 5)) * an.circle.radius_m
                )
                clock = (ref % (2 * np.pi)) / (2 * np.pi) * 12.0
                meas["clock"] = round(12.0 if clock < 1e-6 else clock, 2)
                meas["clock_label"] = format_clock(meas["clock"])
                if an.offset_m is not None:
                    off = an.offset_m[comp]
                    off = off[np.isfinite(off)]
                    if off.size:
                        key = (
                            "behind_wall"
                            if cues.get("behind_wall", 0) >= cues.get("protrudes", 0)
                            else "protrudes"
                        )
                        meas["wall_offset_m"] = round(
                            float(
                                np.percentile(off, 90)
                                if key == "behind_wall"
                                else np.percentile(off, 10)
                            ),
                            3,
                        )
            else:
                yz = pts[:, 1:3]
                around = float(
                    np.linalg.norm(np.percentile(yz, 95, axis=0) - np.percentile(yz, 5, axis=0))
                )
            meas["size_m"] = [round(max(along, 0.01), 2), round(max(around, 0.01), 2)]
    return meas


_CUE_WORDS = {
    "texture": "rough, broken texture",
    "edges": "dense sharp edges",
    "lines": "thin dark lines (possible cracking)",
    "bright": "bright patch",
    "dark": "dark patch",
}


def _rationale(meas: dict[str, Any], cues: dict[str, float]) -> str:
    app = {k: v for k, v in cues.items() if k in _CUE_WORDS or k == "colour"}
    geo = {k: v for k, v in cues.items() if k in ("behind_wall", "protrudes")}
    parts: list[str] = []
    if geo and (not app or sum(geo.values()) >= 0.5 * sum(app.values())):
        off = meas.get("wall_offset_m")
        cm = f"{abs(off) * 100:.0f} cm " if off is not None else ""
        if geo.get("behind_wall", 0) >= geo.get("protrudes", 0):
            parts.append(
                f"surface {cm}behind the fitted wall (material missing: spalling, "
                "section loss or an open joint?)"
            )
        else:
            parts.append(
                f"surface {cm}proud of the fitted wall (debris, deformation or an offset joint?)"
            )
    if app:
        top = max(app, key=lambda k: app[k])
        colour = meas.get("colour")
        if top == "colour" and colour:
            word = "deposit" if colour.startswith("pale") else "staining"
            parts.append(f"{colour} {word}")
        elif top in ("bright", "dark") and colour:
            # The colour's own lightness word must not contradict the cue ("dark" for bright).
            clash = colour.startswith("dark") if top == "bright" else colour.startswith("pale")
            parts.append(
                f"{colour} patch" if colour not in ("grey",) and not clash else _CUE_WORDS[top]
            )
        else:
            desc = _CUE_WORDS.get(top, top)
            if colour and colour not in ("grey",):
                desc = f"{desc}, {colour}"
            parts.append(desc)
    what = "; ".join(parts) if parts else "region that differs from its surroundings"
    what = what[0].upper() + what[1:]
    if "size_m" in meas:
        a, b = meas["size_m"]
        where = (
            f"{a:.2f} m x {b:.2f} m (along x around)"
            if "clock" in meas
            else f"about {a:.2f} m x {b:.2f} m"
        )
        if "clock_label" in meas:
            where += f" at {meas['clock_label']}"
        if "x_m" in meas:
            where += f", x = {meas['x_m']:.1f} m"
        return f"{what}, {where}."
    fw, fh = meas["box_frac"]
    return f"{what} {meas['where']}, {fw:.0%} x {fh:.0%} of the frame."
