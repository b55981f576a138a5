"""A short run of the load benchmark (``benchmarks/archive_load.py``): robots pushing and
reviewers reviewing at once against ``archive serve --workers 2`` on SQLite and PostgreSQL:
no 5xx, every acknowledged push and review in the database, ``archive check`` consistent."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "archive_load.py"


@pytest.fixture(scope="module")
def bench() -> Iterator[ModuleType]:
    spec = importlib.util.spec_from_file_location("bench_archive_load", BENCH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_archive_load"] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop("bench_archive_load", None)


@pytest.mark.slow
def test_a_short_load_loses_no_acknowledged_write(
    bench: ModuleType, db_url: str, tmp_path: Path
) -> None:
    runs = bench.write_runs(tmp_path / "runs", robots=2, per_robot=3)
    fig = bench.run_load(
        db_url,
        tmp_path / "store",
        runs,
        workers=2,
        duration_s=4.0,
        reviewers=3,
        think_s=0.2,
        robot_pause_s=0.0,
    )
    assert fig["five_xx"] == 0 and fig["errors"] == 0, fig["error_samples"]
    assert fig["pushes_acknowledged"] >= 1 and fig["reviews_acknowledged"] >= 1, fig
    assert fig["lost_writes"] == [] and fig["check_ok"], fig
    assert "GET /culverts/{id}" in fig["routes"] and "POST /api/push/{id}/commit" in fig["routes"]
