"""Parsing and repair of VLM answers: every box format, fences, prose, truncation, repairs."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.vlm.parsing import (
    find_json,
    from_unit_box,
    normalise_label,
    parse_assessment,
    parse_proposals,
    salvage_items,
)

SIZE = (1288, 728)  # an image as sent (Qwen2.5 smart_resize of 1280 x 720)


def _answer(fmt: str, boxes: list[list[float]], size: tuple[int, int] = SIZE) -> str:
    """Write unit boxes as a model of format ``fmt`` would answer."""
    native = [from_unit_box(b, fmt, size) for b in boxes]
    if fmt == "paligemma":
        return " ; ".join(
            "".join(f"<loc{round(v):04d}>" for v in n) + f" defect {i}"
            for i, n in enumerate(native)
        )
    if fmt == "florence2":
        return json.dumps(
            {"<OD>": {"bboxes": native, "labels": [f"d{i}" for i in range(len(native))]}}
        )
    if fmt == "moondream":
        return json.dumps(
            {
                "objects": [
                    dict(zip(("x_min", "y_min", "x_max", "y_max"), n, strict=True)) for n in native
                ]
            }
        )
    if fmt in ("qwen2.5", "qwen3"):
        return json.dumps([{"bbox_2d": [round(v) for v in n], "label": "crack"} for n in native])
    if fmt == "gemini":
        return json.dumps([{"box_2d": [round(v) for v in n], "label": "stain"} for n in native])
    p = round(1 / len(native), 4)
    return json.dumps([{"reason": "r", "probability": p, "bbox": n} for n in native])


# Tolerance of each format's native resolution (integers in 0-1000, bins of 1/1024, pixels).
TOL = {
    "normalized": 1e-9,
    "percent": 1e-9,
    "moondream": 1e-9,
    "qwen3": 6e-4,
    "gemini": 6e-4,
    "paligemma": 6e-4,
    "qwen2.5": 1e-3,
    "florence2": 1e-9,
}
MODEL = {"qwen2.5": "Qwen/Qwen2.5-VL-7B-Instruct", "qwen3": "Qwen/Qwen3-VL-8B-Instruct"}


def _box() -> st.SearchStrategy[list[float]]:
    def build(t: tuple[float, float, float, float]) -> list[float]:
        x0, y0, w, h = t
        return [x0, y0, min(x0 + w, 1.0), min(y0 + h, 1.0)]

    c = st.floats(0.0, 0.8)
    s = st.floats(0.05, 0.5)
    return st.tuples(c, c, s, s).map(build)


def _separated(boxes: list[list[float]]) -> list[list[float]]:
    out: list[list[float]] = []
    for b in boxes:
        if all(max(abs(b[i] - o[i]) for i in range(4)) > 0.05 for o in out):
            out.append(b)
    return out


@pytest.mark.parametrize("fmt", list(TOL))
@settings(max_examples=25, deadline=None)
@given(boxes=st.lists(_box(), min_size=1, max_size=4))
def test_round_trip_every_format_explicit_and_auto(fmt: str, boxes: list[list[float]]) -> None:
    boxes = _separated(boxes)
    text = _answer(fmt, boxes)
    for mode in (fmt, "auto"):
        res = parse_proposals(
            text, box_format=mode, image_size=SIZE, model=MODEL.get(fmt), duplicate_iou=0.999
        )
        assert res.failure is None, (mode, res.failure, text)
        assert len(res.rois) == len(boxes)
        for roi, want in zip(res.rois, boxes, strict=True):
            assert roi.box == pytest.approx(want, abs=TOL[fmt]), (mode, text)
        assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
        if mode == "auto" and fmt not in ("normalized", "percent"):
            # (0-1 and 0-100 are told apart by value, so small percent boxes can read as 0-1)
            assert res.box_format == fmt, (res.box_format, res.meta)
            assert res.meta["box_format_reason"]


def test_auto_reads_the_papers_percent_answer_in_a_fence_with_prose() -> None:
    text = (
        "Sure! Here are the regions:\n```json\n"
        '[{"reason": "Rust staining at the corrugations.", "probability": 0.7,'
        ' "bbox": [10, 20, 30, 60]},'
        ' {"reason": "Possible crack near the crown.", "probability": 0.3,'
        ' "bbox": [50, 5, 90, 15]}]\n'
        "```\nLet me know if you need more."
    )
    res = parse_proposals(text, expected_scale="percent")
    assert res.failure is None and res.box_format == "percent"
    assert res.rois[0].box == pytest.approx((0.1, 0.2, 0.3, 0.6))
    assert res.rois[0].rationale.startswith("Rust")
    assert [r.follow_up_probability for r in res.rois] == pytest.approx([0.7, 0.3])
    assert all(r.warnings == () for r in res.rois)


def test_repairs_are_recorded_per_roi() -> None:
    items = [
        {"reason": "swapped", "probability": 0.5, "confidence": 0.9, "bbox": [0.5, 0.6, 0.2, 0.1]},
        {
            "reason": "past edge",
            "probability": 0.5,
            "confidence": 0.5,
            "bbox": [0.8, 0.8, 1.2, 1.1],
        },
        {"reason": "zero", "probability": 0.3, "confidence": 0.1, "bbox": [0.3, 0.3, 0.3, 0.5]},
        {"reason": "dupe", "probability": 0.2, "bbox": [0.2, 0.1, 0.5, 0.6]},
    ]
    res = parse_proposals(json.dumps({"rois": items}), expect_confidence=True)
    assert res.failure is None
    swapped, edge = res.rois
    assert swapped.box == pytest.approx((0.2, 0.1, 0.5, 0.6))
    assert "swapped x corners" in swapped.warnings and "swapped y corners" in swapped.warnings
    assert any("merged a duplicate" in w for w in swapped.warnings)
    assert (
        edge.box == pytest.approx((0.8, 0.8, 1.0, 1.0)) and "clamped to the image" in edge.warnings
    )
    assert res.meta["dropped"][0]["reason"] == "zero-area box"
    # 0.5 + 0.2 (merged) + 0.5 = 1.2 -> renormalised
    assert swapped.follow_up_probability == pytest.approx(0.7 / 1.2)
    assert any("renormalised" in w for w in edge.warnings)
    assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)


def test_missing_confidence_and_probability_are_filled_and_flagged() -> None:
    res = parse_proposals(
        '[{"bbox": [0.1, 0.1, 0.4, 0.4]}, {"reason": "b", "bbox": [0.5, 0.5, 0.9, 0.9]}]',
        expect_confidence=True,
    )
    assert res.failure is None
    a, b = res.rois
    assert a.confidence is None and "missing confidence" in a.warnings
    assert "missing follow-up probability" in a.warnings and "missing reason" in a.warnings
    assert a.follow_up_probability == pytest.approx(0.5) == b.follow_up_probability


def test_percent_probabilities_are_read_as_percent() -> None:
    res = parse_proposals(
        '[{"reason": "a", "probability": 60, "bbox": [0.1,0.1,0.3,0.3]},'
        ' {"reason": "b", "probability": 40, "bbox": [0.5,0.5,0.7,0.7]}]'
    )
    assert [r.follow_up_probability for r in res.rois] == pytest.approx([0.6, 0.4])
    assert "follow-up probability given in percent: divided by 100" in res.rois[0].warnings


def test_truncated_answer_keeps_the_whole_items() -> None:
    full = [
        {
            "reason": f"r{i}",
            "probability": 0.25,
            "confidence": 0.5,
            "bbox": [0.1 * i, 0.1, 0.1 * i + 0.05, 0.3],
        }
        for i in range(4)
    ]
    text = json.dumps({"rois": full})
    cut = text[: text.index('"r3"') + 10]
    res = parse_proposals(cut, finish_reason="length")
    assert res.failure is None and res.truncated
    assert [r.rationale for r in res.rois] == ["r0", "r1", "r2"]
    assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
    # cut inside the first item: nothing whole -> a typed failure
    res2 = parse_proposals(text[:30], finish_reason="length")
    assert res2.failure is not None and res2.failure.kind == "truncated"
    assert salvage_items(cut) and len(salvage_items(cut)) == 3


def test_garbage_refusal_empty_and_no_regions() -> None:
    g = parse_proposals("The image shows a culvert wall. {not json} [sic]")
    assert g.failure is not None and g.failure.kind == "unparseable" and g.rois == ()
    r = parse_proposals("I'm sorry, but I can't help with identifying that.")
    assert r.failure is not None and r.failure.kind == "refusal"
    e = parse_proposals("")
    assert e.failure is not None and e.failure.kind == "empty"
    s = parse_proposals('{"answer_is": "nothing here"}')
    assert s.failure is not None and s.failure.kind == "schema"
    bad = parse_proposals(
        '[{"reason": "x", "bbox": [1, 2]}, {"reason": "y", "bbox": [0.3, 0.3, 0.3, 0.3]}]'
    )
    assert (
        bad.failure is not None
        and bad.failure.kind == "empty"
        and "not 4 numbers" in bad.failure.message
    )
    none = parse_proposals("[]")
    assert none.failure is None and none.rois == () and "no regions" in none.meta["note"]
    outside = parse_proposals(
        '[{"reason": "x", "bbox": [1.2, 1.3, 1.5, 1.6]}]', box_format="normalized"
    )
    assert outside.failure is not None and "wholly outside" in outside.failure.message


def test_find_json_skips_bracketed_prose_and_spots_truncation() -> None:
    assert find_json('See [1] and then {"rois": []}')[0] == {"rois": []}
    value, complete, start = find_json('prefix [{"bbox": [1, 2, 3')
    assert value is None and not complete and start == 7


def test_pixel_formats_need_the_sent_size() -> None:
    res = parse_proposals('[{"bbox_2d": [10, 10, 100, 100]}]', box_format="qwen2.5")
    assert res.failure is not None and "size of the image as sent" in res.failure.message


def test_qwen_auto_uses_values_without_a_model_name() -> None:
    big = parse_proposals('[{"bbox_2d": [10, 10, 1200, 700]}]', image_size=SIZE)
    assert big.box_format == "qwen2.5"
    assert big.rois[0].box == pytest.approx((10 / 1288, 10 / 728, 1200 / 1288, 700 / 728))
    small_img = parse_proposals('[{"bbox_2d": [100, 100, 900, 950]}]', image_size=(448, 252))
    assert small_img.box_format == "qwen3"


def test_assessment_labels_tolerant() -> None:
    ok = parse_assessment(
        '```json\n{"rationale": "rust", "label": "partially_confirmed", '
        '"description": "Light surface rust."}\n```'
    )
    assert (
        ok.failure is None
        and ok.label == "Partially Confirmed"
        and ok.description == "Light surface rust."
    )
    txt = parse_assessment("After review: Not confirmed. The mark is a shadow.")
    assert txt.label == "Not Confirmed" and txt.warnings
    bad = parse_assessment('{"label": "maybe", "description": "?"}')
    assert bad.failure is not None and bad.failure.kind == "schema"
    cut = parse_assessment('{"rationale": "rust", "lab', finish_reason="length")
    assert cut.failure is not None and cut.failure.kind == "truncated"
    assert parse_assessment("I can't help with that.").failure.kind == "refusal"  # type: ignore[union-attr]
    assert normalise_label("CONFIRMED.") == "Confirmed"
    assert normalise_label(3) is None


_json = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=8),
    lambda kids: (
        st.lists(kids, max_size=5)
        | st.dictionaries(
            st.sampled_from(
                [
                    "bbox",
                    "box_2d",
                    "bbox_2d",
                    "reason",
                    "probability",
                    "confidence",
                    "rois",
                    "objects",
                    "x_min",
                    "label",
                ]
            ),
            kids,
            max_size=5,
        )
    ),
    max_leaves=20,
)


@settings(max_examples=150, deadline=None)
@given(value=_json, fmt=st.sampled_from(["auto", "normalized", "percent", "gemini", "qwen2.5"]))
def test_any_json_gives_rois_or_a_typed_failure(value: object, fmt: str) -> None:
    res = parse_proposals(json.dumps(value), box_format=fmt, image_size=SIZE)
    if res.failure is None:
        for r in res.rois:
            x0, y0, x1, y1 = r.box
            assert 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1
            assert 0 <= r.follow_up_probability <= 1
        if res.rois:
            assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
        else:
            assert res.meta.get("note")
    else:
        assert res.rois == () and res.failure.message


@settings(max_examples=150, deadline=None)
@given(text=st.text(max_size=200))
def test_any_text_gives_rois_or_a_typed_failure(text: str) -> None:
    res = parse_proposals(text)
    assert (res.failure is None) or res.rois == ()
    a = parse_assessment(text)
    assert (a.failure is None) == (a.label is not None)
