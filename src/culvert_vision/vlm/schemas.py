"""Answer schemas (pydantic) and their export as *strict* JSON schemas for structured outputs.

Strict means what the OpenAI API's ``strict: true`` accepts: the root is an object, every
object lists all its properties as required and sets ``additionalProperties: false``, and no
numeric bounds or length limits appear (servers reject or ignore them). Bounds are checked in
code by the parser instead, where a violation becomes a recorded repair, not a lost answer.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict

from culvert_vision.core.defects import ANSWER_KINDS
from culvert_vision.core.kinds import Observation
from culvert_vision.core.ports import AssessmentLabel


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PaperRoi(_Strict):
    """One item of the paper's answer: box on a 0-100 scale."""

    reason: str
    probability: float
    bbox: list[float]  # [x_min, y_min, x_max, y_max], 0-100


class PaperProposalAnswer(_Strict):
    """The paper's JSON array, wrapped in an object for servers that need a root object."""

    rois: list[PaperRoi]


class RoiAnswer(_Strict):
    """One item of ``proposal-v1``: box normalised 0-1, plus the model's own confidence."""

    reason: str
    probability: float
    confidence: float
    bbox: list[float]  # [x_min, y_min, x_max, y_max], 0-1


class ProposalAnswer(_Strict):
    rois: list[RoiAnswer]


class AssessmentAnswer(_Strict):
    """``assessment-v1``: the original hypothesis, a label and a one-line description."""

    rationale: str
    label: AssessmentLabel
    description: str


#: The v2 answers' ``kind``: the defect vocabulary of ``core.defects`` and "other", built from
#: that table (mypy sees a str; pydantic and the strict schema see the enum); the observations
#: that decide a state are ``core.kinds.Observation``.
if TYPE_CHECKING:
    DefectKindV2 = str
else:
    DefectKindV2 = Literal[ANSWER_KINDS]
ObservationV2 = Observation


class RoiAnswerV2(_Strict):
    """One item of ``proposal-v2``: ``proposal-v1`` plus the kind from the vocabulary."""

    reason: str
    probability: float
    confidence: float
    bbox: list[float]
    kind: DefectKindV2


class ProposalAnswerV2(_Strict):
    rois: list[RoiAnswerV2]


class AssessmentAnswerV2(_Strict):
    """``assessment-v2``: ``assessment-v1`` plus the defect's kind from the closed vocabulary
    and the observations that decide its condition state (empty when none applies)."""

    rationale: str
    label: AssessmentLabel
    description: str
    kind: DefectKindV2
    observations: list[ObservationV2]


ANSWER_MODELS: dict[str, type[BaseModel]] = {
    "paper-proposal": PaperProposalAnswer,
    "proposal-v1": ProposalAnswer,
    "assessment-v1": AssessmentAnswer,
    "proposal-v2": ProposalAnswerV2,
    "assessment-v2": AssessmentAnswerV2,
}


_BOUND_KEYS = frozenset(
    {
        "minimum",
        "maximum",
        "exclusiveMinimum",
        "exclusiveMaximum",
        "multipleOf",
        "minItems",
        "maxItems",
        "minLength",
        "maxLength",
        "pattern",
        "format",
        "default",
    }
)


def _strictify(node: Any) -> Any:
    if isinstance(node, dict):
        out = {k: _strictify(v) for k, v in node.items() if k not in _BOUND_KEYS and k != "title"}
        if out.get("type") == "object" or "properties" in out:
            props = out.get("properties", {})
            out["type"] = "object"
            out["required"] = list(props)
            out["additionalProperties"] = False
        return out
    if isinstance(node, list):
        return [_strictify(v) for v in node]
    return node


def strict_json_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The strict JSON schema of ``model`` (a root object; see the module docstring)."""
    schema = _strictify(copy.deepcopy(model.model_json_schema()))
    if schema.get("type") != "object":
        raise ValueError(f"{model.__name__}: a strict schema needs an object at the root")
    return dict(schema)


def answer_schema(answer: str) -> tuple[str, dict[str, Any]]:
    """(schema name, strict JSON schema) of an answer kind named in a prompt file."""
    try:
        model = ANSWER_MODELS[answer]
    except KeyError:
        raise ValueError(
            f"unknown answer schema '{answer}'; known: {', '.join(ANSWER_MODELS)}"
        ) from None
    return answer.replace("-", "_"), strict_json_schema(model)


__all__ = [
    "ANSWER_MODELS",
    "AssessmentAnswer",
    "AssessmentAnswerV2",
    "PaperProposalAnswer",
    "PaperRoi",
    "ProposalAnswer",
    "ProposalAnswerV2",
    "RoiAnswer",
    "RoiAnswerV2",
    "answer_schema",
    "strict_json_schema",
]
