"""Issue 26: the exit-aware schedule, field time portal to portal and its floor, the VLM slots
kept for proposals, and camera-1 frames on the move."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_controller import assessment, capture, drive, fit, frame, kinds, plan_for, proposal, roi

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.rig import motion_check
from culvert_vision.mission import controller as C  # noqa: N812
from culvert_vision.mission.fieldtime import field_floor, route_m


def _order(s: C.MissionState) -> list[tuple[str, object]]:
    return [(k, v.x_m if k == "stop" else v) for k, v in C.robot_agenda(s)]


def _plan_waypoint(s: C.MissionState, k: int, xs: list[float]) -> C.MissionState:
    rois = tuple(roi(k, i, x + 0.1, 1.0 + i) for i, x in enumerate(xs))
    s, _ = drive(
        s,
        [
            C.ProposalReady(proposal(k, len(rois))),
            C.Analysed(k, fit(k), rois),
            C.Planned(plan_for(k, rois, xs)),
        ],
    )
    return s


def test_entrance_exit_surveys_out_then_inspects_back_in_the_order_the_walk_meets() -> None:
    cfg = C.MissionConfig(length_m=15.0, exit="entrance", frames_on_the_move=True)
    s, acts = drive(C.initial_state(cfg), [C.Start()])
    assert kinds(acts) == ["CaptureFrame"] and acts[0].on_the_move
    # Every frame goes first, on the way out, whatever answers are in: nothing waits on them.
    s, acts = drive(s, [C.FrameCaptured(frame(0, 0.0))])
    assert kinds(acts) == ["CaptureFrame", "RequestProposal"] and acts[0].x_m == 5.0
    s = _plan_waypoint(s, 0, [1.0, 4.0])
    s, acts = drive(s, [C.FrameCaptured(frame(1, 5.0))])
    last = next(a for a in acts if isinstance(a, C.CaptureFrame))
    assert (last.waypoint, last.on_the_move) == (2, False)  # it turns round there: it stops
    s, acts = drive(s, [C.FrameCaptured(frame(2, 10.0))])
    assert _order(s)[-1] == ("wait", 1)  # the far end waits for the last plans
    s = _plan_waypoint(s, 1, [6.0])
    assert _order(s)[-1] == ("wait", 2)
    s = _plan_waypoint(s, 2, [3.5, 11.0])  # a stop of a later waypoint below an earlier one's
    assert _order(s) == [
        ("frame", 0),
        ("frame", 1),
        ("frame", 2),
        ("stop", 11.0),
        ("stop", 6.0),
        ("stop", 4.0),
        ("stop", 3.5),
        ("stop", 1.0),
        ("exit", 0.0),
    ]
    # The walk back never turns: x only decreases from the last frame to the portal.
    xs = [v for k, v in _order(s)[3:]]
    assert xs == sorted(xs, reverse=True)


def test_the_mission_ends_out_at_its_exit_portal_and_only_then_writes_findings() -> None:
    cfg = C.MissionConfig(length_m=4.0, exit="far")
    s, acts = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    s = _plan_waypoint(s, 0, [1.5])
    s, acts = drive(s, [C.StopVisited(capture(s.plans[0].stops[0]))])
    assert "LeaveCulvert" in kinds(acts) and "WriteFindings" not in kinds(acts)
    leave = next(a for a in acts if isinstance(a, C.LeaveCulvert))
    assert leave.x_m == 4.0
    s, acts = drive(s, [C.AssessmentReady(assessment("W00-R1"))])
    assert acts == []  # assessed, but the robot is not out yet
    s, acts = drive(s, [C.LeftCulvert(4.0)])
    assert kinds(acts) == ["WriteFindings"] and s.exited


def test_without_an_exit_the_mission_ends_where_its_last_work_ended_as_before() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    s, _ = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    s = _plan_waypoint(s, 0, [1.5])
    assert _order(s) == [("frame", 0), ("stop", 1.5)]


def test_assessments_leave_a_slot_for_proposals_while_frames_remain() -> None:
    cfg = C.MissionConfig(length_m=15.0, next_frame="sweep", sweep_waypoints=1, vlm_max_in_flight=2)
    s, _ = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    s = _plan_waypoint(s, 0, [0.5, 1.0, 1.5])
    for stop in s.plans[0].stops:
        s, acts = drive(s, [C.StopVisited(capture(stop))])
    vlm = [k for k in s.in_flight if k.startswith(("assess:", "propose:"))]
    assert vlm == ["assess:W00-R1:primary"]  # one of two slots: the other waits for W01's frame
    s, acts = drive(s, [C.FrameCaptured(frame(1, 5.0))])
    assert "RequestProposal" in kinds(acts)  # the robot's next answer starts at once
    # Once every frame is in, assessments may fill every slot.
    cfg0 = C.MissionConfig(length_m=4.0, vlm_max_in_flight=2)
    s, _ = drive(C.initial_state(cfg0), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    s = _plan_waypoint(s, 0, [0.5, 1.0, 1.5])
    for stop in s.plans[0].stops:
        s, _ = drive(s, [C.StopVisited(capture(stop))])
    assert sum(k.startswith("assess:") for k in s.in_flight) == 2


def test_the_floor_walks_through_every_frame_and_close_up_to_the_exit() -> None:
    for exit_, walk in (("far", 15.0), ("entrance", 2 * 11.0), (None, 11.0)):
        cfg = C.MissionConfig(length_m=15.0, exit=exit_)
        s, _ = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
        s = _plan_waypoint(s, 0, [1.0, 11.0])
        for stop in s.plans[0].stops:
            s, _ = drive(s, [C.StopVisited(capture(stop))])
        fl = field_floor(s, 0.5, 5.0)
        assert (fl.walk_m, fl.stops) == (pytest.approx(walk), 2), exit_
        assert fl.floor_s == pytest.approx(walk / 0.5 + 10.0)


@settings(max_examples=60, deadline=None)
@given(
    start=st.floats(0, 20),
    xs=st.lists(st.floats(0, 20), min_size=1, max_size=5),
    exit_=st.one_of(st.none(), st.floats(0, 20)),
)
def test_route_is_the_shortest_walk_through_every_place(
    start: float, xs: list[float], exit_: float | None
) -> None:
    # Brute force: the best visiting order of the places (a walk on a line: the length of
    # the piecewise path), which route_m must equal.
    best = math.inf
    for perm in itertools.permutations(xs):
        path = [start, *perm] + ([exit_] if exit_ is not None else [])
        best = min(best, sum(abs(b - a) for a, b in itertools.pairwise(path)))
    assert route_m(start, xs, exit_) == pytest.approx(best, abs=1e-9)


def test_motion_blur_is_the_wall_corner_pixel_moving_during_the_exposure() -> None:
    """The check's blur equals the displacement of the image point that sees the wall at the
    frame's corner when the camera moves v T forward (projected, not the formula)."""
    rig = load_rig()
    assert rig.camera1_exposure_s is not None
    R = 0.6
    m = motion_check(rig, R)
    cam = rig.camera1
    u, v = cam.width - 1e-6 - cam.cx, cam.height - 1e-6 - cam.cy  # corner offsets (px)
    u, v = max(cam.cx, u), max(cam.cy, v)
    ray = np.array([u / cam.fx, v / cam.fy, 1.0])
    z = R / math.hypot(ray[0], ray[1])  # depth where that ray meets the wall R off the axis
    p = ray * z
    d = rig.base_speed_m_s * rig.camera1_exposure_s
    q = p - np.array([0.0, 0.0, d])  # the camera moved d along its optical axis
    moved = math.hypot(cam.fx * q[0] / q[2] - u, cam.fy * q[1] / q[2] - v)
    assert m.blur_px == pytest.approx(moved, rel=0.02)
    assert m.ok and m.blur_px < 1.0  # the shipped rig's 1.5 ms exposure at 0.3 m/s
    slow = motion_check(rig, R, speed_m_s=1.2)
    assert not slow.ok and "motion blur" in slow.reason


def _need_ordered(length_m: float = 20.0, slots: int = 1) -> C.MissionConfig:
    return C.MissionConfig(
        length_m=length_m,
        exit="entrance",
        frames_on_the_move=True,
        need_ordered=True,
        vlm_max_in_flight=slots,
        vlm_reserved_for_proposals=0,
        stop_reach_m=6.0,
    )


def _requested(acts: list[C.Action]) -> list[int]:
    return [a.waypoint for a in acts if isinstance(a, C.RequestProposal)]


def test_a_free_slot_proposes_the_frame_the_walk_back_needs_first() -> None:
    s, acts = drive(C.initial_state(_need_ordered()), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    assert _requested(acts) == [0]  # the only frame yet: the slot would idle otherwise
    s, acts = drive(s, [C.FrameCaptured(frame(k, 5.0 * k)) for k in (1, 2, 3)])
    assert _requested(acts) == []  # one slot, taken
    s, acts = drive(s, [C.ProposalReady(proposal(0, 1))])
    # The walk back meets W03 first: it is asked next (not W01), and W00's answer waits
    # to be analysed until every waypoint past it is planned.
    assert _requested(acts) == [3]
    assert not any(isinstance(a, C.Analyse) for a in acts)
    s, acts = drive(s, [C.ProposalReady(proposal(3, 1))])
    assert _requested(acts) == [2]
    assert [a.waypoint for a in acts if isinstance(a, C.Analyse)] == [3]


def test_plans_from_the_far_end_let_the_walk_back_start_before_the_near_answers() -> None:
    s, _ = drive(C.initial_state(_need_ordered(slots=4)), [C.Start()])
    s, _ = drive(s, [C.FrameCaptured(frame(k, 5.0 * k)) for k in range(4)])
    assert _order(s)[-1] == ("wait", 3)
    r3 = (roi(3, 0, 15.5, 1.0), roi(3, 1, 19.0, 2.0))
    s, _ = drive(
        s,
        [C.ProposalReady(proposal(3, 2)), C.Analysed(3, fit(3), r3)],
    )
    s, _ = drive(s, [C.Planned(plan_for(3, r3, [15.5, 19.0]))])
    # W02's stops lie at most stop_reach_m = 6 m past its frame (x <= 16): the 19 m stop
    # can go now, the 15.5 m one waits for W02's plan, whatever W00 and W01 still owe.
    assert _order(s)[4:] == [("stop", 19.0), ("wait", 2)]
    # A W02 sighting of the patch W03 images is merged into W03's nearer one, not planned.
    r2 = (roi(2, 0, 15.5, 1.0), roi(2, 1, 12.0, 3.0))
    s, acts = drive(s, [C.ProposalReady(proposal(2, 2)), C.Analysed(2, fit(2), r2)])
    assert s.merged_into == {"W02-R1": "W03-R1"}
    plan = next(a for a in acts if isinstance(a, C.PlanViewpoints))
    assert [r.id for r in plan.rois] == ["W02-R2"]
    s, _ = drive(s, [C.Planned(plan_for(2, plan.rois, [12.0]))])
    assert _order(s)[4:] == [("stop", 19.0), ("stop", 15.5), ("stop", 12.0), ("wait", 1)]
    for k in (1, 0):
        s = _plan_waypoint(s, k, [5.0 * k + 1.0])
    xs = [v for kind, v in _order(s)[4:-1]]
    assert xs == [19.0, 15.5, 12.0, 6.0, 1.0] and _order(s)[-1] == ("exit", 0.0)


def test_slots_are_held_for_the_far_frames_the_walk_back_needs_first() -> None:
    # 3 slots; W02 and W03 lie within stop_reach_m of the far end: their plans start the walk
    # back, so their answers must not queue behind W01's, which the walk back needs last.
    s, acts = drive(
        C.initial_state(_need_ordered(slots=3)), [C.Start(), C.FrameCaptured(frame(0, 0.0))]
    )
    assert _requested(acts) == [0]
    s, acts = drive(s, [C.FrameCaptured(frame(1, 5.0))])
    assert _requested(acts) == []  # a free slot, held for W02 and W03
    s, acts = drive(s, [C.FrameCaptured(frame(2, 10.0))])
    assert _requested(acts) == [2]
    s, acts = drive(s, [C.FrameCaptured(frame(3, 15.0))])
    assert _requested(acts) == [3]
    s, acts = drive(s, [C.ProposalReady(proposal(0, 1))])
    assert _requested(acts) == [1]  # every frame is in: nothing is held any more


def test_on_the_walk_back_an_assessment_never_takes_a_slot_a_proposal_waits_for() -> None:
    s, _ = drive(C.initial_state(_need_ordered(slots=1)), [C.Start()])
    s, _ = drive(s, [C.FrameCaptured(frame(k, 5.0 * k)) for k in range(4)])
    s, acts = drive(s, [C.ProposalReady(proposal(0, 1))])
    assert _requested(acts) == [3]
    s = _plan_waypoint(s, 3, [19.0])  # W03 answered and planned: its slot went to W02
    s, acts = drive(s, [C.StopVisited(capture(s.plans[3].stops[0]))])
    assert not any(isinstance(a, C.RequestAssessment) for a in acts)  # the slot is W02's
    s, acts = drive(s, [C.ProposalReady(proposal(2, 0))])
    # W01 still waits for its proposal: it gets the slot, W03-R1's assessment waits
    assert _requested(acts) == [1] and not any(isinstance(a, C.RequestAssessment) for a in acts)
    s, acts = drive(s, [C.ProposalReady(proposal(1, 0))])
    assert [a.roi_id for a in acts if isinstance(a, C.RequestAssessment)] == ["W03-R1"]
