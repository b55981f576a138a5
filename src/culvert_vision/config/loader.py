"""Load YAML into pydantic models with errors a user can act on."""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from culvert_vision.errors import ConfigError

M = TypeVar("M", bound=BaseModel)

__all__ = [
    "ConfigError",
    "did_you_mean",
    "format_validation_error",
    "load_model",
    "packaged_config_path",
    "read_yaml",
    "validate",
]


def did_you_mean(name: str, choices: Any) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices`` to a mistyped ``name``, or ''."""
    hint = difflib.get_close_matches(str(name), [str(c) for c in choices], n=1)
    return f" (did you mean '{hint[0]}'?)" if hint else ""


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """Field names allowed at ``loc`` (the parent of an offending key), best effort."""
    cur: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(cur, "model_fields", None)
        if not fields or part not in fields:
            return []
        ann = fields[part].annotation
        args = getattr(ann, "__args__", None)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            cur = ann
        elif args:
            nested = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
            if not nested:
                return []
            cur = nested[0]
        else:
            return []
    fields = getattr(cur, "model_fields", None)
    return sorted(fields) if fields else []


def format_validation_error(err: ValidationError, model: type[BaseModel], source: str) -> str:
    """One line per problem: ``source: key.path: what is wrong (allowed: ...)``."""
    lines = []
    for e in err.errors():
        loc = tuple(e["loc"])
        key = ".".join(str(p) for p in loc) or "(top level)"
        if e["type"] == "extra_forbidden":
            allowed = _allowed_keys(model, loc[:-1])
            msg = f"unknown key '{loc[-1]}'{did_you_mean(str(loc[-1]), allowed)}"
            if allowed:
                msg += f"; allowed keys: {', '.join(allowed)}"
        else:
            msg = e["msg"]
            if "input" in e and e["type"] != "missing":
                msg += f" (got {e['input']!r})"
        lines.append(f"{source}: {key}: {msg}")
    return "\n".join(lines)


def read_yaml(path: Path) -> Any:
    """Parse a YAML file; a missing file, a folder, a binary file or a syntax error raises
    :class:`ConfigError` (one line, naming the file and where)."""
    return parse_yaml(read_yaml_text(path), str(path))


def read_yaml_text(path: Path) -> str:
    """The text of a YAML file (the errors of :func:`read_yaml`, before parsing)."""
    from culvert_vision.config.inputs import read_text

    return read_text(path, "YAML file", ConfigError, kind="YAML")


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML ``text`` read from ``source``; a syntax error raises :class:`ConfigError`."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{source}: not valid YAML{where}: {problem}") from None


def validate(data: Any, model: type[M], source: str) -> M:
    """Validate parsed data against ``model``; errors become :class:`ConfigError`."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a mapping at the top level, got {type(data).__name__}"
        )
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, model, source)) from None


def load_model(path: str | Path, model: type[M]) -> M:
    """Load ``path`` (YAML) into ``model``."""
    p = Path(path)
    return validate(read_yaml(p), model, str(p))


def packaged_config_path(*parts: str) -> Path:
    """Path of a config file shipped inside the package (``culvert_vision/configs/...``)."""
    return Path(str(resources.files("culvert_vision").joinpath("configs", *parts)))
