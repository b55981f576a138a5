"""The mosaic a tiled ROI's assessor sees beside its tiles: the close-ups resampled onto the
unrolled wall over the ROI's patch (``condition.mosaic``, registered by the culvert fit and
the calibrated close-ups' poses). Pure: frames in, a :class:`~culvert_vision.core.WallMosaic`
out."""

from __future__ import annotations

import math
from typing import Any

from culvert_vision.core.observation import Camera2Frame, WallMosaic
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.mission.records import Extent, FitRecord

#: Longest side (px) of the mosaic an assessor gets (VLMs downscale larger images anyway).
MOSAIC_MAX_SIDE_PX = 2048
#: Finest cell (m) of the assessor's mosaic: about a close-up's resolution at the standoff.
MOSAIC_MIN_CELL_M = 0.0008
#: The mosaic reaches this far (m) past the ROI's patch on every side (its surroundings).
MOSAIC_MARGIN_M = 0.1


def mosaic_patch(
    extent: Extent, radius_m: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The mosaic's x range (m) and wall-angle range (rad) around an ROI's patch."""
    g = MOSAIC_MARGIN_M
    da = g / radius_m
    return (
        (extent.x_min_m - g, extent.x_max_m + g),
        (extent.angle_start_rad - da, extent.angle_end_rad + da),
    )


def mosaic_cell_m(extent: Extent, radius_m: float) -> float:
    """The cell (m a pixel) that keeps the mosaic's longest side within
    :data:`MOSAIC_MAX_SIDE_PX`."""
    (x0, x1), (a0, a1) = mosaic_patch(extent, radius_m)
    span = max(x1 - x0, (a1 - a0) * radius_m)
    return max(MOSAIC_MIN_CELL_M, span / MOSAIC_MAX_SIDE_PX)


def roi_mosaic(closeups: list[Camera2Frame], fit: FitRecord, extent: Extent) -> WallMosaic | None:
    """The mosaic of a tiled ROI's close-ups over its patch on the fitted culvert; None with
    fewer than two close-ups."""
    from culvert_vision.condition.mosaic import Tile, build_mosaic

    if len(closeups) < 2:
        return None
    circle = CulvertCircle(fit.radius_m, fit.center_y_m, fit.center_z_m)
    xr, ar = mosaic_patch(extent, fit.radius_m)
    tiles = [Tile(c.rgb, c.camera, c.T_S_C2, f"closeup-{i}") for i, c in enumerate(closeups, 1)]
    mos = build_mosaic(tiles, circle, xr, ar, mosaic_cell_m(extent, fit.radius_m))
    v = mos.view
    return WallMosaic(
        rgb=mos.rgb,
        valid=v.valid,
        x_range_m=(v.x0_m, v.x0_m + v.shape[1] * v.cell_m),
        angle_range_rad=(v.s0_m / v.radius_m, (v.s0_m + v.shape[0] * v.cell_m) / v.radius_m),
        cell_m=v.cell_m,
        radius_m=fit.radius_m,
        tiles=len(closeups),
    )


def mosaic_note(m: WallMosaic) -> dict[str, Any]:
    """What the journal records of the mosaic an assessor was shown."""
    return {
        "tiles": m.tiles,
        "width_px": int(m.rgb.shape[1]),
        "height_px": int(m.rgb.shape[0]),
        "cell_mm": round(m.cell_m * 1000.0, 3),
        "x_range_m": [round(m.x_range_m[0], 3), round(m.x_range_m[1], 3)],
        "angle_range_deg": [round(math.degrees(a), 2) for a in m.angle_range_rad],
        "seen_share": round(m.seen_share, 4),
    }
