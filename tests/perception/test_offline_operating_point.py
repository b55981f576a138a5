"""The offline proposer's operating point (``min_probability``): chosen by
``tools/offline_training.py operating-point`` on the tuning seeds, neither trained on nor held
out, choosing in each frame as the proposer chooses (the candidates at the threshold or above,
most probable first, 3 at most)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _tool() -> ModuleType:
    """tools/offline_training.py (its operating-point stage needs no [train] extra)."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    spec = importlib.util.spec_from_file_location(
        "offline_training_op", REPO / "tools" / "offline_training.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _frames() -> list[dict[str, Any]]:
    # Two scenes whose defects share an id: they are different defects.
    return [
        {
            "scene": "a",
            "defects": ["D1", "D2"],
            "p": [0.9, 0.5, 0.3, 0.2],
            "hits": [["D1"], [], ["D2"], ["D2"]],
        },
        {"scene": "a", "defects": ["D1", "D2"], "p": [0.05, 0.12], "hits": [["D1"], []]},
        {"scene": "b", "defects": ["D1"], "p": [], "hits": []},
    ]


def test_operating_curve_counts_what_the_proposer_would_propose_in_each_frame() -> None:
    tool = _tool()
    rows = {r["min_probability"]: r for r in tool.operating_curve(_frames(), (0.04, 0.1, 0.4))}
    # 0.1: the first frame's top 3 (0.2 is a fourth), the second frame's 0.12 (a miss); b:D1
    # is never found, a:D1 and a:D2 are.
    assert (rows[0.1]["rois"], rows[0.1]["found"], rows[0.1]["defects"]) == (4, 2, 3)
    assert rows[0.1]["precision"] == pytest.approx(2 / 4)
    assert rows[0.1]["recall"] == pytest.approx(2 / 3)
    # 0.04: the second frame's 0.05 joins (a hit): 3 of 5.
    assert (rows[0.04]["rois"], rows[0.04]["precision"]) == (5, pytest.approx(3 / 5))
    # 0.4: 0.9 and 0.5 only; D2 is lost.
    assert (rows[0.4]["rois"], rows[0.4]["found"]) == (2, 1)
    # Two ROIs a frame at most: the 0.3 hit on D2 is cut, and D2 with it.
    two = tool.operating_curve(_frames(), (0.1,), max_rois=2)[0]
    assert (two["rois"], two["found"]) == (3, 1)


def test_operating_point_is_the_lowest_threshold_reaching_the_target_precision() -> None:
    tool = _tool()
    curve = tool.operating_curve(_frames(), (0.04, 0.1, 0.4))
    f1 = {r["min_probability"]: r["f1"] for r in curve}
    assert f1[0.04] == pytest.approx(2 * (2 / 3) * 0.6 / (2 / 3 + 0.6))
    # precision 0.6 / 0.5 / 0.5: 0.04 is the lowest reaching 0.5, and the only one at 0.6.
    assert tool.choose_operating_point(curve, 0.5)["min_probability"] == 0.04
    assert tool.choose_operating_point(curve, 0.6)["min_probability"] == 0.04
    raised = [{**r, "precision": 0.9 if r["min_probability"] == 0.4 else 0.5} for r in curve]
    assert tool.choose_operating_point(raised, 0.73)["min_probability"] == 0.4
    # None reaches it: the most precise, the lower threshold of equals.
    assert tool.choose_operating_point(curve, 0.95)["min_probability"] == 0.04
    assert tool.choose_operating_point(raised, 0.95)["min_probability"] == 0.4


def test_tuning_seeds_are_neither_training_nor_held_out_seeds() -> None:
    _tool()
    import offline_common as oc

    tuning = set(oc.TUNING_SEEDS)
    assert tuning and not tuning & set(oc.TRAIN_SEEDS) and not tuning & set(oc.HELD_OUT_SEEDS)


def test_the_tool_scores_a_frame_as_the_mission_s_proposer_chooses_from_it() -> None:
    """What the operating point is chosen on is what the mission's proposer does: on two
    waypoints of a tuning scene, the tool's per-frame top 3 at the default threshold are the
    proposer's ROIs (their confidences), the second frame with the first as its previous view."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.perception.offline import OfflineProposer

    tool = _tool()
    import offline_common as oc

    name = f"generated:{oc.TUNING_SEEDS[0]}"
    scene = oc.scene_for(name)
    robot, _ = oc.make_robot(scene, load_rig(), 0)
    scorer, proposer = OfflineProposer(select=False), OfflineProposer()
    prev = None
    n = 0
    for f in list(oc.frames(robot, np.array([10.0, 12.5]))):
        row = tool.score_frame(scorer, f, prev, scene, name)
        rois = proposer.propose(f, previous=prev).rois
        prev = f
        p = np.sort(np.asarray(row["p"]))[::-1]
        kept = p[p >= proposer.config.min_probability][: proposer.config.max_rois]
        assert len(row["hits"]) == len(row["p"])
        conf = np.array([r.confidence for r in rois], dtype=np.float64)
        np.testing.assert_allclose(conf, kept, atol=1e-6)
        n += len(rois)
    assert n >= 4  # seed 2007: 3 proposed at 10 m (P 0.96, 0.36, 0.28), 2 at 12.5 m
