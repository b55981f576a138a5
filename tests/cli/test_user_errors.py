"""Only a UserError becomes one line and exit code 2; any other error is a bug: traceback,
exit code 1 (so a numpy bug never passes for a user's mistake)."""

from __future__ import annotations

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from culvert_vision.cli.common import user_errors
from culvert_vision.errors import ConfigError, PreflightError, UserError


def _app(exc: BaseException) -> typer.Typer:
    app = typer.Typer(pretty_exceptions_enable=False)

    @app.command()
    def go() -> None:
        with user_errors():
            raise exc

    return app


@pytest.mark.parametrize(
    "exc",
    [
        UserError("the thing is wrong: do this"),
        ConfigError("rig.yaml: base.axial_speed: unknown key"),
        PreflightError("vlm.proposer.key", "OPENAI_API_KEY is not set"),
    ],
)
def test_a_user_error_is_one_line_and_exit_2(exc: BaseException) -> None:
    res = CliRunner().invoke(_app(exc), [])
    assert res.exit_code == 2
    assert "Traceback" not in res.output and res.output.count("error:") == 1
    assert str(exc).split(":")[0] in res.output


def test_any_other_error_keeps_its_traceback_and_exits_1() -> None:
    try:
        np.zeros((2, 3)) @ np.zeros((2, 3))
    except ValueError as exc:  # a genuine numpy bug's error
        bug = exc
    res = CliRunner().invoke(_app(bug), [])
    assert res.exit_code == 1 and isinstance(res.exception, ValueError)
    assert "error:" not in res.output
