"""``culvert-vision propose`` / ``assess``: offline, and openai-compatible (fake server)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.vlm.fake_server import FakeOpenAIServer, Reply

runner = CliRunner()


def _text(res: object) -> str:
    """Output with rich's line wrapping undone."""
    return " ".join(str(getattr(res, "output", "")).split())


KEYS = {"backend", "model", "prompt", "box_format", "failure", "rois"}


@pytest.fixture
def image(tmp_path: Path) -> Path:
    rng = np.random.default_rng(0)
    rgb = np.clip(120 + rng.normal(0, 4, (180, 320, 3)), 0, 255).astype(np.uint8)
    rgb[40:80, 200:260] = (150, 85, 40)
    p = tmp_path / "frame.png"
    Image.fromarray(rgb).save(p)
    return p


def test_propose_offline_json(image: Path) -> None:
    res = runner.invoke(build_app(), ["propose", str(image), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert set(d) == KEYS and d["backend"] == "offline" and d["failure"] is None
    roi = d["rois"][0]
    assert set(roi) == {"box", "confidence", "rationale", "follow_up_probability", "warnings"}
    assert "orange-brown" in roi["rationale"].lower()


def test_propose_with_depth_png_and_npy(image: Path, tmp_path: Path) -> None:
    depth = np.full((180, 320), 2.0, np.float32)
    np.save(tmp_path / "d.npy", depth)
    Image.fromarray((depth * 1000).astype(np.uint16)).save(tmp_path / "d.png")
    for f in ("d.npy", "d.png"):
        res = runner.invoke(
            build_app(), ["propose", str(image), "--depth", str(tmp_path / f), "--json"]
        )
        assert res.exit_code == 0, res.output
    np.save(tmp_path / "bad.npy", np.zeros((10, 10), np.float32))
    res = runner.invoke(build_app(), ["propose", str(image), "--depth", str(tmp_path / "bad.npy")])
    assert res.exit_code == 2 and "register the depth" in _text(res)


def test_propose_errors_are_clean(image: Path, tmp_path: Path) -> None:
    res = runner.invoke(build_app(), ["propose", str(image), "--vlm", "gpt"])
    assert res.exit_code == 2 and "unknown VLM backend" in _text(res)
    res = runner.invoke(build_app(), ["propose", str(image), "--model", "x"])
    assert res.exit_code == 2 and "--model apply to --vlm openai" in _text(res)
    res = runner.invoke(build_app(), ["propose", str(tmp_path / "none.png")])
    assert res.exit_code == 2 and "no such file" in _text(res)


def test_propose_openai_compatible_and_fallback(
    image: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with FakeOpenAIServer() as srv:
        srv.push(Reply(text='[{"box_2d": [100, 200, 500, 600], "label": "stain"}]'))
        args = [
            "propose",
            str(image),
            "--vlm",
            "openai-compatible",
            "--base-url",
            srv.base_url,
            "--model",
            "gemini-2.5-flash",
            "--json",
            "--timeout",
            "2",
        ]
        res = runner.invoke(build_app(), args)
        assert res.exit_code == 0, res.output
        d = json.loads(res.stdout)
        assert set(d) == KEYS and d["box_format"] == "gemini" and d["prompt"] == "proposal-v1"
        assert d["rois"][0]["box"] == pytest.approx([0.2, 0.1, 0.6, 0.5])
        assert "missing confidence" in d["rois"][0]["warnings"]
        srv.push(Reply(text="garbage"))
        res = runner.invoke(build_app(), args)
        assert res.exit_code == 2  # a broken answer is the user's to fix (README: exit codes)
        assert json.loads(res.stdout)["failure"]["kind"] == "unparseable"
        srv.push(Reply(text="garbage"))
        res = runner.invoke(build_app(), [*args, "--fallback"])
        d = json.loads(res.stdout)
        assert (
            res.exit_code == 0
            and d["backend"] == "offline"
            and d["fallback_from"]["failure"]["kind"] == "unparseable"
        )
    res = runner.invoke(build_app(), ["propose", str(image), "--vlm", "openai", "--json"])
    assert res.exit_code == 2 and json.loads(res.stdout)["failure"]["kind"] == "auth"


def test_assess_offline_and_http(image: Path, tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    close = np.clip(120 + rng.normal(0, 4, (150, 200, 3)), 0, 255).astype(np.uint8)
    close[40:110, 60:140] = (150, 85, 40)
    cp = tmp_path / "c.png"
    Image.fromarray(close).save(cp)
    res = runner.invoke(
        build_app(), ["assess", str(cp), "--hypothesis", "orange-brown staining", "--json"]
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["label"] == "Confirmed" and d["backend"] == "offline"
    with FakeOpenAIServer() as srv:
        srv.push(
            Reply(text='{"rationale": "x", "label": "Not Confirmed", "description": "A shadow."}')
        )
        res = runner.invoke(
            build_app(),
            [
                "assess",
                str(cp),
                str(cp),
                "--hypothesis",
                "rust",
                "--box",
                "0.1,0.1,0.5,0.5",
                "--frame",
                str(image),
                "--vlm",
                "openai-compatible",
                "--base-url",
                srv.base_url,
                "--model",
                "m",
                "--json",
            ],
        )
        assert res.exit_code == 0, res.output
        d = json.loads(res.stdout)
        assert d["label"] == "Not Confirmed" and d["description"] == "A shadow."
        assert len(srv.requests[-1].body["messages"][1]["content"]) == 4
    res = runner.invoke(
        build_app(), ["assess", str(cp), "--hypothesis", "x", "--box", "0.5,0.5,0.1,0.9"]
    )
    assert res.exit_code == 2 and "--box" in _text(res)


def test_a_box_that_is_not_numbers_is_a_user_error(image: Path) -> None:
    res = runner.invoke(
        build_app(), ["assess", str(image), "--hypothesis", "rust", "--box", "a,b,c,d"]
    )
    assert res.exit_code == 2 and "--box must be" in _text(res)


def test_a_broken_answer_without_json_is_one_message_and_exit_2(image: Path) -> None:
    with FakeOpenAIServer() as srv:
        srv.push(Reply(text="garbage"))
        args = ["propose", str(image), "--vlm", "openai-compatible", "--base-url", srv.base_url]
        res = runner.invoke(build_app(), [*args, "--model", "m", "--timeout", "2"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert _text(res).count("error:") == 1 and "unparseable" in _text(res)
