"""The planner against a dense brute force (a grid 4x finer on every axis plus multi-start
L-BFGS-B) on seeded random ROIs: within 0.5 % of the best cost.

The unit test runs 12 ROIs (slow, ~5-10 s); ``benchmarks/viewpoint.py`` runs the issue's 100.
"""

from __future__ import annotations

import numpy as np
import pytest

from culvert_vision.planning import plan_viewpoints
from culvert_vision.planning.reference import brute_force, random_wall_rois


@pytest.mark.slow
def test_within_half_a_percent_of_the_dense_brute_force(rig, cfg, circle) -> None:
    rois = random_wall_rois(circle, 12, seed=2024)
    plan = plan_viewpoints(rois, circle, 0.0, rig, cfg)
    gaps = []
    for roi, res in zip(rois, plan.rois, strict=True):
        assert res.feasible, (roi.id, res.reason)
        # The planner's own cost is a valid upper bound for the exact pruning of the dense
        # search; the search is exhaustive all the same.
        ref = brute_force(roi, circle, 0.0, rig, cfg, refine=4, upper_bound=res.cost)
        gaps.append((res.cost - ref.cost) / ref.cost)
    gaps_a = np.asarray(gaps)
    assert np.all(gaps_a <= 0.005), gaps_a.max()
    assert np.median(gaps_a) <= 0.001
