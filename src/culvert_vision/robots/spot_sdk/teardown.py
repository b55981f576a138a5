"""Teardown steps that say what failed.

Releasing a robot is best effort (a robot that stopped answering must not hold the mission
process), but a step that fails silently surfaces later as someone else's problem: a lease that
was not returned is the next operator's "lease held". Each step runs through :func:`run_step`,
which logs a failure with its cause and keeps it as a :class:`TeardownStep` for the journal.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class TeardownStep:
    """One release step: ``name`` (e.g. "return the body lease"), and ``error`` (the
    exception's type and text) when it failed, None when it succeeded."""

    name: str
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def describe(self) -> str:
        return self.name if self.ok else f"{self.name} failed: {self.error}"


def run_step(log: logging.Logger, name: str, fn: Callable[[], object]) -> TeardownStep:
    """Run ``fn``; a failure is logged at WARNING, named, and returned, never raised."""
    try:
        fn()
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        log.warning("teardown: %s failed (%s)", name, error)
        return TeardownStep(name, error)
    return TeardownStep(name)


def failures(steps: list[TeardownStep]) -> list[str]:
    """The failed steps, described, in order."""
    return [s.describe() for s in steps if not s.ok]
