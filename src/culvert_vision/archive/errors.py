"""The archive's user errors."""

from __future__ import annotations

from culvert_vision.errors import UserError


class ArchiveError(UserError, ValueError):
    """An archive operation was refused (not an archive, a changed run, an unknown culvert); the
    message names the problem and the fix, and nothing was written."""
