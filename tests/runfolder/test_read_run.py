"""Reading a whole run folder: the journal, start time, VLM call times (runfolder.run)."""

from __future__ import annotations

from pathlib import Path

from culvert_vision.runfolder import parse_time, read_journal, read_run
from synthetic_runs import write_synthetic_run


def test_torn_last_journal_line_is_noted_not_fatal(tmp_path: Path) -> None:
    run = write_synthetic_run(tmp_path / "r", n_defects=1, length_m=5.0)
    n = len((run / "journal.jsonl").read_text().splitlines())
    with (run / "journal.jsonl").open("a") as fh:
        fh.write('{"seq": 99, "type": "fra')
    contents = read_journal(run / "journal.jsonl")
    assert len(contents.entries) == n
    assert contents.warnings == [
        "journal.jsonl: dropped a partial or garbled line at the end (24 bytes; a kill mid-write)"
    ]
    rf = read_run(run)
    assert rf.started() is not None and contents.warnings[0] in rf.notes


def test_parse_time_accepts_iso_and_posix() -> None:
    a = parse_time("2026-03-14T09:30:00Z")
    b = parse_time(a.timestamp() if a else None)
    assert a is not None and a == b
    assert parse_time("yesterday") is None and parse_time(None) is None


def test_vlm_times_from_the_journal(tmp_path: Path) -> None:
    from culvert_vision.report.render import write_report
    from culvert_vision.runfolder import vlm_times

    run = write_synthetic_run(tmp_path / "r", seed=2, n_defects=2, length_m=10.0)
    rf = read_run(run)
    times = vlm_times(rf.journal)
    f = rf.findings.findings[0]
    p = times[f"propose:W{f.waypoint:02d}"]
    assert p["answered_s"] - p["requested_s"] == 45.0 and p["latency_s"] == 45.0
    a = times[f"assess:{f.id}"]
    assert a["answered_s"] - a["requested_s"] == 30.0
    html = write_report(run).read_text()
    assert "took 45.0 s" in html and "took 30.0 s" in html
    assert html.count('class="wp"') == 2  # the two waypoints' frames on the map
