"""The archive in a real browser: Debian's headless Chromium driven through its chromedriver
(selenium), against the app served by uvicorn on 127.0.0.1. A reviewer signs in, reviews an
inspection in the form, and sees the reviewer metrics change; hostile text stays text."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from web_helpers import PASSWORDS, WebArchive, build_archive, hostile_run, real_server

from culvert_vision.archive.web.app import create_app
from synthetic_runs import HOSTILE_RATIONALE

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not (Path(CHROMIUM).is_file() and Path(CHROMEDRIVER).is_file()),
        reason="no headless Chromium with its driver (apt-get install chromium chromium-driver)",
    ),
]


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[WebArchive, str]]:
    tmp = tmp_path_factory.mktemp("browser")
    hostile = hostile_run(tmp / "runs")
    w = build_archive(f"sqlite:///{tmp / 'archive.db'}", tmp / "store", [], hostile)
    with real_server(create_app(w.archive)) as url:
        yield w, url
    w.archive.dispose()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="cv-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--window-size=1280,1600",
        f"--user-data-dir={profile}",
    ):
        opts.add_argument(flag)
    drv = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(30)
    drv.implicitly_wait(10)  # find_element waits for the page a click navigated to
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def _text_of(drv: Any, css: str, contains: str) -> str:
    """The text of ``css`` once it contains ``contains``: a click that submits a form returns
    before the next page is there, so a plain find may read (or lose, stale) the old page."""
    from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    def ready(d: Any) -> str | None:
        text = str(d.find_element(By.CSS_SELECTOR, css).text)
        return text if contains in text else None

    ignored = (NoSuchElementException, StaleElementReferenceException)
    try:
        return str(WebDriverWait(drv, 10, ignored_exceptions=ignored).until(ready))
    except Exception as exc:
        raise AssertionError(f"{css!r} never contained {contains!r}") from exc


def _sign_in(drv: Any, url: str, user: str) -> None:
    from selenium.webdriver.common.by import By

    drv.get(url + "/login")
    drv.delete_all_cookies()
    drv.get(url + "/")  # no session: sent to the sign-in form
    assert "/login" in drv.current_url
    drv.find_element(By.ID, "username").send_keys(user)
    drv.find_element(By.ID, "password").send_keys(PASSWORDS[user])
    drv.find_element(By.ID, "sign-in").click()
    assert drv.find_element(By.ID, "culverts")  # the culverts list


def test_sign_in_review_and_see_the_metrics_change(
    browser: Any, served: tuple[WebArchive, str], tmp_path: Path
) -> None:
    from selenium.webdriver.common.by import By

    _, url = served
    _sign_in(browser, url, "sme1")
    browser.get(url + "/metrics")
    assert browser.find_element(By.ID, "overall-rar").text == "–"
    browser.find_element(By.LINK_TEXT, "Culverts").click()
    browser.find_element(By.LINK_TEXT, "synthetic").click()
    browser.find_element(By.LINK_TEXT, "review").click()
    form = browser.find_element(By.ID, "review-form")
    radios = form.find_elements(By.CSS_SELECTOR, 'input[type=radio][value="Confirmed"]')
    assert radios
    for r in radios:
        r.click()
    for r in form.find_elements(By.CSS_SELECTOR, 'input[type=radio][value="no"]'):
        r.click()
    browser.find_element(By.ID, "save-review").click()
    assert "Saved" in browser.find_element(By.ID, "saved").text
    browser.get(url + "/metrics")
    assert browser.find_element(By.ID, "overall-rar").text == "100.0 %"
    assert browser.find_element(By.ID, "overall-cc").text == "100.0 %"
    assert "SME" in browser.find_element(By.ID, "per-group").text
    browser.save_screenshot(str(tmp_path / "metrics.png"))


def test_hostile_text_stays_text_and_images_load(
    browser: Any, served: tuple[WebArchive, str]
) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    _, url = served
    _sign_in(browser, url, "insp")
    browser.get(url + "/culverts/synthetic")
    browser.find_element(By.CSS_SELECTOR, "#inspections a").click()
    assert "Culvert inspection report" in browser.title
    assert browser.execute_script("return document.querySelectorAll('script').length") == 0
    assert "pwned" not in browser.title
    assert browser.execute_script("return document.body.getAttribute('data-pwned')") is None
    assert HOSTILE_RATIONALE in browser.find_element(By.TAG_NAME, "body").text
    # close-ups come from the signed-in image route and actually decode
    imgs = browser.find_elements(By.CSS_SELECTOR, "div.closeups img")
    assert imgs
    for i in imgs:
        browser.execute_script("arguments[0].scrollIntoView()", i)
        WebDriverWait(browser, 10).until(
            lambda d, i=i: d.execute_script("return arguments[0].complete", i)
        )
    widths = [browser.execute_script("return arguments[0].naturalWidth", i) for i in imgs]
    assert all(wd > 0 for wd in widths)


def test_admin_creates_a_reviewer_who_signs_in_and_reviews(
    browser: Any, served: tuple[WebArchive, str]
) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select
    from sqlalchemy import func, select

    from culvert_vision.archive import models as m

    w, url = served
    _sign_in(browser, url, "admin")
    browser.find_element(By.LINK_TEXT, "Admin").click()
    browser.find_element(By.ID, "nu-username").send_keys("newrev")
    browser.find_element(By.ID, "nu-display").send_keys("New <b>Reviewer</b>")
    Select(browser.find_element(By.ID, "nu-role")).select_by_value("reviewer")
    browser.find_element(By.ID, "nu-group").send_keys("NAE")
    browser.find_element(By.ID, "nu-password").send_keys("new-reviewer-pw")
    browser.find_element(By.ID, "create-user").click()
    _text_of(browser, "#admin-message", "User newrev created.")
    row = browser.find_element(By.ID, "user-newrev")
    assert "New <b>Reviewer</b>" in row.text  # markup shown as text
    browser.find_element(By.CSS_SELECTOR, "nav.top button.link").click()  # sign out
    _text_of(browser, "#sign-in", "")
    assert "/login" in browser.current_url
    browser.find_element(By.ID, "username").send_keys("newrev")
    browser.find_element(By.ID, "password").send_keys("new-reviewer-pw")
    browser.find_element(By.ID, "sign-in").click()
    _text_of(browser, "nav.top", "newrev · reviewer (NAE)")
    assert not browser.find_elements(By.LINK_TEXT, "Admin")
    browser.find_element(By.LINK_TEXT, "synthetic").click()
    browser.find_element(By.LINK_TEXT, "review").click()
    form = browser.find_element(By.ID, "review-form")
    radios = form.find_elements(By.CSS_SELECTOR, 'input[type=radio][value="Not Confirmed"]')
    assert radios
    for r in radios:
        r.click()
    browser.find_element(By.ID, "save-review").click()
    _text_of(browser, "#saved", "Saved")
    with w.archive.session() as s:
        uid = s.scalar(select(m.User.id).where(m.User.username == "newrev"))
        n = s.scalar(
            select(func.count())
            .select_from(m.FindingReview)
            .where(m.FindingReview.reviewer_id == uid, m.FindingReview.verdict == "Not Confirmed")
        )
        assert n == len(radios)
        log = s.scalars(select(m.AuditEntry.action).where(m.AuditEntry.target == "user:newrev"))
        assert list(log) == ["user.create"]
