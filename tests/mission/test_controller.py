"""The behaviour controller's pure transitions, every fault path included (no hardware)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from culvert_vision.mission import controller as C  # noqa: N812 - short, read like a namespace
from culvert_vision.mission.records import (
    AssessmentRecord,
    CaptureRecord,
    Extent,
    FitRecord,
    FrameRecord,
    Hypothesis,
    PlanRecord,
    ProposalRecord,
    RoiRecord,
    StopRecord,
    ViewpointRecord,
)
from culvert_vision.runfolder import decode, encode

EYE = tuple(tuple(float(i == j) for j in range(4)) for i in range(4))


def frame(k: int, x: float) -> FrameRecord:
    return FrameRecord(k, x, f"frames/W{k:02d}.png", "ab" * 32, None, None, None, 0.0, 64, 36, EYE)


def proposal(k: int, n: int, role: str = "primary", fail: str | None = None) -> ProposalRecord:
    hyps = tuple(
        Hypothesis((0.1 * i, 0.1, 0.1 * i + 0.05, 0.2), f"h{i}", 1.0 / max(n, 1)) for i in range(n)
    )
    return ProposalRecord(
        k,
        role,
        "scripted",
        "m",
        "p1",
        "xyxy01",
        () if fail else hyps,
        fail,
        "boom" if fail else None,
        "raw",
        45.0,
    )


def roi(k: int, i: int, x0: float, a0: float, *, placed: bool = True) -> RoiRecord:
    h = Hypothesis((0.1, 0.1, 0.2, 0.2), f"h{i}", 0.5)
    if not placed:
        return RoiRecord(C.roi_id(k, i), k, i, h, (), None, None, None, None, None, ("not placed",))
    ext = Extent(x0, x0 + 0.4, a0, a0 + 0.5)
    return RoiRecord(
        C.roi_id(k, i), k, i, h, ((x0, 0.0, 0.6),), (x0 + 0.2, 0.0, 0.6), ext, (0.4, 0.3), 3.0, 2.0
    )


def fit(k: int) -> FitRecord:
    return FitRecord(k, 0.6, 0.0, 0.0, "fit", 0.001, 200.0, 500)


def plan_for(
    k: int, rois: tuple[RoiRecord, ...], xs: list[float], infeasible: tuple[str, ...] = ()
) -> PlanRecord:
    vps, stops = [], []
    for r, x in zip(rois, xs, strict=True):
        ok = r.id not in infeasible
        vps.append(
            ViewpointRecord(
                r.id,
                ok,
                None if ok else "out of reach: pan limit",
                0.1,
                0.0,
                x,
                1.0,
                {"range": 0.1},
            )
        )
        if ok:
            stops.append(StopRecord(f"W{k:02d}-S{len(stops) + 1}", k, x, 0.1, 0.0, (r.id,)))
    return PlanRecord(k, tuple(vps), tuple(stops))


def first_waypoint(
    rois: tuple[RoiRecord, ...], xs: list[float], infeasible: tuple[str, ...] = ()
) -> list[C.Event]:
    """Start, capture waypoint 0 at x = 0, propose one ROI per entry of ``rois``, analyse and
    plan a stop at each of ``xs`` (``infeasible`` ids get none)."""
    return [
        C.Start(),
        C.FrameCaptured(frame(0, 0.0)),
        C.ProposalReady(proposal(0, len(rois))),
        C.Analysed(0, fit(0), rois),
        C.Planned(plan_for(0, rois, xs, infeasible)),
    ]


def capture(stop: StopRecord) -> CaptureRecord:
    return CaptureRecord(
        stop.id,
        stop.roi_ids,
        f"closeups/{stop.id}.png",
        "cd" * 32,
        None,
        stop.pan_rad,
        stop.tilt_rad,
        stop.x_m,
        0.0,
        32,
        24,
        stop.pan_rad,
        stop.tilt_rad,
        EYE,
    )


def assessment(rid: str, role: str = "primary", fail: bool = False) -> AssessmentRecord:
    return AssessmentRecord(
        rid,
        role,
        "scripted",
        "m",
        "a1",
        None if fail else "Confirmed",
        "" if fail else "rust",
        "server" if fail else None,
        "500" if fail else None,
        None,
        40.0,
    )


def kinds(actions: list[C.Action]) -> list[str]:
    return [type(a).__name__ for a in actions]


def drive(state: C.MissionState, events: list[C.Event]) -> tuple[C.MissionState, list[C.Action]]:
    out: list[C.Action] = []
    for e in events:
        state, acts = C.step(state, e)
        out += acts
    return state, out


def test_waypoints_every_spacing_up_to_the_length() -> None:
    assert C.MissionConfig(length_m=66.0).waypoints_m == tuple(float(5 * k) for k in range(14))
    assert C.MissionConfig(length_m=10.0).waypoints_m == (0.0, 5.0)
    assert C.MissionConfig(length_m=3.0).waypoints_m == (0.0,)
    with pytest.raises(ValueError, match="lookahead_m"):
        C.MissionConfig(length_m=10.0, lookahead_m=5.0)


def test_one_waypoint_runs_see_decide_move_reimage_report() -> None:
    cfg = C.MissionConfig(length_m=4.0, pipeline=False)
    s, acts = C.step(C.initial_state(cfg), C.Start())
    assert kinds(acts) == ["CaptureFrame"] and acts[0].x_m == 0.0
    s, acts = C.step(s, C.FrameCaptured(frame(0, 0.0)))
    assert kinds(acts) == ["RequestProposal"] and acts[0].role == "primary"
    s, acts = C.step(s, C.ProposalReady(proposal(0, 2)))
    assert kinds(acts) == ["Analyse"] and acts[0].fallback.source == "nominal"
    rois = (roi(0, 0, 3.0, 1.0), roi(0, 1, 1.5, 4.0))
    s, acts = C.step(s, C.Analysed(0, fit(0), rois))
    assert kinds(acts) == ["PlanViewpoints"] and {r.id for r in acts[0].rois} == {
        "W00-R1",
        "W00-R2",
    }
    plan = plan_for(0, rois, [2.5, 1.0])
    s, acts = C.step(s, C.Planned(plan))
    # Visits in ascending x, one at a time.
    assert kinds(acts) == ["VisitStop"] and acts[0].stop.x_m == 1.0
    s, acts = C.step(s, C.StopVisited(capture(acts[0].stop)))
    assert kinds(acts) == ["VisitStop"] and acts[0].stop.x_m == 2.5
    s, acts = C.step(s, C.StopVisited(capture(acts[0].stop)))
    # Without pipelining, assessments start once the robot's work is done, one at a time.
    assert kinds(acts) == ["RequestAssessment"]
    first = acts[0].roi_id
    s, acts = C.step(s, C.AssessmentReady(assessment(first)))
    assert kinds(acts) == ["RequestAssessment"] and acts[0].roi_id != first
    s, acts = C.step(s, C.AssessmentReady(assessment(acts[0].roi_id)))
    assert kinds(acts) == ["WriteFindings"] and acts[0].status == "completed"
    s, acts = C.step(s, C.FindingsWritten("completed", "findings.json"))
    assert s.phase == "done" and acts == []


def test_vlm_failure_falls_back_to_the_offline_proposer_and_is_recorded() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    s, _ = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    s, acts = C.step(s, C.ProposalReady(proposal(0, 0, fail="timeout")))
    assert kinds(acts) == ["RequestProposal"] and acts[0].role == "fallback"
    assert any("failed (timeout)" in w for w in s.warnings)
    s, acts = C.step(s, C.ProposalReady(proposal(0, 1, role="fallback")))
    assert kinds(acts) == ["Analyse"] and s.proposals[0].role == "fallback"


def test_fallback_failure_leaves_the_waypoint_without_rois_and_goes_on() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    s, _ = drive(
        C.initial_state(cfg),
        [
            C.Start(),
            C.FrameCaptured(frame(0, 0.0)),
            C.ProposalReady(proposal(0, 0, fail="timeout")),
        ],
    )
    s, acts = C.step(s, C.ProposalReady(proposal(0, 0, role="fallback", fail="other")))
    assert kinds(acts) == ["Analyse"] and s.proposals[0].rois == ()
    s, acts = C.step(s, C.Analysed(0, fit(0), ()))
    assert kinds(acts) == ["WriteFindings"]


def test_repeated_vlm_failures_switch_to_offline_first() -> None:
    cfg = C.MissionConfig(length_m=20.0, pipeline=False, vlm_max_consecutive_failures=2)
    s = C.initial_state(cfg)
    s, _ = C.step(s, C.Start())
    for k in range(2):
        s, _ = drive(
            s,
            [
                C.FrameCaptured(frame(k, 5.0 * k)),
                C.ProposalReady(proposal(k, 0, fail="connection")),
            ],
        )
        s, _ = drive(
            s, [C.ProposalReady(proposal(k, 0, role="fallback")), C.Analysed(k, fit(k), ())]
        )
    assert s.vlm_disabled
    s, acts = C.step(s, C.FrameCaptured(frame(2, 10.0)))
    assert [a.role for a in acts if isinstance(a, C.RequestProposal)] == ["fallback"]


def test_infeasible_viewpoint_is_skipped_with_its_reason() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    rois = (roi(0, 0, 3.0, 1.0), roi(0, 1, 1.5, 4.0))
    s, acts = drive(C.initial_state(cfg), first_waypoint(rois, [2.5, 1.0], ("W00-R2",)))
    visits = [a for a in acts if isinstance(a, C.VisitStop)]
    assert [v.stop.roi_ids for v in visits] == [("W00-R1",)]
    assert s.viewpoint("W00-R2").reason == "out of reach: pan limit"
    s, acts = C.step(s, C.StopVisited(capture(visits[0].stop)))
    assert [a.roi_id for a in acts if isinstance(a, C.RequestAssessment)] == ["W00-R1"]
    s, acts = C.step(s, C.AssessmentReady(assessment("W00-R1")))
    assert kinds(acts) == ["WriteFindings"]  # the infeasible ROI is not assessed, nor waited for


def test_hardware_fault_stops_safely_and_marks_interrupted_then_resumes() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    rois = (roi(0, 0, 3.0, 1.0),)
    s, acts = drive(C.initial_state(cfg), first_waypoint(rois, [2.5]))
    visit = next(a for a in acts if isinstance(a, C.VisitStop))
    s, acts = C.step(s, C.HardwareFaulted("camera2", "timeout", visit.key))
    assert kinds(acts) == ["SafeState", "WriteFindings"] and acts[1].status == "interrupted"
    assert s.phase == "interrupted"
    s, acts = C.step(s, C.StopVisited(capture(visit.stop)))  # a late answer changes nothing
    assert acts == [] and not s.captures
    s, _ = C.step(s, C.FindingsWritten("interrupted", "findings.json"))
    assert s.phase == "interrupted"
    s, acts = C.step(s, C.Resumed())
    assert s.phase == "running" and kinds(acts) == ["VisitStop"] and acts[0].stop == visit.stop


def test_a_roi_seen_again_is_merged_not_visited_twice() -> None:
    cfg = C.MissionConfig(length_m=9.0, pipeline=False)
    r0 = (roi(0, 0, 6.0, 1.0),)
    s, _ = drive(C.initial_state(cfg), first_waypoint(r0, [5.5]))
    s, _ = drive(
        s,
        [
            C.StopVisited(capture(s.plans[0].stops[0])),
            C.FrameCaptured(frame(1, 5.0)),
            C.ProposalReady(proposal(1, 2)),
        ],
    )
    again = roi(1, 0, 6.05, 1.05)  # the same patch, seen from 5 m
    other = roi(1, 1, 7.5, 3.0)
    s, acts = C.step(s, C.Analysed(1, fit(1), (again, other)))
    assert s.merged_into == {"W01-R1": "W00-R1"}
    assert [r.id for r in acts[0].rois] == ["W01-R2"]


def test_an_unreachable_earlier_sighting_is_taken_over_by_the_nearer_one() -> None:
    cfg = C.MissionConfig(length_m=9.0, pipeline=False)
    r0 = (roi(0, 0, 6.0, 1.0),)
    s, _ = drive(C.initial_state(cfg), first_waypoint(r0, [5.5], ("W00-R1",)))
    s, _ = drive(s, [C.FrameCaptured(frame(1, 5.0)), C.ProposalReady(proposal(1, 1))])
    s, acts = C.step(s, C.Analysed(1, fit(1), (roi(1, 0, 6.05, 1.05),)))
    assert s.merged_into == {"W00-R1": "W01-R1"}
    assert [r.id for r in acts[0].rois] == ["W01-R1"]


def test_assessment_failure_uses_the_fallback_then_records_no_label() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    rois = (roi(0, 0, 3.0, 1.0),)
    s, acts = drive(C.initial_state(cfg), first_waypoint(rois, [2.5]))
    s, acts = C.step(s, C.StopVisited(capture(s.plans[0].stops[0])))
    s, acts = C.step(s, C.AssessmentReady(assessment("W00-R1", fail=True)))
    assert kinds(acts) == ["RequestAssessment"] and acts[0].role == "fallback"
    s, acts = C.step(s, C.AssessmentReady(assessment("W00-R1", role="fallback", fail=True)))
    assert kinds(acts) == ["WriteFindings"] and s.assessments["W00-R1"].label is None


def test_culvert_fit_fallback_is_the_last_good_fit_then_nominal() -> None:
    cfg = C.MissionConfig(length_m=20.0, pipeline=False, nominal_radius_m=0.75)
    s, acts = drive(
        C.initial_state(cfg),
        [C.Start(), C.FrameCaptured(frame(0, 0.0)), C.ProposalReady(proposal(0, 0))],
    )
    assert acts[-1].fallback.source == "nominal" and acts[-1].fallback.radius_m == 0.75
    s, acts = drive(
        s,
        [
            C.Analysed(0, FitRecord(0, 0.61, 0.0, 0.1, "fit"), ()),
            C.FrameCaptured(frame(1, 5.0)),
            C.ProposalReady(proposal(1, 0)),
        ],
    )
    fb = acts[-1].fallback
    assert (fb.source, fb.radius_m, fb.center_z_m) == ("previous", 0.61, 0.1)


def test_pipelined_agenda_captures_the_next_frame_on_the_way() -> None:
    cfg = C.MissionConfig(length_m=12.0, pipeline=True, lookahead_m=1.0, next_frame="on-the-way")
    rois = (roi(0, 0, 2.0, 1.0), roi(0, 1, 4.5, 2.0), roi(0, 2, 6.0, 3.0))
    s, _ = drive(C.initial_state(cfg), first_waypoint(rois, [1.5, 4.2, 5.5]))
    agenda = C.robot_agenda(s)
    order = [(k, v if k == "frame" else v.x_m if k == "stop" else ("wait", v)) for k, v in agenda]
    assert order == [
        ("frame", 0),
        ("stop", 1.5),
        ("frame", 1),
        ("stop", 4.2),
        ("stop", 5.5),
        ("wait", ("wait", 1)),
    ]
    assert cfg.capture_x(1) == 4.0
    # The robot x never decreases within the known agenda.
    xs = [0.0, 1.5, 4.0, 4.2, 5.5]
    assert xs == sorted(xs)


def test_pipelined_requests_overlap_and_respect_the_in_flight_bound() -> None:
    cfg = C.MissionConfig(
        length_m=12.0, pipeline=True, vlm_max_in_flight=1, next_frame="on-the-way"
    )
    rois = (roi(0, 0, 5.5, 1.0),)
    s, acts = drive(C.initial_state(cfg), first_waypoint(rois, [5.2]))
    assert kinds(acts)[-1] == "CaptureFrame"  # the next frame comes before the stop past 5 m
    s, acts = C.step(s, C.FrameCaptured(frame(1, 5.0)))
    assert kinds(acts) == ["VisitStop", "RequestProposal"]  # robot and VLM work at once
    s, acts = C.step(s, C.StopVisited(capture(acts[0].stop)))
    assert acts == []  # the assessment waits: one VLM call in flight at most


def test_resume_by_folding_the_journaled_events_gives_the_same_state() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    rois = (roi(0, 0, 3.0, 1.0),)
    events = first_waypoint(rois, [2.5])
    s, _ = drive(C.initial_state(cfg), events)
    decoded = [decode(type(e), encode(e)) for e in events]
    assert decoded == events
    assert C.replay_events(cfg, decoded) == s


def test_unplaced_rois_are_findings_without_a_plan() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    s, acts = drive(
        C.initial_state(cfg),
        [
            C.Start(),
            C.FrameCaptured(frame(0, 0.0)),
            C.ProposalReady(proposal(0, 1)),
            C.Analysed(0, fit(0), (roi(0, 0, 0, 0, placed=False),)),
        ],
    )
    assert kinds(acts)[-1] == "WriteFindings" and [r.id for r in s.primary_rois()] == ["W00-R1"]
    assert s.plans[0].stops == ()


def test_merging_sees_a_patch_across_the_crown_again_from_its_mirror_piece() -> None:
    # Seen first across 12 o'clock, then again just clockwise of it: the same ROI.
    a = Extent(0.0, 1.0, 2 * math.pi - 0.2, 2 * math.pi + 0.2)
    b = Extent(0.0, 1.0, 0.0, 0.2)
    assert C.same_patch(b, a, 0.2) == pytest.approx(0.5)
    # ... and one turn later is the same description of the wall.
    b_turned = Extent(0.0, 1.0, 2 * math.pi, 2 * math.pi + 0.2)
    assert C.same_patch(b_turned, a, 0.2) == pytest.approx(0.5)
    assert C.same_patch(Extent(0.0, 1.0, 2.0, 2.4), a, 0.2) == 0.0


def test_peek_captures_the_next_frame_at_its_waypoint_before_the_stops() -> None:
    cfg = C.MissionConfig(length_m=12.0, pipeline=True, next_frame="peek")
    s, acts = drive(C.initial_state(cfg), [C.Start(), C.FrameCaptured(frame(0, 0.0))])
    # The robot walks on to the next waypoint while the first proposal is still out.
    assert kinds(acts) == ["CaptureFrame", "CaptureFrame", "RequestProposal"] and acts[1].x_m == 5.0
    rois = (roi(0, 0, 2.0, 1.0), roi(0, 1, 5.5, 2.0))
    s, acts = drive(
        s,
        [
            C.FrameCaptured(frame(1, 5.0)),
            C.ProposalReady(proposal(0, 2)),
            C.Analysed(0, fit(0), rois),
            C.Planned(plan_for(0, rois, [1.5, 5.2])),
        ],
    )
    order = [(k, v if k == "frame" else getattr(v, "x_m", v)) for k, v in C.robot_agenda(s)]
    assert order == [
        ("frame", 0),
        ("frame", 1),
        ("stop", 1.5),
        ("stop", 5.2),
        ("frame", 2),
        ("wait", 1),
    ]
    assert kinds(acts)[-1] == "VisitStop" and acts[-1].stop.x_m == 1.5


def test_sweep_takes_a_block_of_frames_then_one_ascending_pass() -> None:
    cfg = C.MissionConfig(length_m=20.0, pipeline=True, next_frame="sweep", sweep_waypoints=2)
    s, _ = drive(
        C.initial_state(cfg),
        [C.Start(), C.FrameCaptured(frame(0, 0.0)), C.FrameCaptured(frame(1, 5.0))],
    )
    r0 = (roi(0, 0, 2.0, 1.0), roi(0, 1, 6.0, 2.0))
    r1 = (roi(1, 0, 5.8, 3.0),)
    s, _ = drive(
        s,
        [
            C.ProposalReady(proposal(0, 2)),
            C.Analysed(0, fit(0), r0),
            C.Planned(plan_for(0, r0, [1.5, 5.6])),
        ],
    )
    order = [(k, v if k == "frame" else getattr(v, "x_m", v)) for k, v in C.robot_agenda(s)]
    # W00's stop below the next frame goes at once; the one past it waits for W01's plan.
    assert order == [("frame", 0), ("frame", 1), ("stop", 1.5), ("wait", 1)]
    s, _ = drive(
        s,
        [
            C.ProposalReady(proposal(1, 1)),
            C.Analysed(1, fit(1), r1),
            C.Planned(plan_for(1, r1, [5.3])),
        ],
    )
    order = [(k, v if k == "frame" else getattr(v, "x_m", v)) for k, v in C.robot_agenda(s)]
    assert order[:6] == [
        ("frame", 0),
        ("frame", 1),
        ("stop", 1.5),
        ("stop", 5.3),
        ("stop", 5.6),
        ("frame", 2),
    ]


def test_auto_peeks_only_when_answers_are_slow() -> None:
    def agenda_after_w0(latency: float) -> list[tuple[str, object]]:
        cfg = C.MissionConfig(
            length_m=12.0, pipeline=True, next_frame="auto", peek_min_latency_s=30.0
        )
        rois = (roi(0, 0, 2.0, 1.0),)
        slow = dataclasses.replace(proposal(0, 1), latency_s=latency)
        s, _ = drive(
            C.initial_state(cfg),
            [
                C.Start(),
                C.FrameCaptured(frame(0, 0.0)),
                C.ProposalReady(slow),
                C.Analysed(0, fit(0), rois),
                C.Planned(plan_for(0, rois, [1.5])),
            ],
        )
        return [(k, v if k == "frame" else getattr(v, "x_m", v)) for k, v in C.robot_agenda(s)][:6]

    # W01 decides from W00's answer: slow -> walk ahead for frame 2 first; fast -> on the way.
    assert agenda_after_w0(50.0)[:5] == [
        ("frame", 0),
        ("frame", 1),
        ("stop", 1.5),
        ("frame", 2),
        ("wait", 1),
    ]
    assert agenda_after_w0(1.0)[:5] == [("frame", 0), ("frame", 1), ("stop", 1.5), ("wait", 1)]


def test_a_plan_lost_to_a_fault_is_made_again_on_resume() -> None:
    cfg = C.MissionConfig(length_m=4.0)
    rois = (roi(0, 0, 3.0, 1.0),)
    s, acts = drive(
        C.initial_state(cfg),
        [
            C.Start(),
            C.FrameCaptured(frame(0, 0.0)),
            C.ProposalReady(proposal(0, 1)),
            C.Analysed(0, fit(0), rois),
        ],
    )
    assert kinds(acts)[-1] == "PlanViewpoints"
    s, _ = drive(
        s,
        [
            C.HardwareFaulted("lights", "relay", "plan:W00"),
            C.FindingsWritten("interrupted", "findings.json"),
        ],
    )
    s, acts = C.step(s, C.Resumed())
    plans = [a for a in acts if isinstance(a, C.PlanViewpoints)]
    assert len(plans) == 1 and [r.id for r in plans[0].rois] == ["W00-R1"]


def test_answers_in_flight_at_a_fault_are_folded_in() -> None:
    cfg = C.MissionConfig(length_m=9.0)
    s, _ = drive(
        C.initial_state(cfg),
        [C.Start(), C.FrameCaptured(frame(0, 0.0)), C.HardwareFaulted("base", "e-stop", "x")],
    )
    s, acts = C.step(s, C.ProposalReady(proposal(0, 1)))
    assert acts == [] and 0 in s.proposals and s.phase == "interrupted"
