"""Versioned prompt files (YAML beside this module): the prompt's name is recorded with every
answer, so a result can always be traced to the exact words that produced it.

Shipped: ``proposal-paper`` (the paper's contract: JSON array, boxes 0-100), ``proposal-v1``
(ours: strict schema, boxes 0-1, a separate confidence), ``assessment-v1``, and the v2 pair
(``proposal-v2``, ``assessment-v2``) whose answers also name the defect kind from the closed
vocabulary and the observations that decide a condition state. A path to a YAML
file of the same shape works wherever a name does.

A line holding ``{{defect_kinds}}`` gets the answer enum of the defect vocabulary
(``core.defects``) in its place when the file is loaded, wrapped like the rest of the file, so
a kind added to the vocabulary reaches every prompt. The hash is of the text so filled: with
the vocabulary unchanged it is the hash of the file as it was written out by hand before.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict

from culvert_vision.config.loader import ConfigError, parse_yaml, read_yaml_text, validate
from culvert_vision.core.defects import kind_enum_text

PromptKind = Literal["proposal", "assessment"]
DEFAULT_PROPOSAL_PROMPT = "proposal-v1"
DEFAULT_ASSESSMENT_PROMPT = "assessment-v1"


class PromptFile(BaseModel):
    """What a prompt file holds."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    kind: PromptKind
    answer: Literal[  # which answer schema
        "paper-proposal", "proposal-v1", "assessment-v1", "proposal-v2", "assessment-v2"
    ]
    structured: bool = True  # send the strict JSON schema to servers that accept one
    box_scale: Literal["normalized", "percent"] = "normalized"  # what the prompt asks for
    system: str
    user: str


@dataclass(frozen=True)
class Prompt:
    """A loaded prompt; ``sha256`` identifies its exact text."""

    spec: PromptFile
    source: str
    sha256: str

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def kind(self) -> PromptKind:
        return self.spec.kind

    def render(self, **values: Any) -> tuple[str, str]:
        """(system, user) text with ``$name`` placeholders filled (missing ones left as is)."""
        vals = {k: str(v) for k, v in values.items()}
        return (
            Template(self.spec.system).safe_substitute(vals).strip(),
            Template(self.spec.user).safe_substitute(vals).strip(),
        )


def _packaged() -> Any:
    return resources.files("culvert_vision.vlm.prompts")


def list_prompts() -> list[str]:
    """Names of the shipped prompts."""
    return sorted(
        p.name[: -len(".yaml")] for p in _packaged().iterdir() if p.name.endswith(".yaml")
    )


KIND_TOKEN = "{{defect_kinds}}"


def fill_kinds(text: str) -> str:
    """``text`` with each line's ``{{defect_kinds}}`` replaced by the vocabulary's answer enum
    (the text before the token starts the first line, the text after it ends the last)."""
    if KIND_TOKEN not in text:
        return text
    lines = []
    for line in text.split("\n"):
        if KIND_TOKEN in line:
            before, after = line.split(KIND_TOKEN, 1)
            line = kind_enum_text(before, after)
        lines.append(line)
    return "\n".join(lines)


def load_prompt(name_or_path: str | Path, kind: PromptKind | None = None) -> Prompt:
    """A shipped prompt by name, or a prompt file by path. Raises :class:`ConfigError` naming
    the shipped prompts when the name is unknown, or when ``kind`` does not match."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        spec = validate(parse_yaml(fill_kinds(read_yaml_text(p)), str(p)), PromptFile, str(p))
        # hashed as read before the token existed (universal newlines, a BOM kept)
        text = fill_kinds(p.read_text(encoding="utf-8"))
        source = str(p)
    else:
        res = _packaged() / f"{name_or_path}.yaml"
        if not res.is_file():
            raise ConfigError(
                f"unknown prompt '{name_or_path}'; shipped prompts: {', '.join(list_prompts())} "
                "(or give the path of a .yaml prompt file)"
            )
        text = fill_kinds(res.read_text(encoding="utf-8"))
        source = f"culvert_vision/vlm/prompts/{name_or_path}.yaml"
        spec = validate(parse_yaml(text, source), PromptFile, f"prompt {name_or_path}")
    if kind is not None and spec.kind != kind:
        raise ConfigError(
            f"prompt '{spec.name}' is a {spec.kind} prompt; a {kind} prompt is needed here"
        )
    return Prompt(spec=spec, source=source, sha256=hashlib.sha256(text.encode()).hexdigest())


__all__ = [
    "DEFAULT_ASSESSMENT_PROMPT",
    "DEFAULT_PROPOSAL_PROMPT",
    "Prompt",
    "PromptFile",
    "list_prompts",
    "load_prompt",
]
