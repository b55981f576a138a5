"""Tiled close-ups: the set cover of an unrolled patch (property tests), and the planner
covering ROIs that no single pose frames (a crack 3 m along the barrel, a band 1 m round
the wall) with tiles whose images cover the patch, and tiling ROIs whose one far view
resolves too little of them."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from planning_helpers import patch, project_all

from culvert_vision.geometry import CulvertCircle, clip_to_wall
from culvert_vision.geometry.rig import Rig
from culvert_vision.planning import PlannerConfig, RoiTarget, plan_viewpoints
from culvert_vision.planning.tiling import (
    Rect,
    candidate_tiles,
    cover_patch,
    fine_share,
    greedy_cover,
    grid_cells,
    tile_points_S,
)

sizes = st.floats(0.01, 2.5, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(w=sizes, h=sizes, side=st.floats(0.25, 1.0), x0=st.floats(-5, 60), s0=st.floats(0, 3))
def test_tiles_cover_the_patch_and_stay_inside_it(w, h, side, x0, s0) -> None:
    rect = Rect(x0, x0 + w, s0, s0 + h)
    tiles, cells = cover_patch(rect, side, cell_m=0.02, target_share=1.0)
    covered = np.zeros(cells.n, dtype=bool)
    for t in tiles:
        covered |= t.holds(cells.x, cells.s)
        # Inside the patch, never larger than a tile.
        assert rect.x0 - 1e-9 <= t.x0 <= t.x1 <= rect.x1 + 1e-9
        assert rect.s0 - 1e-9 <= t.s0 <= t.s1 <= rect.s1 + 1e-9
        assert t.x1 - t.x0 <= side + 1e-9 and t.s1 - t.s0 <= side + 1e-9
    assert covered.all()
    # Not wasteful: at most one tile more per row and column than a perfect grid needs.
    nx = int(np.ceil(w / side - 1e-9))
    ns = int(np.ceil(h / side - 1e-9))
    assert len(tiles) <= (nx + 1) * (ns + 1)
    # Ordered along the barrel.
    assert [t.x0 for t in tiles] == sorted(t.x0 for t in tiles)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 8), st.integers(1, 40), st.integers(0, 2**31 - 1), st.floats(0.5, 1.0))
def test_greedy_cover_reaches_its_target(k, n, seed, share) -> None:
    rng = np.random.default_rng(seed)
    member = rng.random((k, n)) < 0.4
    picks = greedy_cover(member, share)
    reachable = member.any(axis=0)
    got = member[picks].any(axis=0).sum() if picks else 0
    assert got >= share * reachable.sum() - 1e-9
    assert len(set(picks)) == len(picks)  # no candidate twice


def test_a_small_patch_is_one_tile() -> None:
    rect = Rect(1.0, 1.2, 0.5, 0.6)
    assert candidate_tiles(rect, 0.4) == [rect]
    assert grid_cells(rect, 0.02).n == 50


def _frames(rig, cfg, circle, pose, pts) -> bool:
    uv, z = project_all(rig, pose[0], pose[1], pose[2], clip_to_wall(pts, circle))
    m = cfg.margin_fraction * min(rig.camera2.width, rig.camera2.height)
    return bool(np.all(z > 0) and rig.camera2.in_image(uv, margin=m - 1.0).all())


def test_a_long_crack_and_a_wide_band_are_covered_by_tiles(rig, cfg, circle) -> None:
    crack = patch(circle, 3.5, np.pi / 2, 3.0, 0.05, n=9, roi_id="crack")
    band = patch(circle, 2.4, 1.55, 0.5, 1.1, n=9, roi_id="band")
    small = patch(circle, 2.0, 4.7, 0.1, 0.1, roi_id="small")
    plan = plan_viewpoints([crack, band, small], circle, 1.5, rig, cfg)
    r = {v.id: v for v in plan.rois}
    assert not r["small"].tiles and r["small"].feasible
    for rid in ("crack", "band"):
        v = r[rid]
        assert v.feasible and 2 <= len(v.tiles) <= cfg.tiling.max_tiles, (rid, v.reason)
        assert v.covered_share is not None and v.covered_share >= 0.9, (rid, v.covered_share)
        for t in v.tiles:
            assert t.feasible, t.reason
            # The stop that images the tile frames every point of it with the margin.
            pts = tile_points_S(
                Rect(
                    t.x_min_m,
                    t.x_max_m,
                    t.angle_start_rad * circle.radius_m,
                    t.angle_end_rad * circle.radius_m,
                ),
                circle,
            )
            assert _frames(rig, cfg, circle, (t.pan_rad, t.tilt_rad, t.x_m), pts)
    # Every tile's stop is in the schedule under its ROI's id, visited along the travel.
    xs = [s.x_m for s in plan.schedule]
    assert xs == sorted(xs)
    crack_stops = [s for s in plan.schedule if "crack" in s.roi_ids]
    assert {round(t.x_m, 9) for t in r["crack"].tiles} == {round(s.x_m, 9) for s in crack_stops}
    assert not any("#" in i for s in plan.schedule for i in s.roi_ids)


def test_the_tile_limit_is_reported(rig, cfg, circle) -> None:
    crack = patch(circle, 3.5, np.pi / 2, 3.0, 0.05, n=9, roi_id="crack")
    few = cfg.model_copy(update={"tiling": cfg.tiling.model_copy(update={"max_tiles": 3})})
    v = plan_viewpoints([crack], circle, 1.5, rig, few).rois[0]
    assert v.feasible and len(v.tiles) > 3
    limited = [t for t in v.tiles if not t.feasible]
    assert limited and all(t.reason.startswith("tile limit") for t in limited)
    assert sum(1 for t in v.tiles if t.feasible) == 3
    assert 0.2 < v.covered_share < 0.7


# ROI outlines as the proposers placed them (camera-1 boxes put on the fitted wall, narrower
# at their far end): robot x, fitted circle (radius, centre y, z) and the outline (M, 3).
LARGE_DEFECTS_CRACK = (  # large-defects' 3 m crack, sim-oracle, waypoint 0
    0.0,
    (0.6, 0.0, -0.05),
    [
        [3.66, -0.586, 0.08], [1.942, -0.598, -0.002], [1.313, -0.6, -0.028],
        [1.018, -0.6, -0.041], [3.702, -0.599, -0.079], [1.951, -0.599, -0.078],
        [1.311, -0.599, -0.079], [1.018, -0.599, -0.079], [3.684, -0.595, 0.028],
        [3.686, -0.599, -0.025], [1.017, -0.6, -0.054], [1.018, -0.6, -0.066],
    ],
)  # fmt: skip
LARGE_DEFECTS_BAND = (  # large-defects' wet band, 1.15 m round the wall, waypoint 1
    5.006,
    (0.6, 0.0, -0.05),
    [
        [6.769, -0.33, 0.451], [6.603, -0.407, 0.391], [6.421, -0.459, 0.336],
        [6.29, -0.495, 0.288], [6.921, -0.361, -0.529], [6.695, -0.432, -0.467],
        [6.469, -0.477, -0.414], [6.319, -0.507, -0.371], [7.572, -0.516, 0.257],
        [7.789, -0.566, -0.249], [6.487, -0.582, 0.097], [6.508, -0.59, -0.16],
    ],
)  # fmt: skip
DEMO_FAR_COMPACT = (  # make demo's W01-R2 (offline proposer): 1.0 x 1.2 m, framed from 1.4 m
    2.504,
    (0.6, -0.03, -0.05),
    [
        [5.825, 0.489, -0.352], [5.825, 0.275, -0.567], [5.825, -0.313, -0.579],
        [5.825, -0.544, -0.359], [4.792, 0.29, -0.558], [4.792, 0.106, -0.634],
        [4.792, -0.127, -0.642], [4.792, -0.324, -0.573], [5.825, 0.411, -0.457],
        [5.426, 0.342, -0.521], [5.825, -0.464, -0.464], [5.426, -0.389, -0.531],
    ],
)  # fmt: skip


def test_a_long_roi_framed_from_afar_is_tiled_a_compact_one_is_not(
    rig: Rig, cfg: PlannerConfig
) -> None:
    """The resolution rule: a single view that sees under ``min_fine_share`` of the ROI's
    patch at ``fine_mm_per_px`` or finer is replaced by tiles; one that sees more is kept,
    however far it stands."""
    assert cfg.tiling.fine_mm_per_px == 1.5  # the rule at its measured setting, the default
    single = cfg.model_copy(update={"tiling": cfg.tiling.model_copy(update={"enabled": False})})
    tc = cfg.tiling
    for name, (robot_x, (r, cy, cz), pts) in {
        "crack": LARGE_DEFECTS_CRACK,
        "band": LARGE_DEFECTS_BAND,
        "compact": DEMO_FAR_COMPACT,
    }.items():
        circle = CulvertCircle(r, cy, cz)
        roi = RoiTarget(name, np.asarray(pts))
        one = plan_viewpoints([roi], circle, robot_x, rig, single).rois[0]
        # One pose frames each whole, from beyond the standoff.
        assert one.feasible and one.terms["range_m"] > 1.2 * cfg.standoff_m, (name, one.reason)
        share = fine_share(one, roi, circle, rig, cfg)
        v = plan_viewpoints([roi], circle, robot_x, rig, cfg).rois[0]
        if name == "compact":
            assert share >= tc.min_fine_share, share
            assert v.feasible and not v.tiles and v.covered_share is None
            continue
        assert share < tc.min_fine_share, (name, share)
        assert v.feasible and 2 <= len(v.tiles) <= tc.max_tiles, (name, v.reason)
        assert v.covered_share is not None and v.covered_share >= 0.9, (name, v.covered_share)
        # The tiles resolve the patch finer than the far view did.
        assert fine_share(v, roi, circle, rig, cfg) > share or v.covered_share > share
        # With the rule off the far view is kept.
        off = cfg.model_copy(update={"tiling": tc.model_copy(update={"fine_mm_per_px": None})})
        assert not plan_viewpoints([roi], circle, robot_x, rig, off).rois[0].tiles
