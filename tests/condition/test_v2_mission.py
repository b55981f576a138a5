"""The v2 prompt pair end to end: ``inspect`` against a scripted OpenAI-compatible server with
``--proposal-prompt proposal-v2 --assessment-prompt assessment-v2``; the strict schemas sent
carry the closed vocabulary, and the condition coding takes the kind and the observations from
the recorded answers (not from keywords)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.condition.run import assess_run
from culvert_vision.vlm.fake_server import FakeOpenAIServer, Reply

PROPOSAL = json.dumps(
    {
        "rois": [
            {
                "reason": "spalling of the wall, broken surface",
                "probability": 0.7,
                "confidence": 0.8,
                "bbox": [0.05, 0.2, 0.3, 0.6],
                "kind": "spalling",
            },
            {
                "reason": "a dark patch near the crown",
                "probability": 0.3,
                "confidence": 0.4,
                "bbox": [0.6, 0.05, 0.8, 0.25],
                "kind": "other",
            },
        ]
    }
)
ASSESS = json.dumps(
    {
        "rationale": "spalling",
        "label": "Confirmed",
        "description": "a patch of broken surface with reinforcing steel showing",
        "kind": "spalling",
        "observations": ["rebar_visible"],
    }
)


def test_v2_prompts_drive_the_condition_coding(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", "sk-test-compatible-123456")
    with FakeOpenAIServer(models=("m",), api_key="sk-test-compatible-123456") as srv:
        srv.default = Reply(text=ASSESS)
        srv.push(Reply(text=PROPOSAL))
        args = ["inspect", "--sim", "smoke", "--camera-scale", "0.2", "--quiet", "--no-report"]
        args += ["--vlm", "openai-compatible", "--base-url", srv.base_url, "--model", "m"]
        args += ["--proposal-prompt", "proposal-v2", "--assessment-prompt", "assessment-v2"]
        res = CliRunner().invoke(build_app(), [*args, "--out", str(tmp_path)])
        assert res.exit_code == 0, res.output
        bodies = [r.body for r in srv.requests if r.path.endswith("/chat/completions")]
    sent = json.dumps(bodies)
    assert "exposed_rebar" in sent and "rebar_visible" in sent  # the vocabulary went out
    (run,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    rep = assess_run(run, measure=False)
    coded = [c for c in rep.coded if c.label == "Confirmed"]
    assert coded
    for c in coded:
        assert c.kind == "spalling" and c.kind_source == "v2"
        assert c.observations == ("rebar_visible",)
        assert c.pacp == "SRV" and c.cs == 3  # reinforcement visible: PACP SRV, CS3
