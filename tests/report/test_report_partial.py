"""Partial failure stays partial: a close-up that cannot be read costs its own finding's
measurement (said on the console and in the report, beside that finding), never the others';
the condition coding's derived files are rewritten or removed, never left stale; a culvert
file the user named that cannot be read is exit code 2 with nothing changed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.render import write_report
from synthetic_runs import write_synthetic_run


def _measured(run: Path) -> dict[str, str | None]:
    doc = json.loads((run / "condition.json").read_text())
    return {f["finding"]: (f.get("measurement") or {}).get("closeup") for f in doc["findings"]}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_run(
        tmp_path_factory.mktemp("partial") / "run", seed=3, n_defects=5,
        frame_size=(320, 180), closeup_size=(306, 256),
    )  # fmt: skip


@pytest.fixture
def run(small_run: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(small_run, tmp_path / "run"))


def test_one_unreadable_closeup_costs_only_its_own_measurement(run: Path) -> None:
    write_report(run)
    before = _measured(run)
    assert len([v for v in before.values() if v]) >= 3
    victim, closeup = next((k, v) for k, v in before.items() if v)
    (run / closeup).write_bytes(np.random.default_rng(5).bytes(5000))  # random bytes

    told: list[str] = []
    html = write_report(run, warn=told.append).read_text(encoding="utf-8")
    after = _measured(run)
    assert after[victim] is None
    assert {k: v for k, v in after.items() if k != victim} == {
        k: v for k, v in before.items() if k != victim
    }
    assert len(told) == 1 and victim in told[0] and closeup in told[0]
    # beside the finding: its condition block carries the note
    block = html[html.index(f'id="finding-{victim}"') :]
    assert "cannot be read" in block[: block.index("</section>")]
    doc = json.loads((run / "condition.json").read_text())
    (coded,) = [f for f in doc["findings"] if f["finding"] == victim]
    assert any("cannot be read" in n for n in coded["notes"])


def test_derived_files_are_rewritten_or_removed_never_stale(
    run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_report(run, culvert="condition-check")  # a description with a site: GeoJSON
    assert (run / "findings.geojson").is_file()
    write_report(run)  # the run's own (no site): the earlier GeoJSON goes
    assert not (run / "findings.geojson").exists()
    assert (run / "condition.json").is_file()

    import culvert_vision.condition.run as crun

    def broken(*_a: object, **_k: object) -> None:
        raise ValueError("a fit that does not converge")

    monkeypatch.setattr(crun, "assess_run", broken)
    told: list[str] = []
    html = write_report(run, warn=told.append).read_text(encoding="utf-8")
    assert not (run / "condition.json").exists() and not (run / "condition_elements.csv").exists()
    assert told and "condition coding failed" in told[0] and "removed the earlier" in told[0]
    assert "condition coding failed" in html


def test_report_with_a_binary_culvert_file_is_exit_2_and_changes_nothing(
    run: Path, tmp_path: Path
) -> None:
    write_report(run)
    stamp = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.is_file()}
    binary = tmp_path / "culvert.yaml"
    binary.write_bytes(np.random.default_rng(1).bytes(3000))
    res = CliRunner().invoke(build_app(), ["report", str(run), "--culvert", str(binary)])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "binary file" in res.output and "culvert.yaml" in res.output
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir() if p.is_file()} == stamp
