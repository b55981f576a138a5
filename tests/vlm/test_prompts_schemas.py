"""Prompt files, strict schemas, images helpers and the key scrubber."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from culvert_vision.config.loader import ConfigError
from culvert_vision.vlm.backends.openai_api import scrub
from culvert_vision.vlm.images import data_url, prepare_image, smart_resize
from culvert_vision.vlm.prompts import list_prompts, load_prompt
from culvert_vision.vlm.schemas import ANSWER_MODELS, answer_schema


def _walk(node: Any) -> list[dict[str, Any]]:
    out = []
    if isinstance(node, dict):
        out.append(node)
        for v in node.values():
            out += _walk(v)
    elif isinstance(node, list):
        for v in node:
            out += _walk(v)
    return out


@pytest.mark.parametrize("answer", list(ANSWER_MODELS))
def test_schemas_are_strict(answer: str) -> None:
    name, schema = answer_schema(answer)
    assert schema["type"] == "object" and name.isidentifier()
    for node in _walk(schema):
        if node.get("type") == "object":
            assert node["additionalProperties"] is False
            assert sorted(node["required"]) == sorted(node["properties"])
        for bound in ("minimum", "maximum", "minItems", "maxItems", "exclusiveMinimum"):
            assert bound not in node


def test_shipped_prompts_load_and_keep_the_papers_contract() -> None:
    assert {"proposal-paper", "proposal-v1", "assessment-v1"} <= set(list_prompts())
    paper = load_prompt("proposal-paper", kind="proposal")
    text = " ".join(paper.render())
    for phrase in (
        "expert civil engineer",
        "JSON array only",
        "0-100",
        "sum to exactly 1.00",
        '"reason"',
        '"probability"',
        '"bbox"',
    ):
        assert phrase in text, phrase
    assert not paper.spec.structured and paper.spec.box_scale == "percent"
    v1 = load_prompt("proposal-v1")
    assert v1.spec.structured and "confidence" in v1.render(width=10, height=5)[1]
    assert "10 x 5 pixels" in v1.render(width=10, height=5)[1]
    a = load_prompt("assessment-v1", kind="assessment")
    user = a.render(rationale="rust", box="[0, 0, 1, 1]", n_closeups=2, context="")[1]
    assert '"rust"' in user and "Partially Confirmed" in user
    # No fixed defect taxonomy in the proposal prompts (paper III-A).
    for name in ("proposal-paper", "proposal-v1"):
        low = " ".join(load_prompt(name).render()).lower()
        assert "corrosion" not in low and "efflorescence" not in low
    assert len(v1.sha256) == 64 and v1.sha256 != paper.sha256


def test_prompt_errors_name_the_fix(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"shipped prompts: .*proposal-v1"):
        load_prompt("proposal-v9")
    with pytest.raises(ConfigError, match="assessment prompt"):
        load_prompt("proposal-v1", kind="assessment")
    p = tmp_path / "mine.yaml"
    p.write_text(
        "name: mine\nkind: proposal\nanswer: proposal-v1\nsystem: s\nuser: u $width\nextra: 1\n"
    )
    with pytest.raises(ConfigError, match="unknown key 'extra'"):
        load_prompt(p)
    p.write_text("name: mine\nkind: proposal\nanswer: proposal-v1\nsystem: s\nuser: u $width\n")
    assert load_prompt(p).render(width=7)[1] == "u 7"


@given(st.integers(8, 4000), st.integers(8, 4000))
def test_smart_resize_multiples_of_28_within_budget(h: int, w: int) -> None:
    if max(h, w) / min(h, w) > 200:
        return
    hh, ww = smart_resize(h, w)
    assert hh % 28 == 0 and ww % 28 == 0
    assert hh * ww <= 28 * 28 * 1280
    assert hh * ww >= 56 * 56 or hh == 28 or ww == 28
    if min(h, w) >= 112 and min(hh, ww) >= 56:
        # the aspect ratio survives within the rounding of one 28-px step per side
        assert abs(ww / hh - w / h) <= (w / h) * (28 / hh + 28 / ww) * 1.01


def test_prepare_image_and_data_url() -> None:
    rgb = np.zeros((720, 1280, 3), np.uint8)
    img, meta = prepare_image(rgb, qwen_resize=True)
    assert img.shape == (728, 1288, 3) and meta["sent_size"] == [1288, 728]
    img2, meta2 = prepare_image(np.zeros((3000, 4000, 3), np.uint8), max_side=2048)
    assert max(img2.shape[:2]) == 2048 and meta2["original_size"] == [4000, 3000]
    assert data_url(img[:8, :8]).startswith("data:image/jpeg;base64,")
    assert data_url(img[:8, :8], fmt="PNG").startswith("data:image/png;base64,")
    with pytest.raises(ValueError, match="uint8"):
        prepare_image(np.zeros((4, 4), np.uint8))


def test_scrub_removes_keys_everywhere() -> None:
    key = "sk-proj-abcdefghijklmnop"
    blob = {
        "a": f"Incorrect API key {key}",
        "b": [f"Bearer {key}", "fine"],
        "c": 3,
        "d": "my-secret-token is here",
    }
    out = scrub(blob, ["my-secret-token"])
    assert key not in str(out) and "my-secret-token" not in str(out)
    assert out["b"][1] == "fine" and out["c"] == 3
