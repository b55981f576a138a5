"""Planner configuration: weights, standoff, grid, travel window and quality bounds (YAML).

Degrees and metres in the file (names say so); the planner reads radians through the
``*_rad`` properties.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from culvert_vision.config.loader import load_model, packaged_config_path


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Weights(_Strict):
    """Weights of the dimensionless cost terms (paper III-C, J1 and J2)."""

    coverage: float = Field(default=100.0, ge=0)
    centering: float = Field(default=4.0, ge=0)
    size: float = Field(default=1.0, ge=0)
    obliquity: float = Field(default=1.0, ge=0)
    range: float = Field(default=4.0, ge=0)
    move: float = Field(default=0.002, ge=0)
    translation: float = Field(default=0.002, ge=0)


class Tolerances(_Strict):
    """Stage-2 tolerances Delta_psi, Delta_phi, Delta_x of the move and translation terms."""

    pan_deg: float = Field(default=5.0, gt=0)
    tilt_deg: float = Field(default=5.0, gt=0)
    x_m: float = Field(default=0.1, gt=0)


class Grid(_Strict):
    """Stage-1 grid steps. Axial x is gridded relative to each ROI's centre, so that one grid
    serves every ROI of a batch; poses outside the travel window are masked out."""

    pan_step_deg: float = Field(default=2.5, gt=0)
    tilt_step_deg: float = Field(default=2.5, gt=0)
    x_step_m: float = Field(default=0.05, gt=0)
    x_ahead_m: float = Field(default=0.15, ge=0)


class Travel(_Strict):
    """Allowed axial window: [robot_x - reverse_tolerance_m, robot_x + max_advance_m]."""

    reverse_tolerance_m: float = Field(default=0.2, ge=0)
    max_advance_m: float = Field(default=10.0, ge=0)


class Quality(_Strict):
    """Bounds a pose must meet to count as imaging an ROI (feasibility and stop merging)."""

    min_range_m: float = Field(default=0.25, gt=0)
    max_range_m: float = Field(default=1.6, gt=0)
    max_obliquity_deg: float = Field(default=75.0, gt=0, le=90)
    merge_range_tolerance: float = Field(default=0.35, ge=0)
    merge_obliquity_slack_deg: float = Field(default=10.0, ge=0, le=90)


class Stage2(_Strict):
    max_iter: int = Field(default=50, ge=0)
    fd_step_rad: float = Field(default=1e-4, gt=0)
    fd_step_m: float = Field(default=1e-4, gt=0)


class Tiling(_Strict):
    """Tiled close-ups of an ROI that no single pose frames (see ``planning/tiling.py``)."""

    enabled: bool = True
    max_tiles: int = Field(default=12, ge=1, le=64)
    #: Share of a tile's footprint that its neighbours' footprints overlap.
    overlap_fraction: float = Field(default=0.2, ge=0, lt=0.9)
    #: Unrolled grid cell (m) the set cover and the covered share are computed on.
    cell_m: float = Field(default=0.02, gt=0)
    #: Share of the patch the tiles aim to cover (the greedy cover stops there).
    target_share: float = Field(default=0.98, gt=0, le=1)
    #: ROIs whose near end lies farther ahead (m) are not tiled: a nearer waypoint sees them.
    max_distance_m: float = Field(default=4.0, gt=0)
    #: A single view of a tiled-size ROI is kept unless the tiles cover at least this share.
    min_share_over_single: float = Field(default=0.9, gt=0, le=1)
    #: Also tile every ROI that one far view frames whole (finer close-ups, but on make demo 85
    #: close-ups instead of 19 and twice the field time). Off: the resolution rule below decides.
    tile_far_single_views: bool = False
    #: Resolution (mm of wall per pixel) a single view must reach on an ROI's patch ...
    fine_mm_per_px: float | None = Field(default=1.5, gt=0)
    #: ... on at least this share of it; else the ROI (larger than one tile) is tiled.
    #: ``fine_mm_per_px: null`` turns the rule off (single views kept whatever they resolve);
    #: 1.5, the default, is the measured setting (planner.yaml).
    min_fine_share: float = Field(default=0.5, gt=0, le=1)


class PlannerConfig(_Strict):
    """All planner settings; see ``configs/planner.yaml`` for what each one is for."""

    standoff_m: float = Field(default=0.65, gt=0)
    target_area_fraction: float = Field(default=0.15, gt=0, lt=1)
    margin_fraction: float = Field(default=0.05, ge=0, lt=0.5)
    softplus_sharpness: float = Field(default=100.0, gt=0)
    lens_cone_deg: float = Field(default=70.0, gt=0, lt=90)
    max_points: int = Field(default=24, ge=3)
    merge: bool = True
    weights: Weights = Weights()
    tolerances: Tolerances = Tolerances()
    grid: Grid = Grid()
    travel: Travel = Travel()
    quality: Quality = Quality()
    stage2: Stage2 = Stage2()
    tiling: Tiling = Tiling()

    @model_validator(mode="after")
    def _ranges(self) -> PlannerConfig:
        q = self.quality
        if not q.min_range_m < q.max_range_m:
            raise ValueError(
                f"quality.min_range_m ({q.min_range_m}) must be below quality.max_range_m "
                f"({q.max_range_m})"
            )
        if not q.min_range_m <= self.standoff_m <= q.max_range_m:
            raise ValueError(
                f"standoff_m ({self.standoff_m}) must lie within [quality.min_range_m, "
                f"quality.max_range_m] = [{q.min_range_m}, {q.max_range_m}]"
            )
        return self

    @property
    def lens_cone_rad(self) -> float:
        return float(np.deg2rad(self.lens_cone_deg))

    def settings(self) -> dict[str, Any]:
        """The settings a plan reports (JSON-able, degrees and metres)."""
        return {
            "standoff_m": self.standoff_m,
            "target_area_fraction": self.target_area_fraction,
            "margin_fraction": self.margin_fraction,
            "softplus_sharpness": self.softplus_sharpness,
            "lens_cone_deg": self.lens_cone_deg,
            "weights": self.weights.model_dump(),
            "tolerances": self.tolerances.model_dump(),
            "grid": self.grid.model_dump(),
            "travel": self.travel.model_dump(),
            "quality": self.quality.model_dump(),
            "merge": self.merge,
            "tiling": self.tiling.model_dump(),
        }


def default_planner_path() -> Path:
    return packaged_config_path("planner.yaml")


def load_planner_config(path: str | Path | None = None) -> PlannerConfig:
    """Load planner settings (default: the shipped ``configs/planner.yaml``)."""
    return load_model(path or default_planner_path(), PlannerConfig)
