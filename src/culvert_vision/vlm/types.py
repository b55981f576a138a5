"""Moved to :mod:`culvert_vision.core.ports`; this name stays for existing importers."""

from culvert_vision.core.ports import (
    ASSESSMENT_LABELS,
    AssessmentLabel,
    AssessmentResult,
    Assessor,
    FailureKind,
    ProposalResult,
    Proposer,
    RoiProposal,
    VlmFailure,
)

__all__ = [
    "ASSESSMENT_LABELS",
    "AssessmentLabel",
    "AssessmentResult",
    "Assessor",
    "FailureKind",
    "ProposalResult",
    "Proposer",
    "RoiProposal",
    "VlmFailure",
]
