"""The thin rim around the controller: performs its actions on a robot, a proposer and an
assessor, journals every event before the controller sees it, and ticks without blocking on
the VLM (requests run in worker threads and are polled each tick).

Life cycle (py_trees style): construct (configure) -> :meth:`MissionRunner.setup` (connect,
journal the start or the resume) -> :meth:`tick` until it returns False (or :meth:`run`) ->
:meth:`shutdown` (safe state, disconnect, close).

Simulated time: the robot's clock is the mission clock. A VLM answer is due at the moment it
was asked plus its ``latency_s``; the robot works on meanwhile, and the clock is advanced
only by the part of the latency that robot work did not hide. With ``sim_time`` the runner
waits for each worker's answer (cheap for simulated backends) so that when an answer is
delivered depends on simulated time alone: a mission is reproducible to the second.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from culvert_vision.core.observation import Camera1Frame, Camera2Frame
from culvert_vision.core.ports import (
    AssessmentResult,
    Assessor,
    ProposalResult,
    Proposer,
    RoiProposal,
    TwoViewProposer,
    VlmFailure,
)
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission import analysis
from culvert_vision.mission.controller import (
    EVENT_TYPES,
    Action,
    Analyse,
    Analysed,
    AssessmentReady,
    BatteryLow,
    CaptureFrame,
    CheckKnown,
    Event,
    FindingsWritten,
    FrameCaptured,
    HardwareFaulted,
    LeaveCulvert,
    LeftCulvert,
    MissionConfig,
    MissionState,
    Planned,
    PlanViewpoints,
    ProposalReady,
    Register,
    RequestAssessment,
    RequestProposal,
    Resumed,
    ReturnedToPortal,
    ReturnToPortal,
    SafeState,
    Start,
    StopVisited,
    VisitStop,
    WriteFindings,
    initial_state,
    replay_events,
    step,
)
from culvert_vision.mission.coverage import coverage_doc
from culvert_vision.mission.fieldtime import field_floor
from culvert_vision.mission.findings import build_findings
from culvert_vision.mission.hardware import (
    AimsAhead,
    BatteryReporting,
    HardwareFault,
    Robot,
    WalksThrough,
)
from culvert_vision.mission.mosaic import mosaic_cell_m, mosaic_note, mosaic_patch, roi_mosaic
from culvert_vision.mission.records import (
    AssessmentRecord,
    CaptureRecord,
    Extent,
    FitRecord,
    FrameRecord,
    Hypothesis,
    PlanRecord,
    ProposalRecord,
    ViewpointRecord,
)
from culvert_vision.planning import plan_viewpoints
from culvert_vision.runfolder import (
    Entry,
    Journal,
    JournalContents,
    RunFolderError,
    RunLayout,
    atomic_write_json,
    decode,
    decode_depth_png,
    depth_png_bytes,
    encode,
    event_field,
    png_bytes,
    read_depth_png,
    read_journal,
    read_png,
    read_truth,
    rig_to_json,
    truth_bytes,
    write_findings,
    write_mission,
    write_new,
)
from culvert_vision.runfolder.coverage import write_coverage

_POSE_TOL_M = 0.02  # a stop within 2 cm of its target is there (legged bases stop with cm errors)


@dataclass(frozen=True)
class RunnerOptions:
    sim_time: bool = True  # the robot's clock is simulated (see module docstring)
    merge_stops: bool = True  # use the planner's merged stops (several ROIs per close-up)
    png_compress_level: int = 1
    save_depth: bool = True
    drain_timeout_s: float = 90.0  # wait this long for answers in flight after a fault
    #: Below this charge (percent), read between robot actions, the robot stops inspecting and
    #: walks back to the entrance portal (the robot profile's ``safety.return_battery_percent``).
    return_battery_percent: float | None = None
    #: The VLM backend's rate limit: at most this many calls started in any 60 s (None: no
    #: limit). Calls beyond it start later; the robot waits only on an answer it needs.
    vlm_rate_limit_per_min: float | None = None
    #: A call answered "rate_limit" (HTTP 429 after the client's own retries) is asked again
    #: after ``vlm_backoff_s`` (doubling), up to this many times, before it counts as failed.
    vlm_rate_limit_retries: int = 6
    vlm_backoff_s: float = 5.0


@dataclass
class _Pending:
    action: RequestProposal | RequestAssessment
    future: Future[Any]
    t_request: float  # when the call starts (after a rate-limit delay or a backoff)
    retries: int = 0  # rate-limited answers so far


def _call_later(delay_s: float, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` after ``delay_s`` of wall time (a backoff; simulated time waits nothing)."""
    if delay_s > 0:
        time.sleep(delay_s)
    return fn(*args)


def _matrix(T: Any) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.asarray(T, dtype=np.float64))


def _answer_fields(res: ProposalResult | AssessmentResult) -> dict[str, Any]:
    """What the journal keeps of any VLM answer: who answered, how it failed, the raw text."""
    return {
        "backend": res.backend,
        "model": res.model,
        "prompt": res.prompt,
        "failure_kind": None if res.failure is None else res.failure.kind,
        "failure_message": None if res.failure is None else res.failure.message,
        "raw": res.raw,
        "latency_s": float(res.latency_s),
    }


def proposal_record(k: int, role: str, res: ProposalResult) -> ProposalRecord:
    return ProposalRecord(
        waypoint=k,
        role=role,
        box_format=res.box_format,
        rois=tuple(
            Hypothesis(
                tuple(float(v) for v in r.box),  # type: ignore[arg-type]
                r.rationale,
                float(r.follow_up_probability),
                None if r.confidence is None else float(r.confidence),
                r.label,
                tuple(r.warnings),
            )
            for r in res.rois
        ),
        **_answer_fields(res),
    )


def assessment_record(rid: str, role: str, res: AssessmentResult) -> AssessmentRecord:
    return AssessmentRecord(
        roi_id=rid, role=role, label=res.label, description=res.description, **_answer_fields(res)
    )


def hypothesis_proposal(h: Hypothesis, rid: str) -> RoiProposal:
    return RoiProposal(
        box=h.box,
        rationale=h.rationale,
        follow_up_probability=h.follow_up_probability,
        confidence=h.confidence,
        label=h.label,
        warnings=h.warnings,
        extra={"roi_id": rid},
    )


def versions() -> dict[str, str]:
    from culvert_vision import __version__

    return {
        "culvert_vision": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }


class MissionRunner:
    """Runs one mission (new or resumed) into ``run_dir``."""

    def __init__(
        self,
        *,
        run_dir: Path,
        robot: Robot,
        rig: Rig,
        config: MissionConfig,
        proposer: Proposer,
        assessor: Assessor,
        fallback_proposer: Proposer,
        fallback_assessor: Assessor | None = None,
        plan_fn: analysis.PlanFn | None = None,
        options: RunnerOptions | None = None,
        mission_id: str | None = None,
        scene: str | None = None,
        on_progress: Callable[[MissionRunner], None] | None = None,
    ) -> None:
        self.run_dir = Path(run_dir)
        self.layout = RunLayout(self.run_dir)
        self.robot = robot
        self.rig = rig
        self.config = config
        self.proposer = proposer
        self.assessor = assessor
        self.fallback_proposer = fallback_proposer
        self.fallback_assessor = fallback_assessor
        self.plan_fn = plan_fn or default_plan_fn()
        self.options = options or RunnerOptions()
        self.mission_id = mission_id or self.run_dir.name
        self.scene = scene
        self.on_progress = on_progress
        self.state: MissionState = initial_state(config)
        self.journal: Journal | None = None
        self._queue: deque[Action] = deque()
        self._pending: dict[str, _Pending] = {}
        self._pool: ThreadPoolExecutor | None = None
        self._frames: dict[int, Camera1Frame] = {}
        self._closeups: dict[str, Camera2Frame] = {}
        self._t_offset = 0.0
        self._wall_start = time.time()
        self._wall_before = 0.0
        self.compute_wall_s = 0.0
        self.vlm_busy_s = 0.0
        self._call_starts: deque[float] = deque()  # mission times calls started (rate limit)
        self.field_time_s = 0.0  # mission time the robot's last work (or its exit) ended
        self.warnings: list[str] = []
        self._finished = False

    # -- time ------------------------------------------------------------------------------------
    def now(self) -> float:
        """Mission (simulated or wall) time in seconds since the mission started."""
        return self._t_offset + self.robot.clock.now()

    @property
    def wall_time_s(self) -> float:
        return self._wall_before + (time.time() - self._wall_start)

    # -- life cycle ------------------------------------------------------------------------------
    def setup(
        self, meta: dict[str, Any] | None = None, *, truth: dict[str, Any] | None = None
    ) -> None:
        """Create the run folder (fails if it holds a mission), connect, journal the start."""
        if self.layout.journal.exists():
            raise FileExistsError(
                f"{self.run_dir} already holds a mission; "
                f"use --resume {self.run_dir} to continue it"
            )
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.layout.frames.mkdir(exist_ok=True)
        self.layout.closeups.mkdir(exist_ok=True)
        mission = {
            "mission_id": self.mission_id,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "scene": self.scene,
            "seed": self.config.seed,
            "config": encode(self.config),
            "runner": encode(self.options),
            "rig": rig_to_json(self.rig),
            "versions": versions(),
            "vlm": self._vlm_meta(),
            **(meta or {}),
        }
        write_mission(self.run_dir, mission)
        if truth is not None:
            atomic_write_json(self.layout.truth_json, truth)
        self.journal = Journal(self.layout.journal)
        self.robot.connect()
        self._t_offset = -self.robot.clock.now()
        self.journal.append(
            Entry.MISSION_START,
            self.now(),
            mission_id=self.mission_id,
            config=encode(self.config),
            vlm=self._vlm_meta(),
            waypoints_m=list(self.config.waypoints_m),
        )
        self._pool = ThreadPoolExecutor(
            max_workers=self.config.vlm_max_in_flight, thread_name_prefix="vlm"
        )
        self._feed(Start(), Entry.START)

    def setup_resume(
        self, contents: JournalContents, *, before_motion: Callable[[], None] | None = None
    ) -> None:
        """Continue from a journal: fold its events, put the robot back, go on.
        ``before_motion`` (the pre-flight) runs once the journal is open and the robot is
        connected, before the robot moves back; what it raises stops the resume there."""
        self.state = replay_events(self.config, contents.events(EVENT_TYPES))
        if self.state.phase == "done":
            if not self.layout.findings_json.is_file():
                raise RunFolderError(
                    f"{self.run_dir}: this mission is complete but its findings.json is missing "
                    "(deleted or not copied); copy the run folder again from the robot, or run "
                    "the mission anew: the journal alone is not resumed"
                )
            raise RunFolderError(
                f"{self.run_dir}: this mission is complete (see findings.json); nothing to resume"
            )
        self.journal = Journal(self.layout.journal, start_seq=contents.last_seq)
        self._wall_before = _session_wall_s(contents.entries)
        self.field_time_s = _last_robot_t(contents)
        self.robot.connect()
        self._t_offset = contents.last_t_sim - self.robot.clock.now()
        if before_motion is not None:
            before_motion()
        # Put the robot back where the journal last saw it: a real robot is already there (it
        # stayed where it stopped), and so is a simulated one (the app builds it there); one
        # that is not (a stand-in restarted at its origin) walks back, and that walk is not
        # mission time.
        x_last = last_x(contents)
        if abs(self.robot.base.pose_x() - x_last) > _POSE_TOL_M:
            self.robot.base.move_to(x_last)
        self._t_offset = contents.last_t_sim - self.robot.clock.now()
        for w in contents.warnings:
            self.warnings.append(w)
        self.journal.append(
            Entry.RESUME,
            self.now(),
            warnings=contents.warnings,
            phase_before=self.state.phase,
            x_m=x_last,
            frames=len(self.state.frames),
            captures=len(self.state.captures),
        )
        self._pool = ThreadPoolExecutor(
            max_workers=self.config.vlm_max_in_flight, thread_name_prefix="vlm"
        )
        if self.state.phase == "ready":
            self._feed(Start(), Entry.START)
        else:
            self._feed(Resumed("resumed from the journal"), Entry.RESUMED)

    def shutdown(self) -> None:
        self.robot.safe_state()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        problems: list[str] = []
        try:
            problems = self.robot.disconnect()
        except Exception as exc:  # shutting down must finish
            problems = [f"disconnect failed: {exc!r}"]
        if self.journal is not None:
            if problems:  # a lease not returned is the next operator's "lease held"
                self.journal.append(Entry.TEARDOWN, self.now(), problems=problems)
            self.journal.close()

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def at_robot_boundary(self) -> bool:
        """Whether the next queued step is robot work (or nothing is queued): where an
        external cancel is best honoured, after the computation already started is done."""
        return not self._queue or isinstance(self._queue[0], CaptureFrame | VisitStop)

    def run(self) -> MissionState:
        """Tick until the mission is done or interrupted; Ctrl-C interrupts it safely."""
        try:
            while self.tick():
                pass
        except KeyboardInterrupt:
            self.options = dataclasses.replace(self.options, drain_timeout_s=0.0)
            self.interrupt("interrupted by the operator (Ctrl-C)")
        finally:
            self.shutdown()
        return self.state

    def interrupt(self, reason: str, device: str = "operator") -> None:
        """Stop the mission safely now, as a fault does: journal the reason, safe state,
        findings marked interrupted. The run folder then continues with ``--resume``.
        Safe to call between any two ticks (a ROS 2 cancel, Ctrl-C, a supervisor)."""
        if self._finished or self.state.phase in ("done", "interrupted"):
            return
        self._feed(HardwareFaulted(device, reason, "run"), Entry.FAULT)
        while self._queue:
            self._perform(self._queue.popleft())

    def tick(self) -> bool:
        """Do one thing without blocking on the VLM; False once the mission is over."""
        if self._finished:
            return False
        if self._deliver_due():
            pass
        elif self._queue:
            self._perform(self._queue.popleft())
        elif self._pending:
            self._wait_for_answer()
        elif self.state.phase in ("done", "interrupted") and self.state.findings_status is not None:
            self._finished = True
        else:
            raise RuntimeError(
                f"mission stalled in phase {self.state.phase} with nothing in flight: "
                f"in_flight={self.state.in_flight}; this is a bug, the journal is intact: --resume"
            )
        if self.state.phase in ("done", "interrupted") and self.state.findings_status is not None:
            self._finished = True
            if self.journal is not None:
                self.journal.append(
                    Entry.MISSION_END,
                    self.now(),
                    status=self.state.findings_status,
                    wall_time_s=self.wall_time_s,
                    **self.field_summary(),
                )
        if self.on_progress is not None:
            self.on_progress(self)
        return not self._finished

    # -- plumbing --------------------------------------------------------------------------------
    def _feed(self, event: Event, type_: str, **extra: Any) -> None:
        """Journal the event (write-ahead), then let the controller decide."""
        assert self.journal is not None
        self.journal.append_event(type_, self.now(), event, **extra)
        self.state, actions = step(self.state, event)
        for a in actions:
            if isinstance(a, RequestProposal | RequestAssessment):
                self._submit(a)
            elif isinstance(a, SafeState):
                self._perform(a)
            else:
                self._queue.append(a)
        if isinstance(event, FrameCaptured | StopVisited | LeftCulvert | ReturnedToPortal):
            self.field_time_s = self.now()
        if self.state.phase == "interrupted":
            # Nothing more is started: drop queued robot and compute work (it is redone on
            # resume); answers in flight are drained before the findings are written.
            self._queue = deque(a for a in self._queue if isinstance(a, WriteFindings))
        elif self.state.phase in ("returning", "returned"):
            # Walking back: no more inspection moves; computing and assessing go on.
            self._queue = deque(
                a for a in self._queue if not isinstance(a, CaptureFrame | VisitStop | LeaveCulvert)
            )

    def _start_delay_s(self, backoff_s: float = 0.0) -> float:
        """Seconds from now until a call may start: its backoff, then the rate limit (at most
        ``vlm_rate_limit_per_min`` starts in any 60 s); the start is booked."""
        t = self.now() + backoff_s
        limit = self.options.vlm_rate_limit_per_min
        if limit is not None and limit > 0:
            n = max(1, math.floor(limit))
            starts = self._call_starts
            while starts and starts[0] <= t - 60.0:
                starts.popleft()
            if len(starts) >= n:
                t = max(t, starts[-n] + 60.0)
            starts.append(t)
        return t - self.now()

    def _submit(
        self, a: RequestProposal | RequestAssessment, backoff_s: float = 0.0, retries: int = 0
    ) -> None:
        assert self._pool is not None and self.journal is not None
        delay = self._start_delay_s(backoff_s)
        wall_delay = 0.0 if self.options.sim_time else delay
        if isinstance(a, RequestProposal):
            frame = self._frame(a.waypoint)
            proposer = self.proposer if a.role == "primary" else self.fallback_proposer
            # A proposer that weighs two views gets the previous waypoint's frame: from the
            # run folder, as every frame, so a resumed mission proposes as this one would.
            k = a.waypoint - 1
            previous = (
                self._frame(k)
                if isinstance(proposer, TwoViewProposer) and k in self.state.frames
                else None
            )
            fut: Future[Any] = self._pool.submit(
                _call_later, wall_delay, _call_proposer, proposer, frame, previous
            )
            self.journal.append(
                Entry.VLM_REQUEST,
                self.now(),
                key=a.key,
                waypoint=a.waypoint,
                role=a.role,
                backend=getattr(proposer, "name", type(proposer).__name__),
                start_delay_s=delay,
            )
        else:
            rid = a.roi_id
            r = self.state.rois[rid]
            closeups = [self._closeup(s) for s in a.stop_ids]
            frame = self._frame(r.waypoint)
            assessor = self.assessor if a.role == "primary" else self.fallback_assessor
            hyp = hypothesis_proposal(r.hypothesis, rid)
            tiled = self._tiled_patch(rid, len(closeups))
            fut = self._pool.submit(
                _call_later, wall_delay, _call_assessor, assessor, hyp, closeups, frame, tiled
            )
            self.journal.append(
                Entry.VLM_REQUEST,
                self.now(),
                key=a.key,
                roi_id=rid,
                role=a.role,
                backend=getattr(assessor, "name", type(assessor).__name__),
                start_delay_s=delay,
                **({"mosaic": _mosaic_request(len(closeups), *tiled)} if tiled else {}),
            )
        self._pending[a.key] = _Pending(a, fut, self.now() + delay, retries)

    def _tiled_patch(self, rid: str, n_closeups: int) -> tuple[FitRecord, Extent] | None:
        """The fit and patch a tiled ROI's mosaic is built on (None: not tiled)."""
        r = self.state.rois[rid]
        vp = self.state.viewpoint(rid)
        if n_closeups < 2 or vp is None or not vp.tiles or r.extent is None:
            return None
        fit = self.state.fits.get(r.waypoint)
        return None if fit is None else (fit, r.extent)

    def _due_times(self) -> list[tuple[float, str]]:
        out = []
        for key, p in self._pending.items():
            if not self.options.sim_time and not p.future.done():
                continue
            res = p.future.result()
            t = p.t_request + float(res.latency_s) if self.options.sim_time else self.now()
            out.append((t, key))
        return sorted(out)

    def _deliver_due(self) -> bool:
        due = self._due_times()
        if not due or due[0][0] > self.now() + 1e-9:
            return False
        self._deliver(due[0][1])
        return True

    def _wait_for_answer(self) -> None:
        """Idle robot: let time pass until the earliest answer is due."""
        if not self.options.sim_time:
            wait([p.future for p in self._pending.values()], return_when=FIRST_COMPLETED)
        due = self._due_times()
        if not due:
            return
        t, key = due[0]
        if t > self.now():
            self.robot.clock.sleep(t - self.now())
        self._deliver(key)

    def _drain(self) -> None:
        """Journal the VLM answers still in flight (paid for; a resume need not ask again),
        waiting at most ``drain_timeout_s`` of wall time; the rest is asked again on resume."""
        deadline = time.monotonic() + self.options.drain_timeout_s
        while self._pending:
            left = deadline - time.monotonic()
            futures = [p.future for p in self._pending.values()]
            if left <= 0 or not self.options.drain_timeout_s:
                break
            wait(futures, timeout=left, return_when=FIRST_COMPLETED)
            done = sorted((p.t_request, k) for k, p in self._pending.items() if p.future.done())
            for _, key in done:
                self._deliver(key)
        for p in self._pending.values():
            p.future.cancel()
        self._pending.clear()

    def _deliver(self, key: str) -> None:
        p = self._pending.pop(key)
        res = p.future.result()
        self.vlm_busy_s += float(res.latency_s)
        a = p.action
        if self._backs_off(p, res):
            return
        if isinstance(a, RequestProposal):
            rec = proposal_record(a.waypoint, a.role, res)
            self._feed(ProposalReady(rec), Entry.PROPOSAL, n_rois=len(rec.rois), ok=rec.ok)
        else:
            arec = assessment_record(a.roi_id, a.role, res)
            self._feed(AssessmentReady(arec), Entry.ASSESSMENT, label=arec.label, ok=arec.ok)

    def _backs_off(self, p: _Pending, res: ProposalResult | AssessmentResult) -> bool:
        """A rate-limited answer: journal it and ask again after a doubling backoff (the
        controller never sees it, so a resume or a replay decides the same); False once the
        retries are spent, and the failure goes to the controller as any other."""
        if res.failure is None or res.failure.kind != "rate_limit":
            return False
        if p.retries >= self.options.vlm_rate_limit_retries or self.state.phase == "interrupted":
            return False
        backoff = self.options.vlm_backoff_s * 2.0**p.retries
        assert self.journal is not None
        self.journal.append(
            Entry.VLM_BACKOFF,
            self.now(),
            key=p.action.key,
            retry=p.retries + 1,
            backoff_s=backoff,
            message=res.failure.message,
        )
        self._submit(p.action, backoff, p.retries + 1)
        return True

    def field_summary(self) -> dict[str, Any]:
        """Field time portal to portal and its floor (walk and close-up stops) as recorded."""
        fl = field_floor(self.state, self.rig.base_speed_m_s, self.rig.settle_s)
        return {
            "field_time_s": round(self.field_time_s, 3),
            "floor_s": round(fl.floor_s, 3),
            "floor_walk_m": round(fl.walk_m, 3),
            "exit": self.config.exit,
        }

    def _battery_low(self) -> bool:
        """Read the charge before a robot action; below the return threshold, tell the
        controller (which sends the robot back to the portal) and return True."""
        threshold = self.options.return_battery_percent
        base = self.robot.base
        if threshold is None or not isinstance(base, BatteryReporting):
            return False
        level = base.battery_percent()
        if level is None or level >= threshold:
            return False
        self._feed(BatteryLow(float(level), float(threshold), base.pose_x()), Entry.BATTERY_LOW)
        return True

    def _perform(self, a: Action) -> None:
        try:
            if isinstance(a, CaptureFrame | VisitStop | LeaveCulvert) and self._battery_low():
                return
            if isinstance(a, CaptureFrame):
                self._feed(self._capture_frame(a), Entry.OBSERVATION)
            elif isinstance(a, VisitStop):
                self._feed(self._visit(a), Entry.CAPTURE)
            elif isinstance(a, ReturnToPortal):
                self._feed(self._return_to_portal(a), Entry.RETURNED)
            elif isinstance(a, LeaveCulvert):
                self._feed(self._leave(a), Entry.EXITED)
            elif isinstance(a, Analyse):
                t0 = time.perf_counter()
                ev = self._analyse(a)
                dt = time.perf_counter() - t0
                self.compute_wall_s += dt
                self._feed(ev, Entry.FUSION, compute_wall_s=dt)
            elif isinstance(a, PlanViewpoints):
                t0 = time.perf_counter()
                ev2 = self._plan(a)
                dt = time.perf_counter() - t0
                self.compute_wall_s += dt
                self._feed(ev2, Entry.PLAN, compute_wall_s=dt)
            elif isinstance(a, Register | CheckKnown):
                from culvert_vision.mission import revisit_run

                self._feed(*revisit_run.perform(self, a))
            elif isinstance(a, SafeState):
                self.robot.safe_state()
                assert self.journal is not None
                self.journal.append(Entry.SAFE_STATE, self.now(), reason=a.reason)
            elif isinstance(a, WriteFindings):
                if a.status == "interrupted":
                    self._drain()
                self._feed(self._write_findings(a.status), Entry.FINDINGS)
            else:
                raise TypeError(f"unknown action {type(a).__name__}")
        except HardwareFault as exc:
            self._feed(
                HardwareFaulted(exc.device, str(exc), a.key),
                Entry.FAULT,
                traceback=traceback.format_exc(limit=3),
            )

    # -- actions ---------------------------------------------------------------------------------
    def _move(self, x_m: float) -> None:
        if abs(self.robot.base.pose_x() - x_m) > _POSE_TOL_M:
            self.robot.base.move_to(x_m)

    def _return_to_portal(self, a: ReturnToPortal) -> ReturnedToPortal:
        r = self.robot
        r.lights.all_off()
        r.pan_tilt.command(0.0, 0.0)  # stowed at neutral for the walk
        r.base.move_to(a.x_m)
        return ReturnedToPortal(r.base.pose_x())

    def _leave(self, a: LeaveCulvert) -> LeftCulvert:
        r = self.robot
        r.lights.all_off()
        r.pan_tilt.command(0.0, 0.0)  # stowed at neutral for the walk out
        self._move(a.x_m)
        return LeftCulvert(r.base.pose_x())

    def _capture_frame(self, a: CaptureFrame) -> FrameCaptured:
        r = self.robot
        if a.on_the_move and isinstance(r.base, WalksThrough):
            r.base.walk_through(a.x_m)  # no stop: the exposure is short enough (config)
        else:
            self._move(a.x_m)
        r.lights.set_flood(True)
        try:
            frame = r.camera1.capture()
        finally:
            r.lights.set_flood(False)
        rel = RunLayout.frame_rel(a.waypoint)
        sha = write_new(
            self.run_dir / rel, png_bytes(frame.rgb, compress_level=self.options.png_compress_level)
        )
        dpath = dsha = tpath = None
        if frame.depth is not None and self.options.save_depth:
            dpath = RunLayout.frame_rel(a.waypoint, "depth.png")
            data = depth_png_bytes(frame.depth)
            dsha = write_new(self.run_dir / dpath, data)
            # Decide on the depth as stored (1 mm steps), so that a resumed mission, which
            # reads it back from disk, decides exactly as this one.
            frame = dataclasses.replace(frame, depth=decode_depth_png(data))
        if frame.truth is not None:
            tpath = RunLayout.truth_rel(rel)
            write_new(self.run_dir / tpath, truth_bytes(frame.truth))
        self._frames[a.waypoint] = frame
        rec = FrameRecord(
            a.waypoint,
            float(frame.x_m),
            rel,
            sha,
            dpath,
            dsha,
            tpath,
            float(frame.stamp_s),
            int(frame.camera.width),
            int(frame.camera.height),
            _matrix(frame.T_S_C1),
        )
        return FrameCaptured(rec)

    def _visit(self, a: VisitStop) -> StopVisited:
        r, s = self.robot, a.stop
        if isinstance(r.pan_tilt, AimsAhead):
            r.pan_tilt.aim(s.pan_rad, s.tilt_rad)  # the gimbal turns while the base walks
        self._move(s.x_m)
        cmd = r.pan_tilt.command(s.pan_rad, s.tilt_rad)
        r.lights.set_inspection(True)
        try:
            r.clock.sleep(self.rig.settle_s)
            f = r.camera2.capture()
        finally:
            r.lights.set_inspection(False)
        warnings: list[str] = []
        if cmd.clamped:
            warnings.append(
                f"gimbal clamped ({math.degrees(cmd.requested_pan_rad):.1f}, "
                f"{math.degrees(cmd.requested_tilt_rad):.1f}) deg to "
                f"({math.degrees(cmd.pan_rad):.1f}, {math.degrees(cmd.tilt_rad):.1f}) deg"
            )
        rel = RunLayout.closeup_rel(s.id)
        sha = write_new(
            self.run_dir / rel, png_bytes(f.rgb, compress_level=self.options.png_compress_level)
        )
        tpath = None
        if f.truth is not None:
            tpath = RunLayout.truth_rel(rel)
            write_new(self.run_dir / tpath, truth_bytes(f.truth))
        self._closeups[s.id] = f
        rec = CaptureRecord(
            s.id,
            s.roi_ids,
            rel,
            sha,
            tpath,
            float(f.pan_rad),
            float(f.tilt_rad),
            float(f.x_m),
            float(f.stamp_s),
            int(f.camera.width),
            int(f.camera.height),
            float(s.pan_rad),
            float(s.tilt_rad),
            _matrix(f.T_S_C2),
            tuple(warnings),
        )
        return StopVisited(rec)

    def _analyse(self, a: Analyse) -> Analysed:
        frame = self._frame(a.waypoint)
        fit = analysis.fit_section(frame, self.rig, a.waypoint, a.fallback, self.config.seed)
        if fit.warning:
            self.warnings.append(f"W{a.waypoint:02d}: {fit.warning}")
        prop = self.state.proposals[a.waypoint]
        rois = analysis.place_rois(a.waypoint, prop.rois, frame, fit, self.rig)
        return Analysed(a.waypoint, fit, rois)

    def _plan(self, a: PlanViewpoints) -> Planned:
        try:
            plan = analysis.plan_record(
                a.waypoint,
                a.rois,
                a.fit,
                a.x_m,
                self.rig,
                self.plan_fn,
                merge_stops=self.options.merge_stops,
            )
        except (ValueError, ArithmeticError, RuntimeError) as exc:
            # A planner that cannot plan is an infeasible viewpoint for every ROI, with the why.
            vps = tuple(
                ViewpointRecord(r.id, False, f"planner error: {exc}", 0.0, 0.0, a.x_m, math.inf, {})
                for r in a.rois
            )
            plan = PlanRecord(a.waypoint, vps, ())
        return Planned(plan)

    def _write_findings(self, status: str) -> FindingsWritten:
        extra = {
            "compute_wall_s": self.compute_wall_s,
            "pipeline": self.config.pipeline,
            "lookahead_m": self.config.lookahead_m,
            **self.field_summary(),
        }
        doc = build_findings(
            self.state,
            mission_id=self.mission_id,
            scene=self.scene,
            status=status,
            sim_time_s=self.now(),
            wall_time_s=self.wall_time_s,
            extra_summary=extra,
        )
        # An earlier attempt's findings are kept under their own name; an invalid document
        # is kept as findings.invalid.json and raises (a bug in build_findings, never data).
        path = write_findings(self.run_dir, doc)
        # What the cameras saw of the wall, at what resolution (the report draws it).
        write_coverage(self.run_dir, coverage_doc(self.state, self.rig))
        return FindingsWritten(status, path.name)

    # -- frames in memory or on disk -------------------------------------------------------------
    def _frame(self, k: int) -> Camera1Frame:
        if k in self._frames:
            return self._frames[k]
        rec = self.state.frames[k]
        cam = self.robot.camera1.camera
        if (cam.width, cam.height) != (rec.width, rec.height):
            cam = cam.scaled(rec.width, rec.height)
        depth = read_depth_png(self.run_dir / rec.depth_path) if rec.depth_path else None
        truth = read_truth(self.run_dir / rec.truth_path) if rec.truth_path else None
        f = Camera1Frame(
            read_png(self.run_dir / rec.path),
            depth,
            cam,
            np.asarray(rec.T_S_C1),
            rec.x_m,
            rec.stamp_s,
            truth,
        )
        self._frames[k] = f
        return f

    def _closeup(self, stop_id: str) -> Camera2Frame:
        if stop_id in self._closeups:
            return self._closeups[stop_id]
        c = self.state.captures[stop_id]
        cam = self.robot.camera2.camera
        if (cam.width, cam.height) != (c.width, c.height):
            cam = cam.scaled(c.width, c.height)
        truth = read_truth(self.run_dir / c.truth_path) if c.truth_path else None
        f = Camera2Frame(
            read_png(self.run_dir / c.path),
            cam,
            c.pan_rad,
            c.tilt_rad,
            c.x_m,
            np.asarray(c.T_S_C2),
            c.stamp_s,
            truth,
        )
        self._closeups[stop_id] = f
        return f

    def _vlm_meta(self) -> dict[str, Any]:
        def desc(obj: Any) -> dict[str, Any] | None:
            if obj is None:
                return None
            prompt = getattr(obj, "prompt", None)
            return {
                "name": getattr(obj, "name", type(obj).__name__),
                "model": _str_or_none(getattr(obj, "model", None)),
                "prompt": _str_or_none(prompt),
                # the exact prompt text's hash, when the backend loaded a versioned prompt file
                "prompt_sha256": _str_or_none(getattr(prompt, "sha256", None)),
            }

        return {
            "proposer": desc(self.proposer),
            "assessor": desc(self.assessor),
            "fallback_proposer": desc(self.fallback_proposer),
            "fallback_assessor": desc(self.fallback_assessor),
        }


def _str_or_none(v: Any) -> str | None:
    if v is None:
        return None
    if isinstance(v, str | int | float):
        return str(v)
    return str(getattr(v, "name", None) or getattr(v, "version", None) or type(v).__name__)


def _call_proposer(
    proposer: Proposer, frame: Camera1Frame, previous: Camera1Frame | None = None
) -> ProposalResult:
    try:
        if previous is not None and isinstance(proposer, TwoViewProposer):
            return proposer.propose(frame, previous=previous)
        return proposer.propose(frame)
    except Exception as exc:
        return ProposalResult(
            backend=getattr(proposer, "name", type(proposer).__name__),
            model=None,
            prompt=None,
            box_format=None,
            failure=VlmFailure("other", f"{type(exc).__name__}: {exc}"),
        )


def _mosaic_request(n: int, fit: FitRecord, extent: Extent) -> dict[str, Any]:
    """What the request journal records of the mosaic a tiled ROI's assessor is shown."""
    xr, ar = mosaic_patch(extent, fit.radius_m)
    return {
        "tiles": n,
        "x_range_m": [round(v, 3) for v in xr],
        "angle_range_deg": [round(math.degrees(v), 2) for v in ar],
        "cell_mm": round(mosaic_cell_m(extent, fit.radius_m) * 1000.0, 3),
    }


def _call_assessor(
    assessor: Assessor | None,
    hyp: RoiProposal,
    closeups: list[Camera2Frame],
    frame: Camera1Frame,
    tiled: tuple[FitRecord, Extent] | None = None,
) -> AssessmentResult:
    """Ask the assessor (in a worker thread); a tiled ROI's mosaic is built here, off the
    mission's tick, and noted in the answer's meta."""
    if assessor is None:
        return AssessmentResult(
            "none", None, None, None, "", failure=VlmFailure("other", "no fallback assessor")
        )
    try:
        if tiled is None:
            return assessor.assess(hyp, closeups, frame)
        mosaic = roi_mosaic(closeups, *tiled)
        res = assessor.assess(hyp, closeups, frame, mosaic=mosaic)
        if mosaic is not None:
            res = dataclasses.replace(res, meta={**res.meta, "mosaic": mosaic_note(mosaic)})
        return res
    except Exception as exc:
        return AssessmentResult(
            getattr(assessor, "name", type(assessor).__name__),
            None,
            None,
            None,
            "",
            failure=VlmFailure("other", f"{type(exc).__name__}: {exc}"),
        )


def last_x(contents: JournalContents) -> float:
    """Where the journal last saw the robot, as its odometry read then (journal order: clocks
    restart with a process): where a resumed mission finds it."""
    for e in reversed(contents.entries):
        rec = event_field(e, "frame" if e.get("type") == Entry.OBSERVATION else "capture")
        if e.get("type") in (Entry.OBSERVATION, Entry.CAPTURE) and isinstance(rec, dict):
            return float(rec["x_m"])
        if e.get("type") == Entry.RESUME and isinstance(e.get("x_m"), int | float):
            return float(e["x_m"])
        back = e.get("event") if e.get("type") == Entry.RETURNED else None
        if isinstance(back, dict) and isinstance(back.get("x_m"), int | float):
            return float(back["x_m"])
    return 0.0


def _last_robot_t(contents: JournalContents) -> float:
    """Mission time of the journal's last robot event (the field time so far)."""
    robot = (Entry.OBSERVATION, Entry.CAPTURE, Entry.EXITED, Entry.RETURNED)
    ts = [e.get("t_sim_s") for e in contents.entries if e.get("type") in robot]
    return max((float(t) for t in ts if isinstance(t, int | float)), default=0.0)


def _session_wall_s(entries: list[dict[str, Any]]) -> float:
    total, first, last = 0.0, None, None
    for e in entries:
        t = e.get("t_wall")
        if not isinstance(t, int | float):
            continue
        if e.get("type") in (Entry.MISSION_START, Entry.RESUME):
            if first is not None and last is not None:
                total += last - first
            first = t
        last = t
    if first is not None and last is not None:
        total += last - first
    return total


def default_plan_fn() -> analysis.PlanFn:
    """The planner (:func:`culvert_vision.planning.plan_viewpoints`) with its shipped config."""
    return plan_viewpoints


def config_from_mission(data: dict[str, Any]) -> MissionConfig:
    cfg: MissionConfig = decode(MissionConfig, data["config"])
    return cfg


def options_from_mission(data: dict[str, Any]) -> RunnerOptions:
    if not data.get("runner"):
        return RunnerOptions()
    opts: RunnerOptions = decode(RunnerOptions, data["runner"])
    return opts


def open_for_resume(run_dir: Path) -> JournalContents:
    contents = read_journal(RunLayout(Path(run_dir)).journal)
    for w in contents.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return contents


__all__ = [
    "MissionRunner",
    "RunnerOptions",
    "config_from_mission",
    "default_plan_fn",
    "last_x",
    "open_for_resume",
    "options_from_mission",
]
