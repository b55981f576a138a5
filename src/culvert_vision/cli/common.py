"""Helpers shared by the CLI modules: JSON output and turning known errors into clean exits."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape


def to_jsonable(obj: Any) -> Any:
    """numpy arrays and scalars to lists and numbers, recursively; NaN becomes None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return None if not np.isfinite(f) else f
    return obj


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(to_jsonable(obj), indent=2) + "\n")


def console() -> Console:
    return Console(stderr=False, highlight=False, emoji=False)


def print_error(message: str) -> None:
    """One red ``error:`` message on stderr."""
    # The message is data (it may hold "[...]"), so escape it from rich's markup; soft wrap:
    # the terminal folds it, and a path in it copies whole (no newline inserted mid-path).
    Console(stderr=True, emoji=False).print(
        f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True
    )


def print_warning(message: str) -> None:
    """One yellow ``warning:`` message on stderr."""
    Console(stderr=True, emoji=False).print(
        f"[bold yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True
    )


def warn_if_damaged(*run_dirs: Path) -> None:
    """A console warning for each run folder that fails its integrity check (a cut journal,
    a lost mission_end, files changed since the mission): what is made of it (a report, an
    evaluation, a history, an export) may then be short of what was flown."""
    from culvert_vision.runfolder import check_run_folder

    for d in run_dirs:
        if Path(d).is_dir():
            state = check_run_folder(d)
            if not state.ok:
                print_warning(state.message() + "; what is made of it now may be incomplete")


@contextmanager
def user_errors(*types: type[BaseException]) -> Iterator[None]:
    """A :class:`~culvert_vision.errors.UserError` becomes one red message and exit code 2;
    anything else keeps its traceback (exit code 1: a bug). ``types`` adds errors that are the
    user's at this command but come from a layer that cannot raise ``UserError`` (``geometry``
    imports nothing of ours: ``CulvertFitError`` of ``fit-culvert``)."""
    from culvert_vision.errors import EXIT_USER_ERROR, UserError

    known: tuple[type[BaseException], ...] = (UserError, *types)
    try:
        yield
    except known as exc:
        print_error(str(exc))
        raise typer.Exit(EXIT_USER_ERROR) from None


Command = Callable[..., Any]

# -- options shared by the mission commands (inspect, demo, ros2 ...) --------------------------
VlmOption: Any = typer.Option(
    "offline", "--vlm", help="Backend: offline, sim-oracle, openai, openai-compatible, replay."
)
ModelOption: Any = typer.Option(None, "--model", help="VLM model name (openai: gpt-5).")
BaseUrlOption: Any = typer.Option(None, "--base-url", help="Server of an OpenAI-compatible VLM.")
ProposalPromptOption: Any = typer.Option(
    None,
    "--proposal-prompt",
    help="Proposal prompt: a versioned name (proposal-v1, proposal-paper) or a YAML path.",
)
AssessmentPromptOption: Any = typer.Option(
    None, "--assessment-prompt", help="Assessment prompt: a name (assessment-v1) or a YAML path."
)
RigOption: Any = typer.Option(None, "--rig", help="Rig YAML (default: the shipped Spot rig).")
RobotOption: Any = typer.Option(
    None, "--robot", help="Robot profile: a name in configs/robots/ (default: sim) or a YAML."
)
OutOption: Any = typer.Option(Path("runs"), "--out", help="Folder for run folders.")
CrackModelOption: Any = typer.Option(
    None,
    "--crack-model",
    help="ONNX crack model that measures cracks (default: the shipped one; 'ridge': the "
    "ridge filter).",
)


def path_str(p: Path | None) -> str | None:
    return None if p is None else str(p)


def vlm_launch(
    vlm: str,
    model: str | None,
    base_url: str | None,
    proposal_prompt: str | None,
    assessment_prompt: str | None,
) -> dict[str, Any]:
    """The fields of the launch options' ``VlmOptions`` from the shared options above."""
    return {
        "backend": vlm,
        "model": model,
        "base_url": base_url,
        "proposal_prompt": proposal_prompt,
        "assessment_prompt": assessment_prompt,
    }
