"""Condition states, PACP codes and ratings from measurements: the thresholds as configured
(AASHTO MBEI 1130 crack widths, 1080 spalls), ranges for figures below resolution, the PACP
quick rating, element quantities in m and ft, and the rules of the suggested ratings."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from culvert_vision.condition.coding import code_finding, summarise
from culvert_vision.condition.config import ConditionConfig, load_condition_config
from culvert_vision.condition.measure import Measurement
from culvert_vision.condition.states import (
    M_PER_FT,
    StatedInterval,
    condition_state,
    element_quantities,
    quick_rating,
    rating_facts,
    suggest_rating,
)
from culvert_vision.condition.vocabulary import KINDS, OBSERVATIONS
from culvert_vision.config.loader import ConfigError


@pytest.fixture(scope="module")
def cfg() -> ConditionConfig:
    return load_condition_config()


@pytest.mark.parametrize(
    ("width", "cs"), [(0.1, 1), (0.3, 1), (0.31, 2), (1.3, 2), (1.31, 3), (4.0, 3)]
)
def test_rc_crack_width_thresholds(cfg: ConditionConfig, width: float, cs: int) -> None:
    rule = cfg.kinds["cracking"].state
    assert rule is not None
    st = condition_state(rule, {"width_mm": width})
    assert st.cs == cs and st.cs_range == (cs, cs)
    assert f"CS{cs}" in st.rule


def test_a_width_below_resolution_gives_the_range_it_allows(cfg: ConditionConfig) -> None:
    rule = cfg.kinds["cracking"].state
    assert rule is not None
    # < 0.42 mm: 0-0.3 is CS1, 0.3-0.42 CS2; reported as CS2 (conservative), range CS1-2.
    st = condition_state(rule, {}, {"width_mm": 0.42})
    assert st.cs == 2 and st.cs_range == (1, 2)
    # A bound under the CS1 limit decides CS1 outright.
    assert condition_state(rule, {}, {"width_mm": 0.25}).cs_range == (1, 1)


def test_spall_by_depth_or_diameter_and_observations_raise(cfg: ConditionConfig) -> None:
    rule = cfg.kinds["spalling"].state
    assert rule is not None
    assert condition_state(rule, {"depth_mm": 20, "across_mm": 120}).cs == 2
    assert condition_state(rule, {"depth_mm": 30, "across_mm": 120}).cs == 3
    assert condition_state(rule, {"across_mm": 200}).cs == 3
    assert condition_state(rule, {"across_mm": 100}, observations=["rebar_visible"]).cs == 3
    assert condition_state(rule, {}).cs == rule.default


def test_pacp_quick_rating() -> None:
    assert quick_rating([]) == "0000"
    assert quick_rating([3]) == "3100"
    assert quick_rating([5, 4, 5, 3, 4, 4]) == "5243"
    assert quick_rating([2] * 12 + [1]) == "2C11"  # 12 counts as C (10 = A)


def test_crack_code_follows_orientation_and_width(cfg: ConditionConfig) -> None:
    def code(orientation: str, width: float) -> str | None:
        m = Measurement("crack", 0.28, True, width_mm=width, orientation=orientation)
        c = code_finding(
            cfg, finding_id="F", label="Confirmed", kind="cracking", kind_source="v2",
            material="concrete", measurement=m, x_m=3.0,
        )  # fmt: skip
        return c.pacp

    assert code("longitudinal", 0.5) == "CL"
    assert code("circumferential", 0.5) == "CC"
    assert code("multiple", 0.5) == "CM"
    assert code("longitudinal", 2.0) == "FL"  # open wider than 1.3 mm: a fracture


def test_not_confirmed_and_unknown_kinds_are_not_coded(cfg: ConditionConfig) -> None:
    c = code_finding(
        cfg, finding_id="F", label="Not Confirmed", kind="cracking", kind_source="text",
        material="concrete", measurement=None,
    )  # fmt: skip
    assert c.pacp is None and c.cs is None and not c.counted
    c = code_finding(
        cfg, finding_id="F", label="Confirmed", kind=None, kind_source="none",
        material="concrete", measurement=None,
    )  # fmt: skip
    assert c.pacp is None and "outside the vocabulary" in c.notes[0]


def test_element_quantities_take_the_worst_state_per_metre(cfg: ConditionConfig) -> None:
    sections = [(0.0, 10.0, "corrugated_metal"), (10.0, 30.0, "concrete")]
    iv = [
        StatedInterval(2.0, 3.0, 2, 1000),
        StatedInterval(2.5, 4.0, 3, 1000),  # overlaps: 2.5-3.0 counts as CS3 once
        StatedInterval(12.0, 12.0, 3, 1130),  # a crack across the barrel: one step
    ]
    q = {e.element: e for e in element_quantities(sections, iv, cfg)}
    steel, rc = q[240], q[241]
    assert steel.total_m == pytest.approx(10.0)
    assert steel.cs_m == pytest.approx((8.0, 0.5, 1.5, 0.0), abs=0.011)
    assert steel.cs_ft[2] == pytest.approx(1.5 / M_PER_FT, abs=0.05)
    assert rc.cs_m[2] == pytest.approx(0.01, abs=1e-9) and sum(rc.cs_m) == pytest.approx(20.0)


def test_suggested_ratings_name_their_rule(cfg: ConditionConfig) -> None:
    sections = [(0.0, 20.0, "concrete")]
    facts = rating_facts(element_quantities(sections, [], cfg))
    nbi = suggest_rating("NBI", cfg.nbi_rules, facts)
    assert nbi.rating == 8 and "no defects beyond CS1" in nbi.rule
    one_cs3 = rating_facts(element_quantities(sections, [StatedInterval(5, 5.5, 3)], cfg))
    assert suggest_rating("NBI", cfg.nbi_rules, one_cs3).rating == 5
    wide_cs3 = rating_facts(element_quantities(sections, [StatedInterval(5, 9, 3)], cfg))
    assert suggest_rating("NBI", cfg.nbi_rules, wide_cs3).rating == 4
    cs4 = rating_facts(element_quantities(sections, [StatedInterval(5, 5.2, 4)], cfg))
    assert suggest_rating("NBI", cfg.nbi_rules, cs4).rating == 3
    assert suggest_rating("NYSDOT", cfg.nysdot_rules, cs4).rating == 3
    assert nbi.to_json()["suggestion"] is True


def test_summary_quick_ratings_split_structural_and_om(cfg: ConditionConfig) -> None:
    crack = code_finding(
        cfg, finding_id="A", label="Confirmed", kind="cracking", kind_source="v2",
        material="concrete", measurement=Measurement("crack", 0.28, True, width_mm=2.0),
        x_m=5.0, x_range_m=(4.9, 5.1),
    )  # fmt: skip
    debris = code_finding(
        cfg, finding_id="B", label="Confirmed", kind="debris_invert", kind_source="text",
        material="concrete", measurement=None, x_m=7.0, x_range_m=(6.5, 7.5),
    )  # fmt: skip
    s = summarise(cfg, [crack, debris], [(0.0, 20.0, "concrete")])
    assert crack.structural and not debris.structural and debris.cs is None
    assert s.quick_rating_structural == "3100" and s.quick_rating_om == "2100"
    assert s.elements[0].cs_m[2] == pytest.approx(0.2, abs=0.011)


def test_an_agency_config_with_a_typo_names_the_key(tmp_path: Path) -> None:
    data = yaml.safe_load(
        (Path(load_condition_config.__code__.co_filename).parents[1] / "configs" / "condition"
         / "aashto-mbei-2019.yaml").read_text()
    )  # fmt: skip
    data["kinds"]["cracking"]["state"]["limts"] = data["kinds"]["cracking"]["state"].pop("limits")
    p = tmp_path / "agency.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="limts"):
        load_condition_config(p)
    # The same file without the typo, with the agency's own crack limit, loads and applies.
    data["kinds"]["cracking"]["state"]["limits"] = {"width_mm": [0.2, 1.0, float("inf")]}
    data["kinds"]["cracking"]["state"].pop("limts")
    p.write_text(yaml.safe_dump(data))
    rule = load_condition_config(p).kinds["cracking"].state
    assert rule is not None and condition_state(rule, {"width_mm": 0.25}).cs == 2


def test_vocabularies_agree_across_layers() -> None:
    from typing import get_args

    from culvert_vision.sim.scene import DEFECT_KINDS, Observation
    from culvert_vision.vlm.schemas import DefectKindV2, ObservationV2

    assert set(get_args(DefectKindV2)) == {*KINDS, "other"}
    assert set(get_args(ObservationV2)) == set(OBSERVATIONS) == set(get_args(Observation))
    assert set(DEFECT_KINDS) <= set(KINDS)
    cfg = load_condition_config()
    assert set(KINDS) == set(cfg.kinds)


def test_v2_answer_fields_are_read_and_checked() -> None:
    from culvert_vision.condition.run import v2_details

    raw = (
        'Here: {"rationale": "r", "label": "Confirmed", "description": "spall", '
        '"kind": "Spalling", "observations": ["rebar visible", "wings"]}'
    )
    d = v2_details(raw)
    assert d == {
        "kind": "spalling",
        "observations": ["rebar_visible"],
        "rejected": ["observation 'wings'"],
    }
    assert v2_details('{"label": "Confirmed", "description": "x"}') is None  # a v1 answer
    assert v2_details("not json at all") is None


def test_strict_v2_schemas_validate_answers() -> None:
    import pydantic

    from culvert_vision.vlm.prompts import load_prompt
    from culvert_vision.vlm.schemas import AssessmentAnswerV2, answer_schema

    ok = {
        "rationale": "r",
        "label": "Confirmed",
        "description": "d",
        "kind": "cracking",
        "observations": [],
    }
    AssessmentAnswerV2.model_validate(ok)
    with pytest.raises(pydantic.ValidationError):
        AssessmentAnswerV2.model_validate({**ok, "kind": "cracks"})
    _name, schema = answer_schema("assessment-v2")
    assert schema["additionalProperties"] is False and "kind" in schema["required"]
    for p in ("assessment-v2", "proposal-v2"):
        prompt = load_prompt(p)
        assert prompt.spec.answer == p and "kind" in prompt.spec.user


def test_summary_for_the_templated_report(cfg: ConditionConfig) -> None:
    from culvert_vision.condition.coding import summarise
    from culvert_vision.condition.report_html import summary_page_data
    from culvert_vision.condition.run import ConditionReport

    crack = code_finding(
        cfg, finding_id="A", label="Confirmed", kind="cracking", kind_source="v2",
        material="concrete", measurement=Measurement("crack", 0.28, True, width_mm=2.0),
        x_m=5.0, x_range_m=(4.9, 5.1),
    )  # fmt: skip
    rep = ConditionReport(cfg, [crack], summarise(cfg, [crack], [(0.0, 20.0, "concrete")]), None)
    d = summary_page_data(rep)
    rows = dict(d["rows"])
    assert rows["NBI 0-9, suggested"].startswith("5: ")
    assert "CS3 0.2 m" in rows["241 Reinforced Concrete Culvert"]
    assert "Suggestions for the inspector" in d["note"]
