"""Two views of one patch of wall: the offline proposer weighs the previous waypoint's
candidates, and what it proposes depends on the two frames alone, so a resumed mission
(frames read back from the run folder) proposes exactly what an uninterrupted one did."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from culvert_vision.config.rig import load_rig
from culvert_vision.core.observation import Camera1Frame
from culvert_vision.core.ports import ProposalResult
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.mission import testing as T  # noqa: N812
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.records import Extent
from culvert_vision.mission.runner import MissionRunner
from culvert_vision.runfolder import read_journal
from mission.simple_planner import simple_plan  # tests/ is on the path (pyproject)

CIRCLE = CulvertCircle(0.6, 0.0, 0.0)
PATCHES = [Extent(2.6, 3.0, 1.3, 1.7), Extent(7.2, 7.6, 1.2, 1.6), Extent(12.8, 13.2, 4.5, 4.9)]


def _digest(f: Camera1Frame) -> str:
    h = hashlib.sha256(np.ascontiguousarray(f.rgb).data)
    if f.depth is not None:
        h.update(np.ascontiguousarray(f.depth).data)
    return h.hexdigest()[:12]


class TwoViewProposer(T.PatchProposer):
    """A scripted proposer whose answer names the previous frame it was given (x and a digest
    of its pixels and depth), as the offline proposer's answer depends on it."""

    uses_previous_frame = True

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.seen: dict[float, tuple[float, str] | None] = {}

    def propose(self, frame: Camera1Frame, previous: Camera1Frame | None = None) -> ProposalResult:
        res = super().propose(frame)
        prev = None if previous is None else (round(previous.x_m, 3), _digest(previous))
        self.seen[round(frame.x_m, 3)] = prev
        rois = tuple(
            dataclasses.replace(r, rationale=f"{r.rationale}; after {prev}") for r in res.rois
        )
        return dataclasses.replace(res, rois=rois)


def _runner(
    run_dir: Path, rig: Any, proposer: TwoViewProposer, faults: Any = None
) -> MissionRunner:
    return MissionRunner(
        run_dir=run_dir,
        robot=T.scripted_robot(rig, CIRCLE, faults=faults, camera1_size=(320, 180)),
        rig=rig,
        config=MissionConfig(length_m=15.0, waypoint_spacing_m=2.5),
        proposer=proposer,
        assessor=T.ScriptedAssessor(latency_s=20.0),
        fallback_proposer=T.PatchProposer(
            PATCHES[:1], CIRCLE, latency_s=0.5, name="offline-double"
        ),
        fallback_assessor=T.ScriptedAssessor(label="Partially Confirmed", latency_s=0.5),
        plan_fn=simple_plan,
    )


def test_a_resumed_mission_gives_the_two_view_proposer_the_same_previous_frames(
    tmp_path: Path,
) -> None:
    rig = load_rig()
    ref_p = TwoViewProposer(PATCHES, CIRCLE, latency_s=20.0)
    ref = _runner(tmp_path / "ref", rig, ref_p)
    ref.setup()
    ref.run()
    first = TwoViewProposer(PATCHES, CIRCLE, latency_s=20.0)
    broken = _runner(tmp_path / "run", rig, first, faults=T.FaultPlan({"camera1.capture": 4}))
    broken.setup()
    broken.run()
    assert json.loads((tmp_path / "run/findings.json").read_text())["summary"]["status"] == (
        "interrupted"
    )
    # A fresh process (fresh proposer, fresh robot) continues from the journal.
    second = TwoViewProposer(PATCHES, CIRCLE, latency_s=20.0)
    resumed = _runner(tmp_path / "run", rig, second)
    resumed.setup_resume(read_journal(tmp_path / "run/journal.jsonl"))
    resumed.run()
    # Every waypoint after the first got its previous waypoint's frame, 2.5 m back; the
    # waypoint after the interruption got it from the run folder, as it was captured.
    assert ref_p.seen[0.0] is None
    assert all(v is not None and abs(x - v[0] - 2.5) < 1e-6 for x, v in ref_p.seen.items() if x)
    before = set(first.seen)
    after_break = [x for x in second.seen if x not in before]
    assert after_break and any(second.seen[x][0] in before for x in after_break)  # type: ignore[index]
    assert {**first.seen, **second.seen} == ref_p.seen
    done = json.loads((tmp_path / "run/findings.json").read_text())
    want = json.loads((tmp_path / "ref/findings.json").read_text())
    assert done["summary"]["status"] == "completed"
    assert done["findings"] == want["findings"]


@pytest.fixture(scope="module")
def views() -> tuple[Camera1Frame, Camera1Frame, Camera1Frame]:
    """Three camera-1 frames (half resolution) of a generated culvert of a held-out seed:
    at x = 0, 2.5 m (both see the deformation D06 at x 3.3-4.2 m) and 7.5 m."""
    from culvert_vision.sim import generate_scene, make_sim_robot

    rig = load_rig()
    c1 = rig.camera1
    rig = dataclasses.replace(rig, camera1=c1.scaled(c1.width // 2, c1.height // 2))
    robot = make_sim_robot(generate_scene(2006, length_m=20.0, n_defects=8), rig, seed=0)
    robot.connect()
    out = []
    for x in (0.0, 2.5, 7.5):
        robot.base.move_to(x)
        robot.lights.all_off()
        robot.lights.set_flood(True)
        out.append(robot.camera1.capture())
    return out[0], out[1], out[2]


def _rois(res: ProposalResult) -> list[tuple[Any, ...]]:
    return [(r.box, r.confidence, r.rationale) for r in res.rois]


def test_proposals_depend_on_the_two_frames_not_on_what_the_proposer_saw_before(
    views: tuple[Camera1Frame, Camera1Frame, Camera1Frame],
) -> None:
    from culvert_vision.perception.offline import OfflineProposer

    a, b, far = views
    warm = OfflineProposer()
    warm.propose(far)
    warm.propose(a)  # a's candidates are now cached, as in a mission
    got = warm.propose(b, previous=a)
    cold = OfflineProposer().propose(b, previous=a)  # a resumed mission: nothing cached
    assert _rois(got) == _rois(cold)
    assert got.meta["previous_view_candidates"] == len(OfflineProposer().candidates(a)[0])
    # A frame further back than cross_view_max_gap_m is no second view of the same wall.
    alone = OfflineProposer().propose(b)
    too_far = OfflineProposer().propose(far, previous=b)  # 5 m back
    assert "previous_view_candidates" not in alone.meta
    assert "previous_view_candidates" not in too_far.meta


def test_a_patch_seen_from_both_waypoints_is_matched_and_one_seen_once_is_not(
    views: tuple[Camera1Frame, Camera1Frame, Camera1Frame],
) -> None:
    from culvert_vision.perception.offline import OfflineProposer, with_views

    a, b, _ = views
    p = OfflineProposer()
    cand_a, cand_b = p.candidates(a)[0], p.candidates(b)[0]
    assert cand_a and cand_b
    # Each of b's candidates against a's: the same candidates seen again match themselves
    # fully; against a view of other wall (b's candidates moved 30 m along) nothing matches.
    same = with_views(cand_b, cand_b, p.config)
    assert all(
        c.measurements["views"]["prev_overlap"] == 1.0 for c in same if "patch" in c.measurements
    )
    moved = [
        dataclasses.replace(
            c,
            measurements={
                **c.measurements,
                "patch": [v + 30.0 if i < 2 else v for i, v in enumerate(c.measurements["patch"])],
            },
        )
        for c in cand_b
        if "patch" in c.measurements
    ]
    assert all(c.measurements["views"]["prev_n"] == 0 for c in with_views(cand_b, moved, p.config))
    # The real second view: the deformation at x 3.3-4.2 m looks off from both waypoints.
    both = with_views(cand_b, cand_a, p.config)
    seen_twice = [c.measurements["patch"] for c in both if c.measurements["views"]["prev_n"] > 0]
    assert any(q[0] < 4.2 and q[1] > 3.3 for q in seen_twice), seen_twice
