"""The openai and openai-compatible backends through the real ``openai`` client against a
scripted OpenAI-compatible server on 127.0.0.1 (culvert_vision.vlm.fake_server)."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import numpy as np
import pytest

pytest.importorskip("openai")  # imported up front, so no test times openai's first import

from culvert_vision.app.vlm import make_assessor, make_proposer
from culvert_vision.geometry import PinholeCamera
from culvert_vision.perception.observation import Camera1Frame, Camera2Frame
from culvert_vision.vlm.fake_server import FakeOpenAIServer, Reply
from culvert_vision.vlm.parsing import from_unit_box
from culvert_vision.vlm.types import ProposalResult, RoiProposal

KEY = "sk-test-DO-NOT-LEAK-0123456789abcdef"
FAST = {"timeout_s": 2.0, "max_retries": 2, "deadline_s": 10.0, "max_output_tokens": 256}
BOXES = [[0.10, 0.20, 0.30, 0.60], [0.55, 0.05, 0.90, 0.25]]


@pytest.fixture
def server() -> Iterator[FakeOpenAIServer]:
    with FakeOpenAIServer() as srv:
        yield srv


@pytest.fixture(autouse=True)
def _key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", KEY)


def _frame(w: int = 320, h: int = 180) -> Camera1Frame:
    rgb = np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8)
    return Camera1Frame(
        rgb=rgb,
        depth=None,
        camera=PinholeCamera(w, h, 0.41 * w, 0.41 * w, w / 2, h / 2),
        T_S_C1=np.eye(4),
        x_m=0.0,
        stamp_s=0.0,
    )


def _no_key(res: ProposalResult) -> None:
    blob = json.dumps(
        [res.raw, res.meta, res.failure and res.failure.message, [r.rationale for r in res.rois]],
        default=str,
    )
    assert KEY not in blob


def _check_valid(res: ProposalResult) -> None:
    """Every case ends in valid ROIs or a typed failure, never a silent empty list."""
    _no_key(res)
    assert res.latency_s > 0
    if res.failure is None:
        assert res.rois or "note" in res.meta
        for r in res.rois:
            x0, y0, x1, y1 = r.box
            assert 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1
        if res.rois:
            assert sum(r.follow_up_probability for r in res.rois) == pytest.approx(1.0)
    else:
        assert res.rois == () and res.failure.message


def _native(fmt: str, size: tuple[int, int]) -> str:
    nat = [from_unit_box(b, fmt, size) for b in BOXES]
    if fmt == "paligemma":
        return " ; ".join("".join(f"<loc{round(v):04d}>" for v in n) + " crack" for n in nat)
    if fmt == "florence2":
        return json.dumps({"<OD>": {"bboxes": nat, "labels": ["crack", "stain"]}})
    if fmt == "moondream":
        return json.dumps(
            {
                "objects": [
                    dict(zip(("x_min", "y_min", "x_max", "y_max"), n, strict=True)) for n in nat
                ]
            }
        )
    if fmt in ("qwen2.5", "qwen3"):
        return json.dumps([{"bbox_2d": [round(v) for v in n], "label": "crack"} for n in nat])
    if fmt == "gemini":
        return json.dumps([{"box_2d": [round(v) for v in n], "label": "stain"} for n in nat])
    if fmt == "percent":
        return json.dumps([{"reason": "rust", "probability": 0.5, "bbox": n} for n in nat])
    return json.dumps(
        {
            "rois": [
                {"reason": "rust", "probability": 0.5, "confidence": 0.7, "bbox": n} for n in nat
            ]
        }
    )


MODELS = {
    "qwen2.5": "Qwen2.5-VL-7B-Instruct",
    "qwen3": "Qwen3-VL-8B-Instruct",
    "gemini": "gemini-2.5-flash",
    "paligemma": "paligemma2-3b",
    "florence2": "Florence-2-large",
    "moondream": "moondream2",
    "normalized": "llava:13b",
    "percent": "llava:13b",
}


@pytest.mark.parametrize("fenced", [False, True])
@pytest.mark.parametrize("fmt", list(MODELS))
def test_compatible_backend_reads_every_box_format(
    server: FakeOpenAIServer, fmt: str, fenced: bool
) -> None:
    frame = _frame()
    p = make_proposer("openai-compatible", base_url=server.base_url, model=MODELS[fmt], **FAST)
    # The proposer resizes for Qwen2.5-VL; other models get the frame as captured.
    size = (308, 168) if fmt == "qwen2.5" else (320, 180)  # smart_resize(180, 320) = (168, 308)
    text = _native(fmt, size)
    if fenced:
        text = f"Here you go:\n```json\n{text}\n```\n"
    server.push(Reply(text=text))
    res = p.propose(frame)
    _check_valid(res)
    assert res.failure is None, res.failure
    assert res.box_format == fmt, res.meta
    assert res.meta["sent_size"] == list(size)
    tol = 3e-3 if fmt in ("qwen2.5", "qwen3", "gemini", "paligemma") else 1e-6
    for roi, want in zip(res.rois, BOXES, strict=True):
        assert roi.box == pytest.approx(want, abs=tol)
    req = server.requests[-1]
    assert req.path == "/v1/chat/completions"
    url = req.body["messages"][1]["content"][1]["image_url"]["url"]
    assert url.startswith("data:image/jpeg;base64,")


def test_openai_backend_uses_responses_api_with_strict_schema(server: FakeOpenAIServer) -> None:
    server.push(Reply(text=_native("normalized", (320, 180))))
    p = make_proposer("openai", base_url=server.base_url, **FAST)
    res = p.propose(_frame())
    _check_valid(res)
    assert (
        res.ok
        and res.model == "gpt-5"
        and res.prompt == "proposal-v1"
        and res.box_format == "normalized"
    )
    body = server.requests[-1].body
    assert server.requests[-1].path == "/v1/responses"
    fmt = body["text"]["format"]
    assert fmt["type"] == "json_schema" and fmt["strict"] is True
    assert fmt["schema"]["additionalProperties"] is False
    img = body["input"][0]["content"][1]
    assert img["type"] == "input_image" and img["image_url"].startswith("data:image/jpeg;base64,")
    assert (
        server.requests[-1].headers.get(
            "Authorization", server.requests[-1].headers.get("authorization")
        )
        == f"Bearer {KEY}"
    )  # the key is sent, and only there
    assert [r.confidence for r in res.rois] == [0.7, 0.7]


def test_paper_prompt_sends_no_schema_and_reads_percent(server: FakeOpenAIServer) -> None:
    server.push(Reply(text=_native("percent", (320, 180))))
    res = make_proposer(
        "openai", base_url=server.base_url, prompt="proposal-paper", **FAST
    ).propose(_frame())
    _check_valid(res)
    assert res.ok and res.box_format == "percent" and res.prompt == "proposal-paper"
    assert "text" not in server.requests[-1].body
    assert "0-100 scale" in server.requests[-1].body["input"][0]["content"][0]["text"]


@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_truncated_answer_is_retried_once_with_more_tokens(
    server: FakeOpenAIServer, backend: str
) -> None:
    full = _native("normalized", (320, 180))
    server.push(Reply(text=full[: full.index("0.55") + 20], finish="length"), Reply(text=full))
    res = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    _check_valid(res)
    assert res.ok and len(res.rois) == 2
    assert res.meta["truncated_first_answer"]["rois"] == 1
    assert res.meta["truncation_retry"]["max_output_tokens"] == 512
    tokens = [r.body.get("max_output_tokens", r.body.get("max_tokens")) for r in server.requests]
    assert tokens == [256, 512]


def test_truncated_before_any_roi_then_whole(server: FakeOpenAIServer) -> None:
    full = _native("normalized", (320, 180))
    server.push(Reply(text=full[:25], finish="length"), Reply(text=full))
    res = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    _check_valid(res)
    assert res.ok and len(res.rois) == 2 and res.meta["truncated_first_answer"]["rois"] == 0
    assert res.rois[0].extra["native_box"] == BOXES[0]


def test_truncated_twice_keeps_what_parsed_whole(server: FakeOpenAIServer) -> None:
    full = _native("normalized", (320, 180))
    cut = Reply(text=full[: full.index("0.55") + 20], finish="length")
    server.push(cut, cut)
    res = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    _check_valid(res)
    assert res.ok and len(res.rois) == 1 and res.meta["truncated"]


@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_refusal_is_a_recorded_failure(server: FakeOpenAIServer, backend: str) -> None:
    server.push(Reply(refusal="I can't help with that request."))
    res = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    _check_valid(res)
    assert res.failure is not None and res.failure.kind == "refusal"
    assert res.raw == "I can't help with that request."


def test_refusal_in_plain_text(server: FakeOpenAIServer) -> None:
    server.push(Reply(text="I'm sorry, but I cannot assist with that."))
    res = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    assert res.failure is not None and res.failure.kind == "refusal"


@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_slow_server_times_out(server: FakeOpenAIServer, backend: str) -> None:
    server.push(Reply(text="[]", delay_s=1.5))
    res = make_proposer(
        backend, base_url=server.base_url, model="m", timeout_s=0.2, max_retries=0, deadline_s=5
    ).propose(_frame())
    _check_valid(res)
    assert res.failure is not None and res.failure.kind == "timeout"
    # Generous for a loaded CI machine, yet below the 1.5 s the server would have taken.
    assert res.latency_s < 1.45


def test_call_deadline_bounds_the_retries(server: FakeOpenAIServer) -> None:
    slow = Reply(text="[]", delay_s=1.0)
    server.push(slow, slow, slow)
    res = make_proposer(
        "openai", base_url=server.base_url, timeout_s=0.8, max_retries=5, deadline_s=0.4
    ).propose(_frame())
    assert (
        res.failure is not None
        and res.failure.kind == "timeout"
        and "deadline" in res.failure.message
    )
    # Without the deadline three 0.8 s attempts would take >= 2.4 s; the bound is generous so
    # a loaded machine (or openai's first import inside the call) cannot make it flaky.
    assert res.latency_s < 2.0
    # The abandoned attempt ends at its own HTTP timeout: no retry behind the caller's back
    # (the openai client's backoff would have sent a second request by now).
    time.sleep(1.2)
    assert len(server.requests) == 1


@pytest.mark.parametrize("status", [429, 500, 503, 408])
@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_retry_then_success(server: FakeOpenAIServer, backend: str, status: int) -> None:
    server.push(
        Reply(status=status, headers={"retry-after-ms": "5"}),
        Reply(text=_native("normalized", (320, 180))),
    )
    res = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    _check_valid(res)
    assert res.ok and len(res.rois) == 2
    assert len(server.requests) == 2


def test_rate_limit_that_persists_is_a_typed_failure(server: FakeOpenAIServer) -> None:
    r429 = Reply(status=429, headers={"retry-after-ms": "5"}, error_message=f"slow down, key {KEY}")
    server.push(r429, r429, r429)
    res = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    _check_valid(res)  # the key echoed in the error body is scrubbed
    assert res.failure is not None and res.failure.kind == "rate_limit"
    assert len(server.requests) == 3  # 1 + max_retries


def test_auth_error_and_missing_key(
    server: FakeOpenAIServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    server.push(
        Reply(status=401, error_message="Incorrect API key provided: sk-test-DO-NOT-LEAK-0123...")
    )
    res = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    _check_valid(res)
    assert res.failure is not None and res.failure.kind == "auth"
    monkeypatch.delenv("OPENAI_API_KEY")
    res2 = make_proposer("openai", base_url=server.base_url, **FAST).propose(_frame())
    assert (
        res2.failure is not None
        and res2.failure.kind == "auth"
        and "OPENAI_API_KEY" in res2.failure.message
    )
    assert len(server.requests) == 1  # nothing was sent without a key


@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_garbage_answers(server: FakeOpenAIServer, backend: str) -> None:
    server.push(Reply(text="The wall looks fine overall {maybe} [citation needed]."))
    res = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    _check_valid(res)
    assert res.failure is not None and res.failure.kind == "unparseable"
    server.push(Reply(text="Regions: {oops, and more"))  # unbalanced but not cut off
    res = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    assert res.failure is not None and res.failure.kind == "unparseable"
    assert "truncation_retry" not in res.meta  # no pointless second call
    server.push(Reply(raw_body=b"<html>502 bad gateway</html>"))
    res2 = make_proposer(backend, base_url=server.base_url, model="m", **FAST).propose(_frame())
    _check_valid(res2)
    assert res2.failure is not None


def test_connection_refused_is_typed() -> None:
    with FakeOpenAIServer() as srv:
        url = srv.base_url
    res = make_proposer(
        "openai-compatible", base_url=url, model="m", timeout_s=0.5, max_retries=1, deadline_s=5
    ).propose(_frame())
    _check_valid(res)
    assert res.failure is not None and res.failure.kind in ("connection", "timeout")


def test_schema_rejecting_server_falls_back_to_json_in_text() -> None:
    with FakeOpenAIServer(reject_schema=True) as srv:
        srv.push(
            Reply(text=_native("normalized", (320, 180))),
            Reply(text=_native("normalized", (320, 180))),
        )
        p = make_proposer("openai-compatible", base_url=srv.base_url, model="llama.cpp", **FAST)
        res = p.propose(_frame())
        _check_valid(res)
        assert res.ok and len(res.rois) == 2
        first, second = srv.requests
        assert "response_format" in first.body and "response_format" not in second.body
        assert "JSON schema" in second.body["messages"][1]["content"][0]["text"]
        p.propose(_frame())  # remembered: no second rejected round trip
        assert len(srv.requests) == 3 and "response_format" not in srv.requests[2].body


@pytest.mark.parametrize("backend", ["openai", "openai-compatible"])
def test_assessor_over_http(server: FakeOpenAIServer, backend: str) -> None:
    cam = PinholeCamera(200, 150, 300, 300, 100, 75)
    close = Camera2Frame(
        rgb=np.full((150, 200, 3), 120, np.uint8),
        camera=cam,
        pan_rad=0,
        tilt_rad=0,
        x_m=0,
        T_S_C2=np.eye(4),
        stamp_s=0,
    )
    hyp = RoiProposal(
        box=(0.1, 0.2, 0.3, 0.6), rationale="Orange-brown staining", follow_up_probability=1.0
    )
    server.push(
        Reply(
            text=json.dumps(
                {
                    "rationale": "Orange-brown staining",
                    "label": "Confirmed",
                    "description": "Rust staining along a corrugation, 0.3 m.",
                }
            )
        )
    )
    a = make_assessor(backend, base_url=server.base_url, model="m", **FAST)
    res = a.assess(hyp, [close, close], frame=_frame())
    assert res.ok and res.label == "Confirmed" and res.prompt == "assessment-v1"
    assert res.description.startswith("Rust")
    body = server.requests[-1].body
    content = body["input"][0]["content"] if backend == "openai" else body["messages"][1]["content"]
    assert len(content) == 4  # text + 2 close-ups + the crop of the wide frame
    text = content[0]["text"]
    assert "Orange-brown staining" in text and "2 close-up" in text
    server.push(Reply(text="no idea"))
    bad = a.assess(hyp, [close])
    assert bad.failure is not None and bad.failure.kind == "unparseable" and not bad.ok
    assert a.assess(hyp, []).failure.kind == "empty"  # type: ignore[union-attr]


def test_bad_options_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="base_url"):
        make_proposer("openai-compatible", model="m")
    with pytest.raises(ValueError, match="model"):
        make_proposer("openai-compatible", base_url="http://127.0.0.1:9/v1")
    with pytest.raises(ValueError, match="unknown key 'timeout'"):
        make_proposer("openai", timeout=3)
    with pytest.raises(ValueError, match="box format"):
        make_proposer("openai", box_format="yolo")
    with pytest.raises(ValueError, match="OPENAI_API_KEY only"):
        make_proposer("openai", api_key_env="OTHER")
    with pytest.raises(ValueError, match="assessment prompt"):
        make_proposer("openai", prompt="assessment-v1")
