"""The archive's user errors."""

from __future__ import annotations

from culvert_vision.errors import UserError


class ArchiveError(UserError, ValueError):
    """An archive operation was refused (not an archive, a changed run, an unknown culvert); the
    message names the problem and the fix, and nothing was written."""


class NotFound(ArchiveError):
    """The culvert, inspection, review, user or token asked for does not exist (the web app
    answers 404; only this type does, so a mistyped key in our code is no "not found")."""


class Forbidden(ArchiveError):
    """The signed-in user may not do this (answered with 403)."""


class Conflict(ArchiveError):
    """What a change was made from changed in the meantime (a review edited elsewhere since
    the version the edit names): answered with 409; nothing was written."""


class DamagedBlob(ArchiveError):
    """A blob in the store does not read back as its row says (damaged on disk): it is not
    handed out (the web app answers 500 naming it and the fix)."""
