"""report --pdf's print layout, checked on the pages Debian's headless Chromium prints: on
Letter and A4 no kept block (panel, table, entry, figure) is split across pages or runs off
the page, every finding has its compact entry before the appendix, and every page carries the
mission id and its page number."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.findings import load_findings
from culvert_vision.report.printing import css_string, print_css, write_print_pdf
from culvert_vision.report.render import ReportPage, build_report_page, find_browser
from culvert_vision.runfolder import read_run
from synthetic_runs import write_synthetic_run

browser = pytest.mark.skipif(
    find_browser() is None,
    reason="no headless Chromium (apt-get install chromium, or set CULVERT_VISION_CHROMIUM)",
)


@pytest.fixture(scope="module")
def long_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60 m run with 12 findings of two close-ups each: a report of several pages."""
    return write_synthetic_run(
        tmp_path_factory.mktemp("print") / "run",
        seed=5,
        n_defects=12,
        length_m=60.0,
        closeups_per_finding=2,
    )


@pytest.fixture(scope="module")
def page(long_run: Path) -> ReportPage:
    """The report's page with its condition coding (the table the screen layout clipped)."""
    from culvert_vision.condition.export import code_run_for_report

    run = read_run(long_run)
    condition, _ = code_run_for_report(run)
    assert condition is not None
    return build_report_page(run, condition=condition)


@pytest.mark.browser
@browser
@pytest.mark.parametrize("paper", ["letter", "a4"])
def test_the_printed_report_keeps_every_block_whole_on_its_page(
    long_run: Path, page: ReportPage, paper: str, tmp_path: Path
) -> None:
    pytest.importorskip("pdfplumber")
    from culvert_vision.report.pdfcheck import check_printed_report

    pdf = write_print_pdf(page, tmp_path / "report.pdf", paper=paper, probe=True)
    assert pdf is not None
    c = check_printed_report(pdf, page.mission_id)
    assert not c.problems, c.problems
    n = len(load_findings(long_run).findings)
    # every finding has its entry before the appendix and its section in it
    assert {f"f{i}" for i in range(1, n + 1)} <= set(c.blocks)
    assert {f"a{i}" for i in range(1, n + 1)} <= set(c.blocks)
    assert c.appendix_page is not None
    assert all(c.blocks[f"f{i}"]["open"][0] < c.appendix_page for i in range(1, n + 1))
    # summary, condition and map come first, then the entries
    assert {"summary", "condition", "map"} <= set(c.blocks)
    assert c.blocks["summary"]["open"][0] == 1
    assert c.blocks["map"]["close"][0] <= c.blocks["f1"]["open"][0]
    assert c.pages_before_appendix <= 6, c.pages_before_appendix
    assert [p.name for p in tmp_path.iterdir()] == ["report.pdf"]  # the print page is removed


@pytest.mark.browser
@browser
def test_report_cli_prints_a4(long_run: Path) -> None:
    res = CliRunner().invoke(build_app(), ["report", str(long_run), "--pdf", "--paper", "A4"])
    assert res.exit_code == 0, res.output
    assert "(a4)" in res.output and (long_run / "report.pdf").read_bytes()[:5] == b"%PDF-"


def test_a_bad_paper_is_refused_with_the_choices(long_run: Path) -> None:
    res = CliRunner().invoke(build_app(), ["report", str(long_run), "--pdf", "--paper", "A5"])
    assert res.exit_code == 2 and "letter, a4" in res.output


def test_the_running_header_carries_the_mission_id_safely(page: ReportPage) -> None:
    css = print_css(page, "a4")
    assert "size:A4" in css and f'"Mission {css_string(page.mission_id)}"' in css
    assert 'counter(page) " of " counter(pages)' in css
    # a hostile culvert name cannot end the CSS string or the style element
    assert css_string('x"}</style><script>') == 'x\\"}\\3c /style>\\3c script>'
    with pytest.raises(ValueError, match="paper"):
        print_css(page, "a5")
