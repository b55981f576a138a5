"""Alembic environment: the engine comes from culvert_vision.archive.db (no alembic.ini)."""

from __future__ import annotations

from alembic import context

from culvert_vision.archive.models import Base

config = context.config
engine = config.attributes["engine"]

with engine.connect() as connection:
    sqlite = connection.dialect.name == "sqlite"
    if sqlite:
        # A batch migration copies and drops tables; with foreign keys on, dropping a parent
        # would cascade-delete its children (SQLite's documented procedure turns them off).
        # Outside any transaction (there it would be a no-op): on the driver's connection.
        connection.connection.driver_connection.execute("PRAGMA foreign_keys=OFF")
    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        # SQLite cannot ALTER most things: Alembic's batch mode copies the table instead.
        render_as_batch=sqlite,
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()
    connection.commit()
    if sqlite:
        raw = connection.connection.driver_connection
        bad = raw.execute("PRAGMA foreign_key_check").fetchall()
        raw.execute("PRAGMA foreign_keys=ON")
        if bad:
            raise RuntimeError(f"migration left rows breaking foreign keys: {bad[:5]}")
