from __future__ import annotations

import pytest

from culvert_vision.report.kinds import KEYWORD_KINDS, KIND_KEYWORDS, kind_of, kind_of_text


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("Orange-brown rust staining along the corrugations", "rust"),
        ("Corroded invert plates with section loss", "corrosion"),
        ("Hairline cracking near the throat", "crack"),
        ("Spalled concrete, exposed aggregate", "spall"),
        ("Dark wet staining from seepage", "seepage"),
        ("White efflorescence and mineral scaling near the crown", "efflorescence"),
        ("Rough joint between the old section and the extension", "joint"),
        ("Ice and debris on the invert", "debris"),
        ("Local dent and buckled corrugations", "deformation"),
        ("Something looks off here", "other"),
        ("", "other"),
    ],
)
def test_kind_of_text_names_the_kind(text: str, kind: str) -> None:
    assert kind_of_text(text) == kind


def test_earliest_keyword_wins() -> None:
    # The defect is named first, its context after.
    assert kind_of_text("Rust staining at the joint") == "rust"
    assert kind_of_text("Joint offset with rust below it") == "joint"


def test_word_start_matching_avoids_false_hits() -> None:
    assert kind_of_text("racks of lights") == "other"  # not "crack"
    assert kind_of_text("service access") == "other"  # not "ice"


def test_kind_of_falls_back_to_later_texts() -> None:
    assert kind_of(["looks unusual", "wet patch below the seam"]) == "seepage"
    assert kind_of([None, ""]) == "other"


def test_every_kind_has_keywords_except_other() -> None:
    assert set(KIND_KEYWORDS) == set(KEYWORD_KINDS) - {"other"}
    assert all(KIND_KEYWORDS[k] for k in KIND_KEYWORDS)


def test_every_simulated_defect_kind_has_a_report_kind() -> None:
    scene = pytest.importorskip("culvert_vision.sim.scene")
    for k in scene.DEFECT_KINDS:
        assert kind_of_text(k) != "other", k
