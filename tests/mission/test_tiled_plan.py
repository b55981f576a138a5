"""A long ROI in the mission: planned as tiles, journalled (the codec round-trips its tiles),
visited as stops of that ROI in ascending x, and listed in findings.json with its covered
share."""

from __future__ import annotations

import numpy as np

from culvert_vision.config import load_rig
from culvert_vision.geometry import CulvertCircle
from culvert_vision.geometry.culvert import wall_point
from culvert_vision.mission import analysis
from culvert_vision.mission.findings import _tile_warnings, _viewpoint_json
from culvert_vision.mission.records import Extent, FitRecord, Hypothesis, PlanRecord, RoiRecord
from culvert_vision.mission.runner import default_plan_fn
from culvert_vision.runfolder.codec import decode, encode


def test_a_long_roi_is_planned_journalled_and_listed_as_tiles() -> None:
    circle = CulvertCircle(0.6, 0.0, -0.05)
    X, A = np.meshgrid(np.linspace(2.0, 4.5, 6), np.linspace(1.45, 1.65, 3))
    outline = wall_point(X.ravel(), A.ravel(), circle)
    roi = RoiRecord(
        "W00-R1", 0, 0, Hypothesis((0.1, 0.1, 0.9, 0.3), "long crack", 0.9),
        tuple(tuple(float(v) for v in p) for p in outline), (3.25, -0.6, -0.05),
        Extent(2.0, 4.5, 1.45, 1.65), (2.5, 0.12), 3.0, 2.0,
    )  # fmt: skip
    fit = FitRecord(0, circle.radius_m, circle.center_y_m, circle.center_z_m, "fit")
    plan = analysis.plan_record(0, [roi], fit, 1.5, load_rig(), default_plan_fn())
    vp = plan.viewpoints[0]
    assert vp.feasible and len(vp.tiles) >= 4 and (vp.covered_share or 0) >= 0.9
    stops = [s for s in plan.stops if "W00-R1" in s.roi_ids]
    assert len(stops) >= 4
    assert [s.x_m for s in stops] == sorted(s.x_m for s in stops)
    assert all(t.extent.x_min_m >= 2.0 - 1e-6 and t.extent.x_max_m <= 4.5 + 1e-6 for t in vp.tiles)
    assert decode(PlanRecord, encode(plan)) == plan
    j = _viewpoint_json(vp)
    assert j is not None and len(j["tiles"]) == len(vp.tiles) and j["covered_share"] >= 0.9
    assert _tile_warnings(vp)[0].startswith(f"tiled: {len(vp.tiles)} of {len(vp.tiles)} tiles")
