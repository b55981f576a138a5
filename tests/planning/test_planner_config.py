"""Planner settings: the shipped YAML, validation errors a user can act on."""

from __future__ import annotations

from pathlib import Path

import pytest

from culvert_vision.config import ConfigError
from culvert_vision.planning import PlannerConfig, load_planner_config


def test_shipped_yaml_is_the_documented_default() -> None:
    # The YAML is what users read: the code's defaults must say the same.
    assert load_planner_config() == PlannerConfig()


def test_unknown_key_names_the_allowed_ones(tmp_path: Path) -> None:
    p = tmp_path / "planner.yaml"
    p.write_text("weights:\n  coverag: 3\n")
    with pytest.raises(ConfigError) as err:
        load_planner_config(p)
    msg = str(err.value)
    assert "weights.coverag" in msg and "did you mean 'coverage'" in msg


def test_standoff_outside_the_range_bounds_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "planner.yaml"
    p.write_text("standoff_m: 2.0\n")
    with pytest.raises(ConfigError, match="standoff_m"):
        load_planner_config(p)


def test_settings_report_the_issue_fields() -> None:
    s = PlannerConfig().settings()
    for key in ("standoff_m", "target_area_fraction", "margin_fraction", "weights", "grid"):
        assert key in s
