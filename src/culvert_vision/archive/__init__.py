"""The inspection archive: culverts, inspections, findings, images and defect tracks in a
database (SQLAlchemy 2 + Alembic; SQLite or PostgreSQL), imported from run folders.

Needs the ``[archive]`` extra. Modules: :mod:`.models` (tables), :mod:`.db` (opening,
migrations), :mod:`.store` (content-addressed blob store), :mod:`.importer` (run folder in),
:mod:`.tracks` (defect tracks across inspections), :mod:`.culverts` (registering culverts).
"""
