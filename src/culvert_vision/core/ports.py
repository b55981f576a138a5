"""The ports of the mission: what proposers and assessors are and return, and what a
pre-flight check answers. Plain data and protocols shared by the VLM backends, the offline
proposer, the simulator's oracle, the mission and the report; no I/O."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic

AssessmentLabel = Literal["Confirmed", "Partially Confirmed", "Not Confirmed"]
ASSESSMENT_LABELS: tuple[AssessmentLabel, ...] = (
    "Confirmed",
    "Partially Confirmed",
    "Not Confirmed",
)

FailureKind = Literal[
    "timeout",
    "connection",
    "rate_limit",
    "server",
    "refusal",
    "truncated",
    "unparseable",
    "schema",
    "auth",
    "empty",
    "other",
]


@dataclass(frozen=True)
class RoiProposal:
    """One region of interest in a camera-1 frame.

    ``box`` is [x_min, y_min, x_max, y_max] normalised to [0, 1], x first, whatever the model's
    native format. ``follow_up_probability`` values sum to 1 over one frame; ``confidence``
    is the model's own belief that something is there (None when the model gave none).
    ``warnings`` records every repair applied while parsing.
    """

    box: tuple[float, float, float, float]
    rationale: str
    follow_up_probability: float
    confidence: float | None = None
    label: str | None = None
    warnings: tuple[str, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class VlmFailure:
    """A recorded, typed failure: what kind, and a message that names the fix where known."""

    kind: FailureKind
    message: str


@dataclass(frozen=True)
class ProposalResult:
    """A proposer's answer for one frame: ROIs or a failure, and the provenance of both."""

    backend: str
    model: str | None
    prompt: str | None
    box_format: str | None
    rois: tuple[RoiProposal, ...] = ()
    failure: VlmFailure | None = None
    raw: str | None = None  # the model's raw answer text, for the journal and replay
    latency_s: float = 0.0  # time the call took (simulated backends report a modelled latency)
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return self.failure is None


@dataclass(frozen=True)
class AssessmentResult:
    """The VLM's verdict on a hypothesis after re-imaging."""

    backend: str
    model: str | None
    prompt: str | None
    label: AssessmentLabel | None
    description: str
    failure: VlmFailure | None = None
    raw: str | None = None
    latency_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return self.failure is None and self.label is not None


class Proposer(Protocol):
    """Turns a camera-1 observation into ROI proposals. Never raises for a bad answer: the
    failure is returned, typed, in the result."""

    name: str

    def propose(self, frame: Camera1Frame) -> ProposalResult: ...


@runtime_checkable
class TwoViewProposer(Protocol):
    """A proposer that also weighs the previous waypoint's frame (evidence that agrees across
    two views counts more). The mission passes that frame from the run folder, so a resumed
    mission proposes exactly what an uninterrupted one did. ``uses_previous_frame`` is what
    tells it apart from a plain :class:`Proposer` at run time."""

    name: str
    uses_previous_frame: Literal[True]

    def propose(
        self, frame: Camera1Frame, previous: Camera1Frame | None = None
    ) -> ProposalResult: ...


class Assessor(Protocol):
    """Confirms or rejects a hypothesis from its close-ups (and the original frame); a tiled
    ROI's assessor gets all its tiles and their ``mosaic`` registered on the wall."""

    name: str

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult: ...


@dataclass(frozen=True)
class CheckResult:
    """One pre-flight check's answer: ``name`` (e.g. ``vlm.proposer``, ``device.base``),
    whether it can work, and a one-line ``detail`` naming the fix when it cannot."""

    name: str
    ok: bool
    detail: str = ""


class Preflightable(Protocol):
    """Anything the pre-flight step can ask (devices, proposers, assessors): an optional
    method; a backend without it is taken as ready. It must not move the robot."""

    def preflight(self) -> list[CheckResult]: ...
