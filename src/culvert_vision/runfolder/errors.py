"""What goes wrong reading a run folder, as user errors (exit code 2 in the CLI): the message
names the file and what to do."""

from __future__ import annotations

from culvert_vision.errors import UserError


class RunFolderError(UserError, ValueError):
    """A run folder's document is not of this format or cannot be decoded."""


class RunFolderNotFound(UserError, FileNotFoundError):
    """A run folder, or a file every run folder has, is not there."""
