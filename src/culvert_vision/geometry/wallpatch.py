"""Patches of the culvert wall in unrolled coordinates, and how much two of them overlap.

A patch is an x range along the axis (m) times an arc of wall angle (rad from the crown,
clockwise looking along +x, :func:`culvert_vision.geometry.culvert.wall_angle`). The arc is
``[a_start, a_end]`` with ``a_end >= a_start``; a patch across the crown (12 o'clock) keeps its
start in ``[0, 2 pi)`` and lets its end pass ``2 pi``, so no patch is ever split in two.

The overlap of two arcs is the *length of their intersection on the circle*: the sum of the
pieces where arc B (at shifts ``-2 pi, 0, +2 pi``) meets arc A. Taking only the largest piece
(as the controller's merging once did) is wrong whenever the intersection is two pieces: two
arcs that together wrap the whole circle, such as a patch over most of the wall and one across
the crown, meet on both sides of the crown. The sum is exact because, with both widths at most
``2 pi`` and the starts wrapped, the three shifted copies of B are disjoint, so their meets
with A never count the same wall twice. The controller's ROI merging, the evaluation and the
history all use this one definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """Angle into ``[0, 2 pi)``; ``-1e-300 % 2 pi`` is ``2 pi`` in floating point, hence the
    guard."""
    w = a % TWO_PI
    return 0.0 if w >= TWO_PI else w


class ExtentLike(Protocol):
    """What the run folder's records call a patch (the journal's and findings.json's
    ``extent``, a simulated defect): the same four numbers, with units in the names."""

    @property
    def x_min_m(self) -> float: ...
    @property
    def x_max_m(self) -> float: ...
    @property
    def angle_start_rad(self) -> float: ...
    @property
    def angle_end_rad(self) -> float: ...


@dataclass(frozen=True)
class WallPatch:
    """A wall patch: ``x_min <= x_max`` (m) and ``a_start <= a_end`` (rad; see the module)."""

    x_min: float
    x_max: float
    a_start: float
    a_end: float

    def __post_init__(self) -> None:
        if not (self.x_max >= self.x_min and self.a_end >= self.a_start):
            raise ValueError(f"degenerate wall patch {self}: need x_max >= x_min, a_end >= a_start")

    @classmethod
    def normalised(cls, x_min: float, x_max: float, a_start: float, a_end: float) -> WallPatch:
        """Start wrapped into ``[0, 2 pi)``, width kept (capped at a full turn)."""
        width = min(max(a_end - a_start, 0.0), TWO_PI)
        a0 = wrap_angle(a_start)
        return cls(float(x_min), float(x_max), a0, a0 + width)

    @classmethod
    def of_extent(cls, e: ExtentLike) -> WallPatch:
        """The patch of a record's extent (start wrapped, width kept)."""
        return cls.normalised(e.x_min_m, e.x_max_m, e.angle_start_rad, e.angle_end_rad)

    @classmethod
    def covering(cls, x: ArrayLike, angles: ArrayLike) -> WallPatch:
        """The smallest patch holding wall points given as x (N,) and wall angle (N,): the x
        range, and the arc that is the complement of the largest gap between the angles."""
        xs = np.asarray(x, dtype=np.float64).reshape(-1)
        ang = np.sort(np.mod(np.asarray(angles, dtype=np.float64).reshape(-1), TWO_PI))
        if xs.size == 0 or ang.size != xs.size:
            raise ValueError(
                f"need as many angles as x values, at least one; got {ang.size} and {xs.size}"
            )
        if ang.size == 1:
            a0 = a1 = float(ang[0])
        else:
            gaps = np.diff(np.concatenate([ang, [ang[0] + TWO_PI]]))
            i = int(np.argmax(gaps))
            a0 = float(ang[(i + 1) % ang.size])
            a1 = float(ang[i]) + (TWO_PI if i + 1 < ang.size else 0.0)
            if a1 < a0:
                a1 += TWO_PI
        return cls.normalised(float(xs.min()), float(xs.max()), a0, a1)

    @property
    def length_m(self) -> float:
        """Extent along the axis (m)."""
        return self.x_max - self.x_min

    @property
    def width_rad(self) -> float:
        """Extent around the clock (rad of wall angle)."""
        return self.a_end - self.a_start

    @property
    def area(self) -> float:
        """Unrolled area in m rad (times the radius for m^2)."""
        return self.length_m * self.width_rad

    @property
    def centre(self) -> tuple[float, float]:
        """(x, wall angle in [0, 2 pi)) of the patch's centre."""
        return 0.5 * (self.x_min + self.x_max), wrap_angle(0.5 * (self.a_start + self.a_end))

    def contains(self, x: float, a: float) -> bool:
        """Whether the wall point (x, angle a, any turn) lies in the patch."""
        if not (self.x_min <= x <= self.x_max):
            return False
        return wrap_angle(a - self.a_start) <= self.width_rad + 1e-12

    def shifted(self, dx_m: float = 0.0, da_rad: float = 0.0) -> WallPatch:
        """The patch moved by ``dx_m`` along x and turned by ``da_rad`` about the axis."""
        return WallPatch.normalised(
            self.x_min + dx_m, self.x_max + dx_m, self.a_start + da_rad, self.a_end + da_rad
        )


def arc_overlap(a0: float, a1: float, b0: float, b1: float) -> float:
    """Length (rad) of the intersection of arcs ``[a0, a1]`` and ``[b0, b1]`` on the circle
    (each end >= its start, any turn; widths capped at a full turn). See the module docstring
    for why the pieces are summed."""
    wa = min(max(a1 - a0, 0.0), TWO_PI)
    wb = min(max(b1 - b0, 0.0), TWO_PI)
    a0, b0 = wrap_angle(a0), wrap_angle(b0)
    total = 0.0
    for k in (-1, 0, 1):
        total += max(0.0, min(a0 + wa, b0 + wb + k * TWO_PI) - max(a0, b0 + k * TWO_PI))
    return min(total, wa, wb)


def intersection_area(p: WallPatch, q: WallPatch) -> float:
    """Unrolled area (m rad) the two patches share."""
    dx = min(p.x_max, q.x_max) - max(p.x_min, q.x_min)
    if dx <= 0.0:
        return 0.0
    return dx * arc_overlap(p.a_start, p.a_end, q.a_start, q.a_end)


def patch_iou(p: WallPatch, q: WallPatch) -> float:
    """Intersection over union in unrolled coordinates, in [0, 1]; 0 for two empty patches."""
    inter = intersection_area(p, q)
    union = p.area + q.area - inter
    return min(1.0, inter / union) if union > 0.0 else 0.0


def patch_overlap(p: WallPatch, q: WallPatch) -> tuple[float, float]:
    """(IoU, intersection over the smaller patch's area), each in [0, 1]."""
    inter = intersection_area(p, q)
    if inter <= 0.0:
        return 0.0, 0.0
    smaller = min(p.area, q.area)
    return patch_iou(p, q), min(1.0, inter / smaller)
