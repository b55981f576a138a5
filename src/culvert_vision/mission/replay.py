"""Recorded VLM answers as a proposer and an assessor: ``--vlm replay`` / ``--replay RUN_DIR``.

A replayed mission re-runs every decision (fusion, culvert fit, merging, planning, visits)
from the answers an earlier mission's journal holds, without calling a model: to check a
change of the planner or the fusion against the same answers, or to reproduce a field run.
Proposals are matched to a frame by where it was captured (the nearest recorded frame, within
half a waypoint spacing); assessments by ROI id (the hypothesis's ``extra["roi_id"]``), else
by box and rationale. Only the primary answers are replayed: where the recorded primary
failed, the replay fails the same way and the mission falls back exactly as it did.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, TypeVar

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic
from culvert_vision.core.ports import (
    ASSESSMENT_LABELS,
    AssessmentResult,
    ProposalResult,
    RoiProposal,
    VlmFailure,
)
from culvert_vision.errors import BackendError
from culvert_vision.mission.records import AssessmentRecord, FrameRecord, ProposalRecord
from culvert_vision.runfolder import Entry, RunLayout, decode, event_field, read_journal

R = TypeVar("R")


def _decoded(run_dir: Path, contents: Any, type_: str, key: str, cls: type[R]) -> list[R]:
    """The records of ``type_`` events, decoded; events of another format (a run folder not
    written by ``inspect``, or damaged) are the user's to fix, named."""
    try:
        return [decode(cls, event_field(e, key)) for e in contents.of_type(type_)]
    except (TypeError, KeyError, ValueError, AttributeError) as exc:
        raise BackendError(
            f"--replay {run_dir}: its journal's {type_} events are not those of "
            f"culvert-vision inspect ({exc}); replay a run folder that inspect wrote"
        ) from None


class ReplayProposer:
    """Proposer protocol over the ``proposal`` events of ``run_dir/journal.jsonl``."""

    name = "replay"

    def __init__(self, run_dir: str | Path, *, max_dx_m: float | None = None) -> None:
        self.run_dir = Path(run_dir)
        contents = read_journal(RunLayout(self.run_dir).journal)
        self.warnings = list(contents.warnings)
        self._frames_x: dict[int, float] = {}
        for f in _decoded(self.run_dir, contents, Entry.OBSERVATION, "frame", FrameRecord):
            self._frames_x[f.waypoint] = f.x_m
        self._answers: dict[int, ProposalRecord] = {}
        for p in _decoded(self.run_dir, contents, Entry.PROPOSAL, "proposal", ProposalRecord):
            if p.role == "primary" and p.waypoint not in self._answers:
                self._answers[p.waypoint] = p
        if not self._answers:
            raise BackendError(
                f"--replay {self.run_dir}: its journal holds no recorded proposals to replay "
                "(the mission got no answer); replay a run that did, or run it anew"
            )
        xs = sorted(self._frames_x.values())
        spacing = min((b - a for a, b in itertools.pairwise(xs)), default=5.0)
        self.max_dx_m = max_dx_m if max_dx_m is not None else max(0.25, 0.5 * spacing)
        first = next(iter(self._answers.values()), None)
        self.model = None if first is None else first.model
        self.prompt = None if first is None else first.prompt

    def _waypoint_for(self, x_m: float) -> int | None:
        best = min(self._frames_x.items(), key=lambda kv: abs(kv[1] - x_m), default=None)
        if best is None or abs(best[1] - x_m) > self.max_dx_m:
            return None
        return best[0]

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        k = self._waypoint_for(frame.x_m)
        p = None if k is None else self._answers.get(k)
        if p is None:
            return ProposalResult(
                self.name,
                None,
                None,
                None,
                failure=VlmFailure(
                    "empty",
                    f"no recorded primary answer for a frame at x = {frame.x_m:.2f} m in "
                    f"{self.run_dir} (within {self.max_dx_m:.2f} m)",
                ),
            )
        failure = None
        if p.failure_kind is not None:
            failure = VlmFailure(p.failure_kind, p.failure_message or "")  # type: ignore[arg-type]
        rois = tuple(
            RoiProposal(
                h.box, h.rationale, h.follow_up_probability, h.confidence, h.label, h.warnings
            )
            for h in p.rois
        )
        return ProposalResult(
            self.name,
            p.model,
            p.prompt,
            p.box_format,
            rois,
            failure,
            p.raw,
            p.latency_s,
            {"replayed_from": str(self.run_dir), "backend": p.backend, "waypoint": k},
        )


class ReplayAssessor:
    """Assessor protocol over the ``assessment`` events of ``run_dir/journal.jsonl``."""

    name = "replay"

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        contents = read_journal(RunLayout(self.run_dir).journal)
        self.warnings = list(contents.warnings)
        self._by_id: dict[str, AssessmentRecord] = {}
        for a in _decoded(self.run_dir, contents, Entry.ASSESSMENT, "assessment", AssessmentRecord):
            if a.role == "primary" and a.roi_id not in self._by_id:
                self._by_id[a.roi_id] = a
        # ROI ids by hypothesis, for assessors asked without an id.
        self._by_hyp: dict[tuple[tuple[float, ...], str], str] = {}
        for e in contents.of_type(Entry.FUSION):
            for r in event_field(e, "rois") or []:
                h = r["hypothesis"]
                self._by_hyp[(tuple(round(float(v), 6) for v in h["box"]), h["rationale"])] = r[
                    "id"
                ]
        first = next(iter(self._by_id.values()), None)
        self.model = None if first is None else first.model
        self.prompt = None if first is None else first.prompt

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult:
        rid = hypothesis.extra.get("roi_id")
        if rid is None:
            rid = self._by_hyp.get(
                (tuple(round(float(v), 6) for v in hypothesis.box), hypothesis.rationale)
            )
        a = None if rid is None else self._by_id.get(str(rid))
        if a is None:
            return AssessmentResult(
                self.name,
                None,
                None,
                None,
                "",
                failure=VlmFailure(
                    "empty", f"no recorded primary assessment for ROI {rid} in {self.run_dir}"
                ),
            )
        failure = None
        if a.failure_kind is not None:
            failure = VlmFailure(a.failure_kind, a.failure_message or "")  # type: ignore[arg-type]
        label = a.label if a.label in ASSESSMENT_LABELS else None
        return AssessmentResult(
            self.name,
            a.model,
            a.prompt,
            label,
            a.description,
            failure,
            a.raw,
            a.latency_s,
            {"replayed_from": str(self.run_dir), "backend": a.backend, "roi_id": rid},
        )
