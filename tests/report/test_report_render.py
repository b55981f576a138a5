from __future__ import annotations

import json
import re
import shutil
import warnings
from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.findings import load_findings
from culvert_vision.report.render import write_pdf, write_report
from synthetic_runs import write_synthetic_run


@pytest.fixture(scope="module")
def noisy_html(noisy_run: Path) -> str:
    return write_report(noisy_run).read_text(encoding="utf-8")


def test_report_is_self_contained(noisy_html: str) -> None:
    # Nothing to fetch: every src is a data URL, no stylesheet or script link, no http(s) URL.
    srcs = re.findall(r'\s(?:src|href)="([^"#][^"]*)"', noisy_html)
    assert srcs and all(s.startswith("data:image/jpeg;base64,") for s in srcs)
    assert "<link" not in noisy_html
    assert "<script" not in noisy_html
    assert not re.search(r"(?:href|src)=\"https?:", noisy_html)


def test_report_has_summary_map_and_every_finding(noisy_run: Path, noisy_html: str) -> None:
    ff = load_findings(noisy_run)
    assert '<svg class="wallmap"' in noisy_html
    for f in ff.findings:
        assert f'id="{f.anchor}"' in noisy_html  # its section
        assert f'href="#{f.anchor}"' in noisy_html  # linked from the map and the index
    # Close-ups: two per finding; each camera-1 frame embedded once, its boxes drawn over it
    # per finding (SVG), so a frame with several findings does not weigh several times.
    frames = {f.frame for f in ff.findings}
    # ... plus the measured part of a close-up with its scale bar, per measured finding.
    scale_bars = noisy_html.count('<div class="fgrid condition"><figure>')
    assert noisy_html.count("data:image/jpeg;base64,") == (
        2 * len(ff.findings) + len(frames) + scale_bars
    )
    assert noisy_html.count('<use href="#frame-') == len(ff.findings)
    assert (
        "Length covered" in noisy_html
        and "Mission time" in noisy_html
        and "simulated; " in noisy_html
    )
    truth = json.loads((noisy_run / "truth.json").read_text())
    assert noisy_html.count('class="truth"') >= len(truth["defects"])
    # Each section says what the finding is in the simulator's truth.
    n_fa = noisy_html.count("false alarm: no true defect here")
    n_hit = len(re.findall(r"defect D\d\d \(\w+\), IoU", noisy_html))
    assert n_fa >= 1 and n_hit >= 1 and n_fa + n_hit == len(ff.findings)
    # The ground-truth panel says how many of the Confirmed findings are real.
    n_conf = sum(f.label == "Confirmed" for f in ff.findings)
    if n_conf:
        m = re.search(r"\((\d+)/(\d+) Confirmed findings match a true defect\)", noisy_html)
        assert m and int(m.group(2)) == n_conf and int(m.group(1)) <= n_conf


def test_vlm_text_is_escaped(noisy_html: str) -> None:
    assert "<script>document.title" not in noisy_html
    assert "<img src=x" not in noisy_html
    assert "&lt;script&gt;document.title=&#x27;pwned&#x27;&lt;/script&gt;" in noisy_html
    assert "rust &amp; &quot;quotes&quot;" in noisy_html


def test_report_writes_csv_and_keeps_mission_records(noisy_run: Path) -> None:
    before = (noisy_run / "findings.json").read_bytes()
    write_report(noisy_run)
    assert (noisy_run / "findings.json").read_bytes() == before
    lines = (noisy_run / "findings.csv").read_text(encoding="utf-8-sig").splitlines()
    assert len(lines) == 1 + len(load_findings(noisy_run).findings)


def test_missing_images_and_unplaced_findings_do_not_break_the_report(tmp_path: Path) -> None:
    run = write_synthetic_run(
        tmp_path / "r", seed=5, n_defects=3, length_m=12.0, status="interrupted"
    )
    doc = json.loads((run / "findings.json").read_text())
    doc["findings"][0].update(x_m=None, clock=None, clock_label=None, extent=None)
    doc["findings"][1]["frame"] = "../../etc/passwd"
    doc["findings"][1]["viewpoint"] = {"feasible": False, "reason": "tilt limit <22.5°>"}
    (run / "findings.json").write_text(json.dumps(doc))
    (run / doc["findings"][2]["closeups"][0]["path"]).unlink()
    html = write_report(run).read_text()
    assert "not placed on the wall" in html
    assert "points outside the run folder" in html
    assert "unreachable: tilt limit &lt;22.5°&gt;" in html
    assert "close-up missing" in html
    assert "did not complete" in html


def test_tampered_closeup_is_flagged(tmp_path: Path) -> None:
    run = write_synthetic_run(tmp_path / "r", seed=6, n_defects=1, length_m=5.0)
    doc = json.loads((run / "findings.json").read_text())
    p = run / doc["findings"][0]["closeups"][0]["path"]
    shutil.copy(run / doc["findings"][0]["frame"], p)
    assert "sha256 differs" in write_report(run).read_text()


def test_pdf_is_skipped_with_a_message_without_an_engine(
    perfect_run: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CULVERT_VISION_CHROMIUM", "/nonexistent/chromium")
    html = write_report(perfect_run)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert write_pdf(html) is None
    assert any("PDF skipped" in str(w.message) for w in caught)
    res = CliRunner().invoke(build_app(), ["report", str(perfect_run), "--pdf"])
    assert res.exit_code == 0 and "PDF skipped" in res.output


def test_report_cli_errors_cleanly(tmp_path: Path) -> None:
    res = CliRunner().invoke(build_app(), ["report", str(tmp_path)])
    assert res.exit_code == 2
    assert "findings.json here" in " ".join(res.output.split())


def test_real_robot_run_has_no_ground_truth_parts(tmp_path: Path) -> None:
    run = write_synthetic_run(tmp_path / "r", seed=8, n_defects=2, length_m=10.0, with_truth=False)
    html = write_report(run).read_text()
    assert "Against ground truth" not in html
    assert 'class="truth"' not in html and "true defect" not in html
    assert html.count('<section class="finding"') == 2


def test_condition_blocks_render_escaped(noisy_run: Path) -> None:
    from culvert_vision.report.render import build_report_page
    from culvert_vision.report.templating import make_environment
    from culvert_vision.runfolder import read_run

    page = build_report_page(read_run(noisy_run))
    page.condition = {
        "title": "Condition",
        "rows": [("NBI", "6 <b>satisfactory</b>")],
        "note": "suggested",
    }
    page.sections[0].condition = {
        "title": "Condition CS2",
        "rows": [("crack width", "0.4 mm")],
        "figure": {"url": "data:image/jpeg;base64,AAAA", "alt": "scale bar", "caption": "bar"},
    }
    html = (
        make_environment()
        .get_template("report.html.j2")
        .render(page=page, css="", title=page.title)
    )
    assert '<h2 id="condition">Condition</h2>' in html
    assert "6 &lt;b&gt;satisfactory&lt;/b&gt;" in html and "<b>satisfactory" not in html
    assert "Condition CS2" in html and 'src="data:image/jpeg;base64,AAAA"' in html
