"""Alembic migrations of the archive, run from :func:`culvert_vision.archive.db.upgrade`."""
