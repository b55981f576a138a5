"""The runner against the scripted robot: the loop, pipelining, faults, resume, journal, replay."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from simple_planner import simple_plan

from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.culvert import CulvertCircle
from culvert_vision.mission import testing as T  # noqa: N812
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.records import Extent
from culvert_vision.mission.replay import ReplayAssessor, ReplayProposer
from culvert_vision.mission.runner import MissionRunner
from culvert_vision.runfolder import read_journal, sha256_file

CIRCLE = CulvertCircle(0.6, 0.0, 0.0)
# Wall patches along a 15 m culvert (x range, arc from the crown): right wall, left wall,
# invert, one near the crown that is seen from two waypoints.
PATCHES = [
    Extent(2.6, 3.0, 1.3, 1.7),
    Extent(4.0, 4.3, 4.4, 4.9),
    Extent(7.2, 7.6, 1.2, 1.6),
    Extent(11.5, 11.9, 2.9, 3.3),
    Extent(12.8, 13.2, 4.5, 4.9),
]


@pytest.fixture(scope="module")
def rig():  # type: ignore[no-untyped-def]
    return load_rig()


def make_runner(
    run_dir: Path,
    rig,
    *,
    proposer=None,
    assessor=None,
    faults=None,
    pipeline=True,
    robot=None,
    latency=45.0,
    length=15.0,
    lookahead=0.0,
):  # type: ignore[no-untyped-def]
    robot = robot or T.scripted_robot(rig, CIRCLE, faults=faults, camera1_size=(320, 180))
    return MissionRunner(
        run_dir=run_dir,
        robot=robot,
        rig=rig,
        config=MissionConfig(length_m=length, pipeline=pipeline, lookahead_m=lookahead),
        proposer=proposer or T.PatchProposer(PATCHES, CIRCLE, latency_s=latency),
        assessor=assessor or T.ScriptedAssessor(latency_s=latency),
        fallback_proposer=T.PatchProposer(
            PATCHES[:1], CIRCLE, latency_s=0.5, name="offline-double"
        ),
        fallback_assessor=T.ScriptedAssessor(
            label="Partially Confirmed", latency_s=0.5, name="offline-double"
        ),
        plan_fn=simple_plan,
    )


def run(runner: MissionRunner) -> dict:  # type: ignore[type-arg]
    runner.setup()
    runner.run()
    return json.loads((runner.run_dir / "findings.json").read_text())


def comparable(doc: dict) -> list[dict]:  # type: ignore[type-arg]
    return doc["findings"]


def test_mission_visits_every_reachable_roi_in_ascending_x(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    runner = make_runner(tmp_path / "run", rig)
    doc = run(runner)
    assert doc["schema"] == "culvert-vision/findings/1" and doc["summary"]["status"] == "completed"
    robot = runner.robot
    found = {f["id"]: f for f in doc["findings"]}
    reachable = [f for f in found.values() if f["viewpoint"] and f["viewpoint"]["feasible"]]
    assert len(reachable) >= 4
    for f in reachable:
        assert len(f["closeups"]) == 1 and f["label"] == "Confirmed"
        c = f["closeups"][0]
        assert sha256_file(runner.run_dir / c["path"]) == c["sha256"]
    # Close-ups within each waypoint in ascending x; lights never left on.
    caps = [
        json.loads(line) for line in (runner.run_dir / "journal.jsonl").read_text().splitlines()
    ]
    caps = [e["event"]["capture"] for e in caps if e["type"] == "capture"]
    by_wp: dict[str, list[float]] = {}
    for c in caps:
        by_wp.setdefault(c["stop_id"][:3], []).append(c["x_m"])
    assert all(xs == sorted(xs) for xs in by_wp.values())
    assert (
        robot.lights.log[-1][1] is False and not robot.lights.inspection and not robot.lights.flood
    )
    assert len(robot.camera2.captures) == len(caps) == len({c["stop_id"] for c in caps})
    # A patch seen from two waypoints is one finding, visited once.
    assert doc["summary"]["merged"] >= 1
    merged = [f for f in doc["findings"] if f["merged_from"]]
    assert merged and all(len(f["closeups"]) <= 1 for f in merged)


def test_journal_has_every_event_and_the_files_it_names(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    runner = make_runner(tmp_path / "run", rig)
    run(runner)
    j = read_journal(runner.run_dir / "journal.jsonl")
    types = [e["type"] for e in j.entries]
    for t in (
        "mission_start",
        "observation",
        "vlm_request",
        "proposal",
        "fusion",
        "plan",
        "capture",
        "assessment",
        "findings",
        "mission_end",
    ):
        assert t in types, t
    assert [e["seq"] for e in j.entries] == list(range(1, len(j.entries) + 1))
    start = j.entries[0]
    assert start["config"]["waypoint_spacing_m"] == 5.0
    assert start["vlm"]["proposer"]["name"] == "scripted"
    for e in j.of_type("observation"):
        fr = e["event"]["frame"]
        assert sha256_file(runner.run_dir / fr["path"]) == fr["sha256"]
    prop = j.of_type("proposal")[0]["event"]["proposal"]
    assert prop["raw"] and prop["prompt"] == "scripted-v1"
    assert not list(runner.run_dir.rglob(".*.tmp-*"))  # no temporary files left behind


def test_pipelining_hides_vlm_latency(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    times = {}
    for pipeline in (False, True):
        r = make_runner(
            tmp_path / f"run-{pipeline}", rig, pipeline=pipeline, lookahead=2.0 if pipeline else 0.0
        )
        doc = run(r)
        times[pipeline] = doc["summary"]["sim_time_s"]
        assert doc["summary"]["status"] == "completed"
    # The paper's loop pays each of the ~3 proposals and ~5 assessments (45 s) in full.
    assert times[False] > times[True] + 4 * 45.0


def test_vlm_failing_every_call_still_completes_on_the_fallback(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    failing = T.FailingProposer()
    runner = make_runner(tmp_path / "run", rig, proposer=failing)
    doc = run(runner)
    assert doc["summary"]["status"] == "completed"
    assert failing.calls == 3  # after 3 failures in a row the VLM is no longer asked
    assert any("offline proposer" in w for w in doc["summary"]["warnings"])
    assert doc["findings"] and all(
        f["provenance"]["proposal"]["backend"] == "offline-double" for f in doc["findings"]
    )
    assert all(any("offline fallback" in w for w in f["warnings"]) for f in doc["findings"])


def test_assessor_failure_falls_back(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    runner = make_runner(tmp_path / "run", rig, assessor=T.ScriptedAssessor(fail_ids=["W00-R1"]))
    doc = run(runner)
    f = next(f for f in doc["findings"] if f["id"] == "W00-R1")
    assert (
        f["label"] == "Partially Confirmed"
        and f["provenance"]["assessment"]["backend"] == "offline-double"
    )


@pytest.mark.parametrize(
    "op,n", [("camera2.capture", 2), ("base.move_to", 4), ("camera1.capture", 2)]
)
def test_hardware_fault_interrupts_safely_and_resume_finishes_identically(
    tmp_path: Path, rig, op: str, n: int
) -> None:  # type: ignore[no-untyped-def]
    ref = run(make_runner(tmp_path / "ref", rig))
    runner = make_runner(tmp_path / "run", rig, faults=T.FaultPlan({op: n}))
    doc = run(runner)
    assert doc["summary"]["status"] == "interrupted"
    assert not runner.robot.lights.flood and not runner.robot.lights.inspection
    j = read_journal(runner.run_dir / "journal.jsonl")
    assert j.of_type("fault") and j.of_type("safe_state")
    # A fresh process (fresh robot at x = 0) continues from the journal.
    r2 = make_runner(tmp_path / "run", rig)
    r2.setup_resume(read_journal(runner.run_dir / "journal.jsonl"))
    r2.run()
    done = json.loads((runner.run_dir / "findings.json").read_text())
    assert done["summary"]["status"] == "completed"
    assert comparable(done) == comparable(ref)
    assert (runner.run_dir / "findings.interrupted-1.json").exists()
    caps = [
        e["event"]["capture"]["stop_id"]
        for e in read_journal(runner.run_dir / "journal.jsonl").of_type("capture")
    ]
    assert len(caps) == len(set(caps))


def test_torn_journal_line_is_dropped_with_a_warning_on_resume(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    ref = run(make_runner(tmp_path / "ref", rig))
    runner = make_runner(tmp_path / "run", rig, faults=T.FaultPlan({"camera2.capture": 3}))
    run(runner)
    path = runner.run_dir / "journal.jsonl"
    with open(path, "ab") as fh:
        fh.write(b'{"seq": 999, "type": "capture", "event": {"cap')  # a kill mid-write
    j = read_journal(path)
    assert len(j.warnings) == 1 and "partial" in j.warnings[0]
    r2 = make_runner(tmp_path / "run", rig)
    r2.setup_resume(j)
    r2.run()
    j2 = read_journal(path)
    assert j2.of_type("resume")[0]["warnings"] == j.warnings
    assert comparable(json.loads((runner.run_dir / "findings.json").read_text())) == comparable(ref)


def test_replay_reproduces_the_decisions_from_recorded_answers(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    src = make_runner(tmp_path / "src", rig, assessor=T.ScriptedAssessor(fail_ids=["W00-R1"]))
    ref = run(src)
    replay = make_runner(
        tmp_path / "replay",
        rig,
        proposer=ReplayProposer(src.run_dir),
        assessor=ReplayAssessor(src.run_dir),
    )
    doc = run(replay)

    def decisions(d: dict) -> list:  # type: ignore[type-arg]
        return [
            (
                f["id"],
                f["box"],
                f["label"],
                f["merged_from"],
                f["viewpoint"],
                [c["x_m"] for c in f["closeups"]],
            )
            for f in d["findings"]
        ]

    assert decisions(doc) == decisions(ref)
    assert doc["summary"]["sim_time_s"] == pytest.approx(ref["summary"]["sim_time_s"])


def test_a_run_folder_is_never_reused(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    run(make_runner(tmp_path / "run", rig))
    with pytest.raises(FileExistsError, match="--resume"):
        make_runner(tmp_path / "run", rig).setup()


def test_two_interruptions_in_a_row_still_resume_to_the_same_findings(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    ref = run(make_runner(tmp_path / "ref", rig))
    first = make_runner(tmp_path / "run", rig, faults=T.FaultPlan({"camera2.capture": 2}))
    run(first)
    second = make_runner(tmp_path / "run", rig, faults=T.FaultPlan({"base.move_to": 3}))
    second.setup_resume(read_journal(first.run_dir / "journal.jsonl"))
    second.run()
    assert (
        json.loads((first.run_dir / "findings.json").read_text())["summary"]["status"]
        == "interrupted"
    )
    third = make_runner(tmp_path / "run", rig)
    third.setup_resume(read_journal(first.run_dir / "journal.jsonl"))
    third.run()
    done = json.loads((first.run_dir / "findings.json").read_text())
    assert done["summary"]["status"] == "completed" and comparable(done) == comparable(ref)
    assert len(read_journal(first.run_dir / "journal.jsonl").of_type("resume")) == 2


class _SlowProposer(T.PatchProposer):
    """Really takes wall time, as a network call does."""

    def propose(self, frame):  # type: ignore[no-untyped-def]
        import time as _t

        _t.sleep(0.02)
        return super().propose(frame)


def test_wall_clock_mode_polls_worker_threads_without_blocking(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    from culvert_vision.mission.runner import RunnerOptions

    runner = make_runner(
        tmp_path / "run", rig, proposer=_SlowProposer(PATCHES, CIRCLE, latency_s=0.02)
    )
    runner.options = RunnerOptions(sim_time=False)
    doc = run(runner)
    assert doc["summary"]["status"] == "completed"
    assert doc["summary"]["closeups"] >= 4


def test_culvert_fit_failure_falls_back_with_a_recorded_warning(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    robot = T.scripted_robot(rig, CIRCLE, camera1_size=(320, 180))
    cam1 = robot.camera1
    real_capture = cam1.capture

    def no_depth():  # type: ignore[no-untyped-def]
        import dataclasses

        return dataclasses.replace(real_capture(), depth=None)  # a stereo camera that lost depth

    cam1.capture = no_depth  # type: ignore[method-assign]
    runner = make_runner(tmp_path / "run", rig, robot=robot)
    doc = run(runner)
    assert doc["summary"]["status"] == "completed"
    assert any("culvert fit failed" in w and "nominal" in w for w in doc["summary"]["warnings"])
    fits = [
        e["event"]["fit"] for e in read_journal(runner.run_dir / "journal.jsonl").of_type("fusion")
    ]
    assert all(f["source"] == "nominal" for f in fits)


def test_answers_in_flight_at_a_fault_are_kept_and_not_asked_again(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    prop = T.PatchProposer(PATCHES, CIRCLE, latency_s=45.0)
    # Pipelined: W01's frame is taken before W00's stops; the first close-up fails while
    # W01's proposal is still out.
    runner = make_runner(
        tmp_path / "run", rig, proposer=prop, faults=T.FaultPlan({"camera2.capture": 1})
    )
    doc = run(runner)
    assert doc["summary"]["status"] == "interrupted"
    j = read_journal(runner.run_dir / "journal.jsonl")
    seq_fault = j.of_type("fault")[0]["seq"]
    late = [e for e in j.of_type("proposal") if e["seq"] > seq_fault]
    assert late, "the proposal in flight at the fault was journaled"
    asked = prop.calls
    prop2 = T.PatchProposer(PATCHES, CIRCLE, latency_s=45.0)
    r2 = make_runner(tmp_path / "run", rig, proposer=prop2)
    r2.setup_resume(read_journal(runner.run_dir / "journal.jsonl"))
    r2.run()
    assert (
        json.loads((runner.run_dir / "findings.json").read_text())["summary"]["status"]
        == "completed"
    )
    assert asked + prop2.calls == 3  # one call per waypoint in all


@pytest.mark.parametrize("pipeline", [True, False])
def test_a_crash_after_any_journal_line_resumes_to_the_same_findings(
    tmp_path: Path, rig, pipeline: bool
) -> None:  # type: ignore[no-untyped-def]
    """Every crash point, emulated: keep the first n lines of the journal (and a torn piece of
    the next one), as a kill leaves it, with every file written so far; resume; compare."""
    import shutil

    ref_runner = make_runner(tmp_path / "ref", rig, pipeline=pipeline)
    ref = run(ref_runner)
    lines = (ref_runner.run_dir / "journal.jsonl").read_bytes().splitlines(keepends=True)
    for n in range(2, len(lines) - 1, 2):
        d = tmp_path / f"crash{n}"
        shutil.copytree(ref_runner.run_dir, d)
        (d / "findings.json").unlink()
        (d / "journal.jsonl").write_bytes(b"".join(lines[:n]) + lines[n][: len(lines[n]) // 2])
        r = make_runner(d, rig, pipeline=pipeline)
        r.setup_resume(read_journal(d / "journal.jsonl"))
        r.run()
        doc = json.loads((d / "findings.json").read_text())
        assert doc["summary"]["status"] == "completed", n
        got = [
            (f["id"], f["label"], f["merged_from"], [c["sha256"] for c in f["closeups"]])
            for f in doc["findings"]
        ]
        want = [
            (f["id"], f["label"], f["merged_from"], [c["sha256"] for c in f["closeups"]])
            for f in ref["findings"]
        ]
        assert got == want, f"crash after journal line {n}"
        caps = [
            e["event"]["capture"]["stop_id"]
            for e in read_journal(d / "journal.jsonl").of_type("capture")
        ]
        assert len(caps) == len(set(caps)), f"duplicated close-up after a crash at line {n}"


@pytest.mark.parametrize("pipeline", [True, False])
def test_an_interrupt_between_any_two_ticks_resumes_to_the_same_findings(
    tmp_path: Path, rig, pipeline: bool
) -> None:  # type: ignore[no-untyped-def]
    """An operator's interrupt (Ctrl-C, a ROS 2 cancel) may land between a fusion and its
    plan, or between any other two steps: the resumed mission must still finish the same."""
    ref_runner = make_runner(tmp_path / "ref", rig, pipeline=pipeline)
    ref_runner.setup()
    n_ticks = 0
    while ref_runner.tick():
        n_ticks += 1
    ref_runner.shutdown()
    want = json.loads((ref_runner.run_dir / "findings.json").read_text())["findings"]
    for n in range(1, n_ticks, 3):
        r = make_runner(tmp_path / f"int{n}", rig, pipeline=pipeline)
        r.setup()
        for _ in range(n):
            r.tick()
        r.interrupt(f"test interrupt after tick {n}")
        while r.tick():
            pass
        r.shutdown()
        resumed = make_runner(r.run_dir, rig, pipeline=pipeline)
        resumed.setup_resume(read_journal(r.run_dir / "journal.jsonl"))
        resumed.run()
        doc = json.loads((r.run_dir / "findings.json").read_text())
        assert doc["summary"]["status"] == "completed", n
        assert [
            (f["id"], f["label"], [c["sha256"] for c in f["closeups"]]) for f in doc["findings"]
        ] == [(f["id"], f["label"], [c["sha256"] for c in f["closeups"]]) for f in want], (
            f"interrupt after tick {n}"
        )


def test_resume_runs_the_pre_flight_before_the_robot_moves_back(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    runner = make_runner(tmp_path / "run", rig, faults=T.FaultPlan({"camera2.capture": 2}))
    assert run(runner)["summary"]["status"] == "interrupted"
    contents = read_journal(runner.run_dir / "journal.jsonl")
    r2 = make_runner(tmp_path / "run", rig)
    seen: list[tuple[bool, list[float]]] = []

    class NoKey(Exception):
        pass

    def preflight() -> None:
        seen.append((r2.robot.base.is_connected, list(r2.robot.base.moves)))
        assert r2.journal is not None
        r2.journal.append("preflight", r2.now(), ok=False)
        raise NoKey("OPENAI_API_KEY is not set")

    with pytest.raises(NoKey):
        r2.setup_resume(contents, before_motion=preflight)
    r2.shutdown()
    assert seen == [(True, [])]  # connected, not moved
    assert r2.robot.base.moves == []  # the resume stopped before the walk back
    j = read_journal(runner.run_dir / "journal.jsonl")
    assert [e["type"] for e in j.entries[len(contents.entries) :]] == ["preflight"]
    assert j.entries[-1]["t_sim_s"] == pytest.approx(contents.last_t_sim)  # mission time


class _LeaseKeepingBase:
    """The scripted base, whose release fails the way a real robot's can (a lease not
    returned): everything else passes through."""

    def __init__(self, inner) -> None:  # type: ignore[no-untyped-def]
        self.inner = inner
        self.name = "base"

    def __getattr__(self, attr: str):  # type: ignore[no-untyped-def]
        return getattr(self.inner, attr)

    def teardown_failures(self) -> list[str]:
        return ["return the body lease failed: RpcError: timed out"]


def test_a_release_step_that_fails_is_journaled_after_the_mission(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    robot = T.scripted_robot(rig, CIRCLE, camera1_size=(320, 180))
    robot.base = _LeaseKeepingBase(robot.base)  # type: ignore[assignment]
    runner = make_runner(tmp_path / "run", rig, robot=robot, length=5.0)
    doc = run(runner)
    assert doc["summary"]["status"] == "completed"
    j = read_journal(runner.run_dir / "journal.jsonl")
    (td,) = j.of_type("teardown")
    assert td["problems"] == ["base: return the body lease failed: RpcError: timed out"]
    assert j.entries[-1]["type"] == "teardown"  # after mission_end: the release comes last


def test_a_clean_release_journals_nothing(tmp_path: Path, rig) -> None:  # type: ignore[no-untyped-def]
    runner = make_runner(tmp_path / "run", rig, length=5.0)
    run(runner)
    assert not read_journal(runner.run_dir / "journal.jsonl").of_type("teardown")
