"""Shared fixtures: synthetic run folders (written once per session; small images)."""

from __future__ import annotations

from pathlib import Path

import pytest

from synthetic_runs import HOSTILE_RATIONALE, ErrorModel, write_synthetic_run


@pytest.fixture(scope="session")
def perfect_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_run(tmp_path_factory.mktemp("perfect") / "run", seed=3, n_defects=6)


@pytest.fixture(scope="session")
def noisy_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Misses, false alarms and a hostile rationale on finding 0."""
    return write_synthetic_run(
        tmp_path_factory.mktemp("noisy") / "run",
        seed=11,
        n_defects=6,
        errors=ErrorModel(miss_rate=0.3, false_alarm_rate=0.5),
        rationale_override={0: HOSTILE_RATIONALE},
        closeups_per_finding=2,
    )
