"""The run-folder integrity check: a journal cut mid-line, a journal without its mission_end
beside findings.json, and files that differ from their recorded sha256 are damage; a line torn
by a kill that a resume follows is not. ``report``, ``evaluate``, ``history`` and ``export``
warn on the console; ``archive import`` and ``push`` refuse (tests/archive)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.runfolder import RunFolderDamaged, check_run_folder, require_intact
from synthetic_runs import write_synthetic_run


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_run(
        tmp_path_factory.mktemp("integrity") / "run", seed=4, n_defects=3, length_m=10.0,
        frame_size=(160, 90), closeup_size=(153, 128),
    )  # fmt: skip


@pytest.fixture
def run(intact: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(intact, tmp_path / "run"))


def _lines(run: Path) -> list[bytes]:
    return (run / "journal.jsonl").read_bytes().splitlines(keepends=True)


def test_an_intact_run_passes(intact: Path) -> None:
    state = require_intact(intact)
    assert state.ok and state.problems == [] and state.notes == []


def test_a_journal_cut_mid_line_is_damage(run: Path) -> None:
    data = (run / "journal.jsonl").read_bytes()
    (run / "journal.jsonl").write_bytes(data[: len(data) // 2 + 5])
    with pytest.raises(RunFolderDamaged) as err:
        require_intact(run)
    msg = str(err.value)
    assert "ends mid-line" in msg and "no mission_end" in msg
    assert "inspect --resume" in msg and "\n" not in msg


def test_a_journal_cut_at_a_line_end_lacks_its_mission_end(run: Path) -> None:
    lines = _lines(run)
    (run / "journal.jsonl").write_bytes(b"".join(lines[: len(lines) // 2]))
    state = check_run_folder(run)
    assert len(state.problems) == 1 and "no mission_end" in state.problems[0]


def test_a_changed_frame_is_damage_a_missing_one_a_note(run: Path) -> None:
    frames = sorted((run / "frames").glob("W*.png"))
    frames[0].write_bytes(frames[0].read_bytes() + b"\0")
    frames[1].unlink()
    state = check_run_folder(run)
    assert len(state.problems) == 1 and f"frames/{frames[0].name}" in state.problems[0]
    assert state.notes and f"frames/{frames[1].name}" in state.notes[0]


def test_a_line_torn_by_a_kill_then_resumed_is_not_damage(run: Path) -> None:
    lines = _lines(run)
    k = len(lines) // 2
    resume = json.dumps({"seq": 999, "type": "resume", "t_sim_s": 1.0, "warnings": []}) + "\n"
    torn = [*lines[:k], lines[k][:20] + b"\n", resume.encode(), *lines[k:]]
    (run / "journal.jsonl").write_bytes(b"".join(torn))
    assert check_run_folder(run).ok
    # the same torn line without a resume after it is garbled, not recovered
    (run / "journal.jsonl").write_bytes(b"".join([*lines[:k], lines[k][:20] + b"\n", *lines[k:]]))
    (state,) = [check_run_folder(run)]
    assert len(state.problems) == 1 and "garbled" in state.problems[0]


@pytest.mark.parametrize(
    "args",
    [
        ["evaluate", "{run}"],
        ["history", "{run}", "{intact}", "--any-culvert"],
        ["export", "mcap", "{run}", "--out", "{tmp}/run.mcap"],
    ],
)
def test_commands_that_read_a_damaged_run_warn_on_the_console(
    run: Path, intact: Path, tmp_path: Path, args: list[str]
) -> None:
    data = (run / "journal.jsonl").read_bytes()
    (run / "journal.jsonl").write_bytes(data[: len(data) - 40])  # the last line cut
    argv = [a.format(run=run, intact=intact, tmp=tmp_path) for a in args]
    res = CliRunner().invoke(build_app(), argv)
    out = " ".join(res.output.split())
    assert "warning:" in out and "ends mid-line" in out and "inspect --resume" in out, out
