"""The project's user errors: what a person running ``culvert-vision`` did wrong or must fix.

Only a :class:`UserError` becomes a one-line message and exit code 2 in the CLI; anything else
is a bug and keeps its traceback (exit code 1). Subclasses also derive from ``ValueError``
where library callers have always caught ``ValueError`` for them (a config typo, a bad option).

This module imports nothing, so every layer but ``geometry`` (which imports nothing of ours)
may raise these.
"""

from __future__ import annotations


class UserError(Exception):
    """A problem the user can fix; the message names the problem and the fix, in one line
    (or one line per problem)."""


class ConfigError(UserError, ValueError):
    """A configuration file or option is missing, unreadable or invalid. The message names the
    file, the key (dotted path) and what is allowed."""


class InputError(UserError, ValueError):
    """An input given on the command line is unusable (an image that is no image, a box
    outside the image, depth of the wrong size, a malformed flag value)."""


class BackendError(UserError, ValueError):
    """A backend name or its options are wrong; the message lists what is allowed."""


class VlmAnswerError(UserError):
    """A VLM's answer could not be used (refusal, garbage, a failed or rejected call), where a
    command has no fallback to take instead (``propose``, ``assess``)."""


class PreflightError(UserError):
    """A pre-flight check failed before the robot moved. ``check`` names the check."""

    def __init__(self, check: str, detail: str) -> None:
        super().__init__(f"pre-flight check '{check}' failed: {detail}")
        self.check = check
        self.detail = detail


class MissingExtraError(UserError, ImportError):
    """An optional part is not installed. The message names the extra and the command that
    installs it, both from a wheel and from a checkout (``-e``: only a clone has ``.``)."""

    def __init__(
        self, extra: str, what: str, missing: str | None = None, *, reason: str | None = None
    ) -> None:
        why = f" ({reason})" if reason else f" ({missing} is missing)" if missing else ""
        super().__init__(
            f"{what} needs the [{extra}] extra{why}: pip install 'culvert-vision[{extra}]' "
            f"(in a checkout: pip install -e '.[{extra}]')"
        )
        self.extra = extra
        self.missing = missing


def require_extra(extra: str, what: str, *modules: str) -> None:
    """Import ``modules`` (dotted names); the first that is missing raises
    :class:`MissingExtraError` naming ``extra``. ``what`` says what needs it ("the archive")."""
    import importlib

    for mod in modules:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            raise MissingExtraError(extra, what, getattr(exc, "name", None) or mod) from None


class ModelFileError(UserError, ValueError):
    """A learned model's file is missing, unreadable, not a model of ours, or of features the
    code does not compute. The message names the file and how to get a good one."""


#: Exit codes of every ``culvert-vision`` command (README "Exit codes").
EXIT_OK = 0
EXIT_BUG = 1  # an unexpected error: a bug, with its traceback
EXIT_USER_ERROR = 2  # a UserError: configuration, input, pre-flight, a VLM answer
EXIT_INTERRUPTED = 3  # a mission stopped before its end (fault, cancel); resumable

__all__ = [
    "EXIT_BUG",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_USER_ERROR",
    "BackendError",
    "ConfigError",
    "InputError",
    "MissingExtraError",
    "ModelFileError",
    "PreflightError",
    "UserError",
    "VlmAnswerError",
    "require_extra",
]
