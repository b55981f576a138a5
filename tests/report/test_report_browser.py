"""The report in a real browser: Debian's chromium, headless (.ci/run installs it)."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from culvert_vision.report.findings import load_findings
from culvert_vision.report.render import find_browser, run_browser, write_pdf, write_report
from synthetic_runs import HOSTILE_RATIONALE

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        find_browser() is None,
        reason="no headless Chromium (apt-get install chromium, or set CULVERT_VISION_CHROMIUM)",
    ),
]


class _Dom(HTMLParser):
    """Elements of the DOM chromium dumped after loading (and running) the page."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data: str) -> None:
        self.text.append(data)


@pytest.fixture(scope="module")
def dom(noisy_run: Path) -> tuple[_Dom, str]:
    html = write_report(noisy_run)
    res = run_browser(["--dump-dom", html.as_uri()], timeout_s=120)
    assert res.returncode == 0, res.stderr[-500:]
    d = _Dom()
    d.feed(res.stdout)
    return d, res.stdout


def test_browser_shows_map_and_every_finding(dom: tuple[_Dom, str], noisy_run: Path) -> None:
    d, _ = dom
    ids = {a.get("id") for _, a in d.tags}
    assert any(t == "svg" and "wallmap" in (a.get("class") or "") for t, a in d.tags)
    for f in load_findings(noisy_run).findings:
        assert f.anchor in ids
    links = {a.get("href") for t, a in d.tags if t == "a"}
    assert {"#" + f.anchor for f in load_findings(noisy_run).findings} <= links


def test_hostile_rationale_stays_text_in_the_browser(dom: tuple[_Dom, str]) -> None:
    d, raw = dom
    assert not any(t == "script" for t, _ in d.tags)
    assert not any("onerror" in a for _, a in d.tags)
    assert not any(t == "img" and a.get("src") == "x" for t, a in d.tags)
    assert not any("data-pwned" in a for _, a in d.tags)
    assert not re.search(r"<title>[^<]*pwned", raw)
    assert HOSTILE_RATIONALE in "".join(d.text)  # shown verbatim as text


def test_screenshot_and_pdf(noisy_run: Path, tmp_path: Path) -> None:
    html = write_report(noisy_run)
    shot = tmp_path / "report.png"
    res = run_browser(
        ["--hide-scrollbars", "--window-size=1200,1800", f"--screenshot={shot}", html.as_uri()]
    )
    assert res.returncode == 0 and shot.stat().st_size > 10_000
    pdf = write_pdf(html, tmp_path / "report.pdf")
    assert pdf is not None and pdf.read_bytes()[:5] == b"%PDF-"
