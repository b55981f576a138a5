"""The per-role prompt and robot flags reach the launch options of every mission command."""

from __future__ import annotations

from typing import Any

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app

PROMPTS = ["--proposal-prompt", "proposal-paper", "--assessment-prompt", "assessment-v1"]


class _Captured(Exception):
    pass


def _capture(seen: list[Any]) -> Any:
    def fake(opts: Any, *args: Any, **kwargs: Any) -> Any:
        seen.append(opts)
        raise _Captured

    return fake


@pytest.mark.parametrize(
    "command",
    [
        ["inspect", *PROMPTS, "--robot", "sim"],
        ["inspect", "--prompt", "proposal-paper", "--assessment-prompt", "assessment-v1"],
        ["demo", *PROMPTS],
    ],
)
def test_inspect_and_demo_pass_each_roles_prompt(
    command: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from culvert_vision.app import launch

    seen: list[Any] = []
    monkeypatch.setattr(launch, "start", _capture(seen))
    res = CliRunner().invoke(build_app(), command)
    assert isinstance(res.exception, _Captured), res.output
    (opts,) = seen
    assert (opts.vlm.proposal_prompt, opts.vlm.assessment_prompt) == (
        "proposal-paper",
        "assessment-v1",
    )


@pytest.mark.parametrize(
    "command",
    [
        ["ros2", "sim-mission", *PROMPTS, "--robot", "sim"],
        ["ros2", "inspect", "--length", "10", *PROMPTS],
    ],
)
def test_the_ros2_mission_commands_pass_each_roles_prompt(
    command: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    sim_mission = pytest.importorskip("culvert_vision.ros2.sim_mission")
    seen: list[Any] = []
    monkeypatch.setattr(sim_mission, "run_sim_mission", _capture(seen))
    res = CliRunner().invoke(build_app(), command)
    assert isinstance(res.exception, _Captured), res.output
    (opts,) = seen
    assert (opts.vlm.proposal_prompt, opts.vlm.assessment_prompt) == (
        "proposal-paper",
        "assessment-v1",
    )
    if "--robot" in command:
        assert opts.robot.profile == "sim"
