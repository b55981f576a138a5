"""Typed inputs and outputs of the viewpoint planner (the planner contract of the brief)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from culvert_vision.geometry.checks import check_points

#: First words of every ``ViewpointResult.reason``: what a caller can branch on.
REASON_CODES: tuple[str, ...] = (
    "out of reach",
    "occluded by the robot body",
    "too close",
    "too far",
    "too oblique",
    "too large",
    "no points",
    "tile limit",
)


def _num(v: float, digits: int | None = None) -> float | None:
    """A finite float for JSON (rounded to ``digits`` decimals when given), else None."""
    f = float(v)
    if not np.isfinite(f):
        return None
    return round(f, digits) if digits is not None else f


def _pose_json(v: TileResult | ViewpointResult) -> dict[str, Any]:
    """The fields a tile and a viewpoint write alike, first and in this order."""
    return {
        "id": v.id,
        "feasible": bool(v.feasible),
        "reason": v.reason,
        "pan_deg": _num(v.pan_deg, 6),
        "tilt_deg": _num(v.tilt_deg, 6),
        "x_m": _num(v.x_m, 6),
    }


@dataclass(frozen=True, eq=False)
class RoiTarget:
    """A region of interest to re-image: its points in the CCF, shape (M, 3), M >= 1.

    The points need not lie exactly on the wall: the planner clips them onto the culvert
    circle and takes the inward normal at their centroid.
    """

    id: str
    points_S: NDArray[np.float64]

    def __init__(self, id: str, points_S: ArrayLike) -> None:
        object.__setattr__(self, "id", str(id))
        object.__setattr__(self, "points_S", check_points(points_S, f"ROI {id!r} points_S"))


class _PanTiltDeg:
    """``pan_deg`` and ``tilt_deg`` of a pose held in radians (for reports and JSON)."""

    pan_rad: float
    tilt_rad: float

    @property
    def pan_deg(self) -> float:
        return float(np.rad2deg(self.pan_rad))

    @property
    def tilt_deg(self) -> float:
        return float(np.rad2deg(self.tilt_rad))


@dataclass(frozen=True)
class TileResult(_PanTiltDeg):
    """One close-up of a tiled ROI: the wall patch it was planned for (unrolled: x range, arc
    in rad), its pose, and the share of the parent ROI's patch its image covers. An infeasible
    tile (``reason`` from :data:`REASON_CODES`) covers nothing; ``reason`` of a feasible tile
    is None."""

    id: str
    feasible: bool
    reason: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    x_min_m: float
    x_max_m: float
    angle_start_rad: float
    angle_end_rad: float
    covered_share: float

    def to_json(self) -> dict[str, Any]:
        return {
            **_pose_json(self),
            "patch": {
                "x_min_m": _num(self.x_min_m, 6),
                "x_max_m": _num(self.x_max_m, 6),
                "angle_start_rad": _num(self.angle_start_rad, 6),
                "angle_end_rad": _num(self.angle_end_rad, 6),
            },
            "covered_share": _num(self.covered_share, 4),
        }


@dataclass(frozen=True)
class ViewpointResult(_PanTiltDeg):
    """The camera-2 pose chosen for one ROI.

    For an infeasible ROI (``feasible`` False, ``reason`` says why, starting with one of
    :data:`REASON_CODES`) the pose and terms are the best attempt, for diagnosis only: never
    command them. ``cost`` is J1 at the pose (the quality objective); ``terms`` holds each
    dimensionless term, unweighted, plus diagnostics (``range_m``, ``obliquity_deg``,
    ``min_margin_px``).

    A tiled ROI (one no single pose frames) has its close-ups in ``tiles`` and the share of
    its patch they cover in ``covered_share``; it is feasible when any tile is, and its pose
    is then the first feasible tile's.
    """

    id: str
    feasible: bool
    reason: str | None
    pan_rad: float
    tilt_rad: float
    x_m: float
    cost: float
    terms: dict[str, float] = field(default_factory=dict)
    tiles: tuple[TileResult, ...] = ()
    covered_share: float | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-able dict, degrees for angles; NaN (no pose at all) becomes null."""
        return {
            **_pose_json(self),
            "cost": _num(self.cost),
            "terms": {k: _num(v) for k, v in self.terms.items()},
            **(
                {
                    "tiles": [t.to_json() for t in self.tiles],
                    "covered_share": _num(self.covered_share or 0.0, 4),
                }
                if self.tiles
                else {}
            ),
        }


@dataclass(frozen=True)
class Stop(_PanTiltDeg):
    """One stop of the visit schedule: a pose and the ROIs it images."""

    x_m: float
    pan_rad: float
    tilt_rad: float
    roi_ids: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "x_m": _num(self.x_m, 6),
            "pan_deg": _num(self.pan_deg, 6),
            "tilt_deg": _num(self.tilt_deg, 6),
            "roi_ids": list(self.roi_ids),
        }


@dataclass(frozen=True)
class PlanResult:
    """Viewpoints per ROI (input order), the visit schedule (ascending x) and the settings."""

    rois: list[ViewpointResult]
    schedule: list[Stop]
    settings: dict[str, Any]

    def by_id(self, roi_id: str) -> ViewpointResult:
        for r in self.rois:
            if r.id == roi_id:
                return r
        raise KeyError(f"no ROI {roi_id!r} in this plan; ids: {[r.id for r in self.rois]}")

    def to_json(self) -> dict[str, Any]:
        return {
            "rois": [r.to_json() for r in self.rois],
            "settings": self.settings,
            "schedule": [s.to_json() for s in self.schedule],
        }
