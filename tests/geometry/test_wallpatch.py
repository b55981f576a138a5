"""The one wall-patch geometry of ROI merging, evaluation and history: overlap on the circle,
IoU, the wrap at the crown, and the smallest patch around wall points."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.geometry.wallpatch import (
    TWO_PI,
    WallPatch,
    arc_overlap,
    intersection_area,
    patch_iou,
    patch_overlap,
    wrap_angle,
)

starts = st.floats(0.0, TWO_PI - 1e-6)
widths = st.floats(1e-3, TWO_PI)
patches = st.builds(
    lambda x0, length, a0, w: WallPatch.normalised(x0, x0 + length, a0, a0 + w),
    st.floats(-2.0, 2.0),
    st.floats(0.05, 2.0),
    starts,
    widths,
)
turns = st.floats(-20.0, 20.0)


@settings(max_examples=150, deadline=None)
@given(patches, patches)
def test_iou_is_symmetric_and_bounded_and_inside_bounds_it(p: WallPatch, q: WallPatch) -> None:
    iou, inside = patch_overlap(p, q)
    assert 0.0 <= iou <= inside <= 1.0
    assert patch_overlap(q, p) == pytest.approx((iou, inside), abs=1e-12)
    assert iou == pytest.approx(patch_iou(p, q), abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(patches)
def test_a_patch_is_its_own_perfect_match(p: WallPatch) -> None:
    assert patch_iou(p, p) == pytest.approx(1.0)
    assert intersection_area(p, p) == pytest.approx(p.area)
    assert patch_iou(p, p.shifted(dx_m=p.length_m + 0.01)) == 0.0


@settings(max_examples=150, deadline=None)
@given(patches, patches, turns, st.integers(-3, 3))
def test_turning_both_patches_about_the_axis_changes_nothing(
    p: WallPatch, q: WallPatch, da: float, k: int
) -> None:
    iou = patch_iou(p, q)
    assert patch_iou(p.shifted(da_rad=da), q.shifted(da_rad=da)) == pytest.approx(iou, abs=1e-7)
    # the same patch described k turns later is the same wall
    q_k = WallPatch(q.x_min, q.x_max, q.a_start + k * TWO_PI, q.a_end + k * TWO_PI)
    assert patch_iou(p, q_k) == pytest.approx(iou, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(starts, widths, starts, widths)
def test_arc_overlap_is_the_measure_of_the_intersection(
    a0: float, wa: float, b0: float, wb: float
) -> None:
    got = arc_overlap(a0, a0 + wa, b0, b0 + wb)
    # brute force on a fine grid of the circle
    t = (np.arange(200_000) + 0.5) * (TWO_PI / 200_000)
    in_a = np.mod(t - a0, TWO_PI) <= wa
    in_b = np.mod(t - b0, TWO_PI) <= wb
    assert got == pytest.approx(float(np.sum(in_a & in_b)) * TWO_PI / t.size, abs=1e-3)
    assert got <= min(wa, wb) + 1e-12


def test_a_patch_across_the_crown_overlaps_its_mirror_pieces() -> None:
    crown = WallPatch(0.0, 1.0, TWO_PI - 0.2, TWO_PI + 0.2)  # 11:37 to 0:23, across 12
    right = WallPatch(0.0, 1.0, 0.0, 0.2)  # the piece just clockwise of the crown
    left = WallPatch(0.0, 1.0, TWO_PI - 0.2, TWO_PI - 1e-9)  # and just anticlockwise
    assert patch_iou(crown, right) == pytest.approx(0.5)
    assert patch_iou(crown, left) == pytest.approx(0.5, abs=1e-6)
    assert patch_overlap(crown, right)[1] == pytest.approx(1.0)
    assert crown.contains(0.5, 0.1) and crown.contains(0.5, TWO_PI - 0.1)
    assert crown.contains(0.5, 0.1 + 3 * TWO_PI) and not crown.contains(0.5, math.pi)
    assert crown.centre == pytest.approx((0.5, 0.0), abs=1e-12)


def test_an_intersection_in_two_pieces_counts_both() -> None:
    # Most of the wall (from 1 o'clock round to 11) and a patch across the crown meet on both
    # sides of 12: the overlap is the two pieces together (0.1 + 0.2 rad), not the larger one
    # (the maximum over shifts that the controller once took gave 0.2 rad here).
    most = WallPatch(0.0, 1.0, 0.3, TWO_PI - 0.3)
    crown = WallPatch(0.0, 1.0, TWO_PI - 0.4, TWO_PI + 0.5)
    assert arc_overlap(most.a_start, most.a_end, crown.a_start, crown.a_end) == pytest.approx(0.3)
    assert arc_overlap(0.0, TWO_PI, 1.0, 2.0) == pytest.approx(1.0)
    assert arc_overlap(6.0, 7.0, 0.0, 0.5) == pytest.approx(0.5)


def test_degenerate_patches_are_refused_and_empty_ones_overlap_nothing() -> None:
    with pytest.raises(ValueError, match="degenerate"):
        WallPatch(1.0, 0.0, 0.0, 1.0)
    empty = WallPatch(0.0, 0.0, 0.0, 0.0)
    assert patch_iou(empty, empty) == 0.0 and patch_overlap(empty, empty) == (0.0, 0.0)
    assert wrap_angle(-1e-300) == 0.0


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-5.0, 5.0),
    starts,
    st.floats(0.0, 2.5),
    st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)), min_size=1, max_size=12),
    st.integers(-2, 2),
)
def test_the_covering_patch_holds_every_point_and_no_more_of_the_arc(
    x0: float, a0: float, w: float, unit: list[tuple[float, float]], k: int
) -> None:
    xs = [x0 + u for u, _ in unit]
    angles = [a0 + v * w + k * TWO_PI for _, v in unit]  # an arc of width <= w, any turn
    p = WallPatch.covering(xs, angles)
    assert all(p.contains(x, a) for x, a in zip(xs, angles, strict=True))
    assert p.width_rad <= w + 1e-9 and 0.0 <= p.a_start < TWO_PI
    assert p.length_m == pytest.approx(max(xs) - min(xs))


def test_the_covering_patch_of_points_across_the_crown_wraps() -> None:
    p = WallPatch.covering([0.0, 1.0, 0.5], [TWO_PI - 0.1, 0.2, 0.0])
    assert p.a_start == pytest.approx(TWO_PI - 0.1) and p.a_end == pytest.approx(TWO_PI + 0.2)
    with pytest.raises(ValueError, match="as many angles"):
        WallPatch.covering([0.0, 1.0], [0.0])


def test_the_journal_and_findings_extents_are_the_same_patch() -> None:
    from culvert_vision.mission.records import Extent as JournalExtent
    from culvert_vision.runfolder.findings import Extent as FindingsExtent

    args = (1.0, 1.5, TWO_PI + 6.0, TWO_PI + 6.6)  # one turn on, across the crown
    p = WallPatch.of_extent(JournalExtent(*args))
    assert p == WallPatch.of_extent(
        FindingsExtent(
            **dict(
                zip(("x_min_m", "x_max_m", "angle_start_rad", "angle_end_rad"), args, strict=True)
            )
        )
    )
    assert p.a_start == pytest.approx(6.0) and p.width_rad == pytest.approx(0.6)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.01, 1.5), st.floats(0.01, 1.5), st.floats(0.1, 2.0))
def test_a_patch_across_12_overlaps_each_of_its_pieces_by_the_piece(
    before: float, after: float, length: float
) -> None:
    crown = WallPatch(0.0, length, TWO_PI - before, TWO_PI + after)
    right = WallPatch(0.0, length, 0.0, after)  # the piece past 12 o'clock, as its own patch
    left = WallPatch(0.0, length, TWO_PI - before, TWO_PI)
    assert intersection_area(crown, right) == pytest.approx(length * after)
    assert intersection_area(crown, left) == pytest.approx(length * before)
    assert patch_iou(crown, right) + patch_iou(crown, left) == pytest.approx(1.0)
    assert patch_overlap(right, crown)[1] == pytest.approx(1.0)
