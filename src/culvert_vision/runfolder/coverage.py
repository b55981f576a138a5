"""``coverage.json``: which parts of the wall each camera saw, at what resolution.

Written once at the end of a mission (``mission.coverage`` builds it), read by the report::

    {"schema": "culvert-vision/coverage/1",
     "grid": {"x0_m", "cell_x_m", "nx", "n_around"},   cells along x, then around from the
                                                        crown (clockwise looking along +x)
     "under_water": [bool] * n_around,                  cells left out of the shares
     "thresholds_mm": [...],
     "cameras": {"camera1": {"best_mm": [[mm or null] * n_around] * nx,
                             "shares": {"0.3": share, ..., "any": share}, "images": n},
                 "camera2": {...}}}

``best_mm`` is the finest resolution (mm of wall per pixel) any image of that camera reached in
the cell, null where none saw it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from culvert_vision.runfolder.atomic import atomic_write_bytes, json_bytes
from culvert_vision.runfolder.errors import RunFolderError
from culvert_vision.runfolder.layout import COVERAGE_JSON, COVERAGE_SCHEMA


def write_coverage(run_dir: Path, doc: dict[str, Any]) -> Path:
    """Write ``coverage.json`` atomically (the document must carry the coverage schema id)."""
    if doc.get("schema") != COVERAGE_SCHEMA:
        raise ValueError(f"a coverage document has schema {COVERAGE_SCHEMA!r}")
    path = Path(run_dir) / COVERAGE_JSON
    atomic_write_bytes(path, json_bytes(doc))
    return path


def read_coverage(run_dir: Path) -> dict[str, Any] | None:
    """The run's coverage document, None when the run has none (older runs); a malformed one
    raises :class:`RunFolderError` naming the problem."""
    path = Path(run_dir) / COVERAGE_JSON
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise RunFolderError(f"{path}: not readable JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != COVERAGE_SCHEMA:
        raise RunFolderError(f"{path}: not a {COVERAGE_SCHEMA} document")
    g = doc.get("grid") or {}
    try:
        nx, na = int(g["nx"]), int(g["n_around"])
        float(g["x0_m"]), float(g["cell_x_m"])
        for name, cam in doc["cameras"].items():
            rows = cam["best_mm"]
            if len(rows) != nx or any(len(r) != na for r in rows):
                raise ValueError(f"cameras.{name}.best_mm is not {nx} x {na}")
    except (KeyError, TypeError, ValueError) as exc:
        raise RunFolderError(f"{path}: {exc}") from None
    return doc


def grid_value(v: float) -> float | None:
    """A cell's resolution for JSON: mm rounded to 0.01, null where never seen."""
    return round(float(v), 2) if math.isfinite(v) else None
