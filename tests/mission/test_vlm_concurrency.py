"""Issue 26 on the scripted robot: a mission killed with four VLM calls in flight resumes to
the same findings; rate-limited answers (HTTP 429) back off without losing the primary's
answers; a client-side rate limit keeps the calls within the backend's."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from simple_planner import simple_plan
from test_runner import CIRCLE, PATCHES

from culvert_vision.config.rig import load_rig
from culvert_vision.core.ports import AssessmentResult, ProposalResult, VlmFailure
from culvert_vision.mission import testing as T  # noqa: N812
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.runner import MissionRunner, RunnerOptions
from culvert_vision.runfolder import read_journal


@pytest.fixture(scope="module")
def rig():  # type: ignore[no-untyped-def]
    return load_rig()


class RefusedFirst:
    """Wraps a proposer or assessor: the first call for each request answers HTTP 429."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.name, self.seen = inner, inner.name, set[object]()

    def propose(self, frame: Any) -> ProposalResult:
        key = round(frame.x_m, 3)
        if key not in self.seen:
            self.seen.add(key)
            return ProposalResult(self.name, None, None, None, failure=_429(), latency_s=2.0)
        res: ProposalResult = self.inner.propose(frame)
        return res

    def assess(self, hypothesis: Any, closeups: Any, frame: Any = None) -> AssessmentResult:
        key = hypothesis.extra.get("roi_id")
        if key not in self.seen:
            self.seen.add(key)
            return AssessmentResult(self.name, None, None, None, "", failure=_429(), latency_s=2.0)
        res: AssessmentResult = self.inner.assess(hypothesis, closeups, frame)
        return res


def _429() -> VlmFailure:
    return VlmFailure("rate_limit", "HTTP 429 Too Many Requests")


def make(
    run_dir: Path,
    rig: Any,
    *,
    latency: float = 120.0,
    refuse: tuple[str, ...] = (),
    options: RunnerOptions | None = None,
    exit_: str = "entrance",
    need_ordered: bool = True,
) -> MissionRunner:
    proposer: Any = T.PatchProposer(PATCHES, CIRCLE, latency_s=latency)
    assessor: Any = T.ScriptedAssessor(latency_s=latency)
    return MissionRunner(
        run_dir=run_dir,
        robot=T.scripted_robot(rig, CIRCLE, camera1_size=(320, 180)),
        rig=rig,
        config=MissionConfig(
            length_m=25.0, exit=exit_, vlm_max_in_flight=4, need_ordered=need_ordered
        ),
        proposer=RefusedFirst(proposer) if "proposer" in refuse else proposer,
        assessor=RefusedFirst(assessor) if "assessor" in refuse else assessor,
        fallback_proposer=T.PatchProposer(PATCHES[:1], CIRCLE, latency_s=0.5, name="offline"),
        fallback_assessor=T.ScriptedAssessor(
            label="Partially Confirmed", latency_s=0.5, name="offline"
        ),
        plan_fn=simple_plan,
        options=options,
    )


def findings(run_dir: Path) -> tuple[list[Any], dict[str, Any]]:
    doc = json.loads((run_dir / "findings.json").read_text())
    rows = [
        (f["id"], f["label"], f["merged_from"], [c["sha256"] for c in f["closeups"]])
        for f in doc["findings"]
    ]
    return rows, doc["summary"]


def finished(r: MissionRunner) -> tuple[list[Any], dict[str, Any]]:
    r.setup()
    r.run()
    return findings(r.run_dir)


@pytest.mark.parametrize("need_ordered", [True, False])
def test_a_mission_killed_with_four_calls_in_flight_resumes_to_the_same_findings(
    tmp_path: Path, rig: Any, need_ordered: bool
) -> None:
    # need-ordered: the far frames' calls first and plans from the far end; else in order
    want, ref = finished(make(tmp_path / "ref", rig, need_ordered=need_ordered))
    assert want and ref["status"] == "completed" and ref["exit"] == "entrance"
    r = make(tmp_path / "run", rig, need_ordered=need_ordered)
    r.setup()
    while len(r._pending) < 4:
        assert r.tick(), "the mission ended before four calls were in flight"
    assert len(r._pending) == 4  # the controller's bound, reached by the survey out
    r.shutdown()  # the process dies here: four requests journaled, no answer
    j = read_journal(r.run_dir / "journal.jsonl")
    answered = {e["event"]["proposal"]["waypoint"] for e in j.of_type("proposal")}
    assert len(j.of_type("vlm_request")) - len(answered) == 4
    resumed = make(r.run_dir, rig, need_ordered=need_ordered)
    resumed.setup_resume(read_journal(r.run_dir / "journal.jsonl"))
    resumed.run()
    got, summary = findings(r.run_dir)
    assert got == want and summary["status"] == "completed"
    # Portal to portal: out at the entrance, the floor from the same walk and stops.
    assert summary["floor_walk_m"] == pytest.approx(ref["floor_walk_m"], abs=0.05)
    assert summary["field_time_s"] >= summary["floor_s"] > 0


def test_rate_limited_answers_back_off_and_keep_the_primary(tmp_path: Path, rig: Any) -> None:
    want, ref = finished(make(tmp_path / "ref", rig, latency=45.0, exit_="far"))
    got, s = finished(
        make(tmp_path / "429", rig, latency=45.0, exit_="far", refuse=("proposer", "assessor"))
    )
    assert got == want  # every answer the primary's: a 429 is no failure to fall back on
    j = read_journal(tmp_path / "429" / "journal.jsonl")
    backoffs = j.of_type("vlm_backoff")
    assert len(backoffs) == len(j.of_type("proposal")) + len(j.of_type("assessment"))
    assert not any("offline" in w for w in s["warnings"])
    # Refused assessments never stall the robot: its field time is the same as without them.
    _, s_a = finished(make(tmp_path / "a429", rig, latency=45.0, exit_="far", refuse=("assessor",)))
    assert s_a["field_time_s"] == pytest.approx(ref["field_time_s"])


def test_a_client_rate_limit_keeps_calls_within_the_backends(tmp_path: Path, rig: Any) -> None:
    want, _ = finished(make(tmp_path / "ref", rig, latency=20.0))
    opts = RunnerOptions(vlm_rate_limit_per_min=2)
    got, _ = finished(make(tmp_path / "rl", rig, latency=20.0, options=opts))
    assert got == want
    starts = sorted(
        e["t_sim_s"] + e["start_delay_s"]
        for e in read_journal(tmp_path / "rl" / "journal.jsonl").of_type("vlm_request")
    )
    assert len(starts) > 4
    assert all(b - a >= 60.0 - 1e-6 for a, b in zip(starts, starts[2:], strict=False))
