"""The archive's web app over the ASGI client, on SQLite and PostgreSQL: the pages and the API
show two inspections of culvert-110 with their tracks; reviews change the RAR / CC / DDS the
review-score maths computes; and the security rules hold: nothing without a session, robot
tokens only push, reviewers touch only their own reviews (403), forms without their CSRF
token are refused, SQL and markup in every text field stay inert."""

from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select, update
from web_helpers import (
    PASSWORDS,
    WebArchive,
    build_archive,
    client_for,
    csrf_of,
    make_runs,
    postgres_db,
    sign_in,
)

from culvert_vision.archive import models as m
from culvert_vision.archive.services.accounts import sign_in_wait_s
from culvert_vision.archive.web.app import WebConfig, create_app
from culvert_vision.report.review import score_sheets
from synthetic_runs import HOSTILE_RATIONALE

SQL = "x'); DROP TABLE users; --"
MARKUP = '<script>alert("pwned")</script><img src=x onerror=alert(1)>'


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], Path]:
    return make_runs(tmp_path_factory.mktemp("web-runs"))


@pytest.fixture(
    scope="module", params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]
)
def web(
    request: pytest.FixtureRequest,
    runs: tuple[list[Path], Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[WebArchive]:
    tmp = tmp_path_factory.mktemp("web-" + request.param)
    if request.param == "sqlite":
        w = build_archive(f"sqlite:///{tmp / 'archive.db'}", tmp / "store", *runs)
        yield w
        w.archive.dispose()
        return
    with postgres_db(request.getfixturevalue("postgres_server")) as url:
        w = build_archive(url, tmp / "store", *runs)
        yield w
        w.archive.dispose()


@pytest.fixture(scope="module")
def app(web: WebArchive) -> Any:
    return create_app(web.archive)


def _inspection_ids(web: WebArchive) -> dict[str, int]:
    with web.archive.session() as s:
        return dict(s.execute(select(m.Inspection.run_name, m.Inspection.id)).all())


# -- what the pages show -----------------------------------------------------------------------
def test_culvert_page_shows_the_tracks_of_two_inspections(app: Any, web: WebArchive) -> None:
    c = client_for(app, "insp")
    data = c.get("/api/culverts/culvert-110").json()
    assert [i["seq"] for i in data["inspections"]] == [0, 1]
    latest = {t["entries"][-1]["status"] for t in data["tracks"]}
    assert {"persisting", "grown", "new", "resolved"} <= latest
    html = c.get("/culverts/culvert-110").text
    assert html.count('<svg class="wallmap"') == 2  # one map per inspection
    for t in data["tracks"]:
        assert f'id="trk-{t["key"]}"' in html  # each track's row
        assert f'href="#trk-{t["key"]}"' in html  # linked from the maps
    # each map colours a track by its status in that inspection
    grown = next(t for t in data["tracks"] if t["entries"][-1]["status"] == "grown")
    second = data["inspections"][1]["id"]
    assert f'#map-{second} svg.wallmap a[href="#trk-{grown["key"]}"] .roi{{fill:#c82828' in html
    listing = c.get("/api/culverts").json()
    row = next(r for r in listing if r["id"] == "culvert-110")
    assert row["inspections"] == 2 and row["latest"]["seq"] == 1
    assert row["latest"]["track_counts"].get("new", 0) >= 1
    assert "culvert-110" in c.get("/").text
    # search: a bound, escaped LIKE over id, name, asset id and owner
    assert [r["id"] for r in c.get("/api/culverts", params={"q": "SYN"}).json()] == ["synthetic"]
    for wild in ("%", "_", "' OR 1=1 --"):
        assert c.get("/api/culverts", params={"q": wild}).json() == []
    page = c.get("/", params={"q": "110"}).text
    assert 'href="/culverts/culvert-110"' in page and 'href="/culverts/synthetic"' not in page
    assert [r["id"] for r in c.get("/api/culverts", params={"offset": 1, "limit": 1}).json()] == [
        "synthetic"
    ]


def test_culvert_page_plots_each_tracks_measured_area_over_its_inspections(
    app: Any, web: WebArchive
) -> None:
    c = client_for(app, "insp")
    data = c.get("/api/culverts/culvert-110").json()
    html = c.get("/culverts/culvert-110").text
    both = [t for t in data["tracks"] if sum(e["area_m2"] is not None for e in t["entries"]) == 2]
    assert both, "the fixture has tracks measured in both inspections"
    for t in both:
        row = html[html.index(f'id="trk-{t["key"]}"') :]
        row = row[: row.index("</tr>")]
        plot = re.search(r'<svg class="trackplot".*?</svg>', row)
        assert plot is not None, f"{t['key']}: no plot in its row"
        points = re.findall(r'<circle class="pt" cx="([\d.]+)" cy="([\d.]+)"', plot.group(0))
        titles = re.findall(r"<title>#(\d+): ([\d.]+) m", plot.group(0))
        # one point per inspection, in order, at the area each measured
        assert [int(n) for n, _ in titles] == [1, 2]
        areas = [e["area_m2"] for e in sorted(t["entries"], key=lambda e: e["seq"])]
        assert [float(a) for _, a in titles] == pytest.approx(areas, abs=5e-4)
        (x0, y0), (x1, y1) = [(float(x), float(y)) for x, y in points]
        assert x0 < x1
        # higher on the plot (smaller y) for the larger area
        assert (y1 < y0) == (areas[1] > areas[0]) or areas[0] == pytest.approx(areas[1])
    grown = next(t for t in both if t["entries"][-1]["status"] == "grown")
    assert grown["entries"][-1]["area_m2"] > grown["entries"][0]["area_m2"]


def test_inspection_page_is_the_live_report_with_linked_images(app: Any, web: WebArchive) -> None:
    c = client_for(app, "insp")
    iid = _inspection_ids(web)[web.runs[1].name]
    data = c.get(f"/api/inspections/{iid}").json()
    html = c.get(f"/inspections/{iid}").text
    assert "Culvert inspection report" in html and '<svg class="wallmap"' in html
    for f in data["findings"]:
        assert 'id="finding-' + re.sub(r"[^A-Za-z0-9_-]", "_", f["key"]) + '"' in html
    shas = set(re.findall(r'(?:src|href)="/images/([0-9a-f]{64})"', html))
    assert shas and "data:image" not in html  # linked, not embedded
    img = c.get(f"/images/{sorted(shas)[0]}")
    assert img.status_code == 200 and img.headers["content-type"] in ("image/png", "image/webp")
    assert c.get("/images/" + "0" * 64).status_code == 404  # only files of inspections


def test_downloads(app: Any, web: WebArchive) -> None:
    c = client_for(app, "insp")
    iid = _inspection_ids(web)[web.runs[0].name]
    csv_text = c.get(f"/inspections/{iid}/findings.csv").text
    assert len(csv_text.strip().splitlines()) == 1 + len(
        c.get(f"/api/inspections/{iid}").json()["findings"]
    )
    r = c.get("/downloads/culverts.csv")
    assert r.headers["content-disposition"].startswith("attachment") and "culvert-110" in r.text
    assert "per_group" in json.loads(c.get("/downloads/metrics.json").text)


# -- reviews and metrics ----------------------------------------------------------------------
def test_review_form_changes_the_metrics_by_the_review_score_maths(
    app: Any, web: WebArchive, tmp_path: Path
) -> None:
    c = client_for(app, "sme1")
    iid = _inspection_ids(web)[web.hostile_run.name]
    before = c.get(f"/api/metrics?inspection={iid}").json()
    assert "SME" not in before["per_group"]
    page = c.get(f"/inspections/{iid}/review").text
    findings = c.get(f"/api/inspections/{iid}").json()["findings"]
    form = {"csrf_token": csrf_of(page)}
    values: dict[str, list[float]] = defaultdict(list)
    scores: list[float] = []
    verdicts = ["Confirmed", "Partially Confirmed", "Not Confirmed"]
    for k, f in enumerate(findings):
        v = verdicts[k % 3]
        form[f"verdict-{f['id']}"] = v
        values[f["scene"]].append({"Confirmed": 1.0, "Partially Confirmed": 0.5}.get(v, 0.0))
        if f["description"]:
            form[f"score-{f['id']}"] = str(1 + k % 3)
            scores.append(1 + k % 3)
    scenes = sorted(values)
    form[f"missed-{scenes[0]}"] = "yes"
    for sc in scenes[1:]:
        form[f"missed-{sc}"] = "no"
    r = c.post(f"/inspections/{iid}/review", data=form, follow_redirects=True)
    assert r.status_code == 200 and "Saved" in r.text
    after = c.get(f"/api/metrics?inspection={iid}").json()["per_group"]["SME"]
    rar = sum(sum(v) / len(v) for v in values.values()) / len(values)
    assert after["rar"] == pytest.approx(rar)
    assert after["cc"] == pytest.approx((len(scenes) - 1) / len(scenes))
    assert after["scenes"] == len(scenes)
    if scores:
        assert after["dds"] is not None and 1.0 <= after["dds"] <= 3.0
    # the downloaded sheet scores the same with `review-score` (partially read as 0.5)
    sheet = tmp_path / "sme1.csv"
    sheet.write_text(c.get(f"/downloads/reviews.csv?inspection={iid}").text, encoding="utf-8")
    offline = score_sheets([sheet])["per_group"]["SME"]
    for key in ("rar", "cc", "dds"):
        assert offline[key] == pytest.approx(after[key])
    # the page shows the same figure
    html = c.get(f"/metrics?inspection={iid}").text
    assert f"{100 * rar:.1f} %" in html


def test_reviewer_cannot_see_or_alter_another_reviewers_review(app: Any, web: WebArchive) -> None:
    iid = _inspection_ids(web)[web.runs[0].name]
    fid = client_for(app, "insp").get(f"/api/inspections/{iid}").json()["findings"][0]["id"]
    one = client_for(app, "rev1")
    tok1 = one.get("/api/me").json()["csrf_token"]
    mine = one.post(
        "/api/reviews",
        json={"finding_id": fid, "verdict": "Confirmed", "description_score": 3, "comment": "ok"},
        headers={"X-CSRF-Token": tok1},
    )
    assert mine.status_code == 200, mine.text
    rid = mine.json()["id"]
    two = client_for(app, "rev2")
    tok2 = two.get("/api/me").json()["csrf_token"]
    change = {"verdict": "Not Confirmed", "comment": "mine now"}
    assert (
        two.put(f"/api/reviews/{rid}", json=change, headers={"X-CSRF-Token": tok2}).status_code
        == 403
    )
    assert two.delete(f"/api/reviews/{rid}", headers={"X-CSRF-Token": tok2}).status_code == 403
    assert two.get(f"/api/reviews/{rid}").status_code == 403
    assert rid not in {r["id"] for r in two.get("/api/reviews").json()}
    # rev2's own review of the same finding is a separate row; rev1's is untouched
    own = two.post(
        "/api/reviews",
        json={"finding_id": fid, "verdict": "Not Confirmed"},
        headers={"X-CSRF-Token": tok2},
    )
    assert own.status_code == 200 and own.json()["id"] != rid
    got = one.get(f"/api/reviews/{rid}").json()
    assert (got["verdict"], got["comment"]) == ("Confirmed", "ok")
    # the review page shows rev2 only rev2's answer
    assert 'value="Not Confirmed" checked' in two.get(f"/inspections/{iid}/review").text
    # an admin reads everyone's, and per-reviewer metrics; a reviewer only their own row
    assert {rid, own.json()["id"]} <= {
        r["id"] for r in client_for(app, "admin").get("/api/reviews").json()
    }
    assert set(two.get("/api/metrics").json()["per_reviewer"]) <= {"rev2"}
    # inspectors read but do not review
    insp = client_for(app, "insp")
    r = insp.post(
        "/api/reviews",
        json={"finding_id": fid, "verdict": "Confirmed"},
        headers={"X-CSRF-Token": insp.get("/api/me").json()["csrf_token"]},
    )
    assert r.status_code == 403


# -- security ----------------------------------------------------------------------------------
PAGES = [
    "/",
    "/culverts/culvert-110",
    "/inspections/1",
    "/inspections/1/review",
    "/metrics",
    "/downloads/reviews.csv",
    "/downloads/metrics.csv",
    "/downloads/culverts.csv",
    "/inspections/1/findings.csv",
]
API = [
    "/api/me",
    "/api/culverts",
    "/api/culverts/culvert-110",
    "/api/inspections/1",
    "/api/metrics",
    "/api/reviews",
]


def _an_image(web: WebArchive) -> str:
    with web.archive.session() as s:
        return str(s.scalar(select(m.Frame.sha256).where(m.Frame.sha256.is_not(None)).limit(1)))


def test_nothing_without_a_session(app: Any, web: WebArchive) -> None:
    c = client_for(app)
    for p in PAGES:
        r = c.get(p, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"].startswith("/login"), p
    for p in [*API, "/images/" + _an_image(web)]:
        assert c.get(p).status_code == 401, p
    c.cookies.set("__Host-cv_session", "forged.0123", domain="testserver")
    assert c.get("/api/culverts").status_code == 401
    # an expired session is no session
    s2 = client_for(app, "insp")
    assert s2.get("/api/culverts").status_code == 200
    with web.archive.session() as s:
        s.execute(update(m.AuthSession).values(expires_at=datetime.now(UTC) - timedelta(seconds=1)))
    assert s2.get("/api/culverts").status_code == 401


def test_robot_tokens_only_push(app: Any, web: WebArchive) -> None:
    c = client_for(app)
    bearer = {"Authorization": f"Bearer {web.robot_token}"}
    for p in [*PAGES, *API, "/images/" + _an_image(web)]:
        assert c.get(p, headers=bearer).status_code == 403, p
    assert c.get("/api/culverts", headers={"Authorization": "Bearer cvr_wrong"}).status_code == 401
    # a signed-in user's cookie does not push either
    u = client_for(app, "admin")
    assert u.post("/api/push", json={}).status_code == 401


def test_session_cookie_and_stored_secrets(app: Any, web: WebArchive) -> None:
    c = client_for(app)
    page = c.get("/login")
    r = c.post(
        "/login",
        data={"username": "rev1", "password": PASSWORDS["rev1"], "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    cookie = r.headers["set-cookie"]
    assert cookie.startswith("__Host-cv_session=")
    low = cookie.lower()
    assert "httponly" in low and "secure" in low and "samesite=strict" in low and "path=/" in low
    sid = cookie.split("=", 1)[1].split(";")[0].split(".")[0]
    with web.archive.session() as s:
        assert s.get(m.AuthSession, sid) is None  # only its hash is stored
        u = s.scalar(select(m.User).where(m.User.username == "rev1"))
        assert u is not None and u.password_hash.startswith("$argon2id$")
        assert PASSWORDS["rev1"] not in u.password_hash
        tok = s.scalars(select(m.ApiToken.token_hash)).all()
        assert web.robot_token not in tok and len(tok[0]) == 64
    bad = client_for(app)
    page = bad.get("/login")
    r = bad.post(
        "/login",
        data={"username": "rev1", "password": "wrong-password", "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    assert r.status_code == 401 and "cv_session" not in r.headers.get("set-cookie", "")
    assert (
        "Content-Security-Policy" in r.headers
        and "script-src" not in r.headers["Content-Security-Policy"]
    )


def test_forms_without_their_csrf_token_are_refused(app: Any, web: WebArchive) -> None:
    iid = _inspection_ids(web)[web.runs[1].name]
    c = client_for(app, "rev2")
    fid = c.get(f"/api/inspections/{iid}").json()["findings"][-1]["id"]

    def count() -> int:
        with web.archive.session() as s:
            return int(
                s.scalar(
                    select(func.count())
                    .select_from(m.FindingReview)
                    .where(m.FindingReview.finding_id == fid)
                )
                or 0
            )

    n0 = count()
    form = {f"verdict-{fid}": "Confirmed"}
    for token in (None, "wrong-token"):
        data = dict(form, **({"csrf_token": token} if token else {}))
        r = c.post(f"/inspections/{iid}/review", data=data, follow_redirects=False)
        assert r.status_code == 403 and "CSRF" in r.text
    # another session's token does not fit this session
    other = client_for(app, "rev1")
    r = c.post(
        f"/inspections/{iid}/review",
        follow_redirects=False,
        data=dict(form, csrf_token=csrf_of(other.get(f"/inspections/{iid}/review").text)),
    )
    assert r.status_code == 403
    assert (
        c.post("/api/reviews", json={"finding_id": fid, "verdict": "Confirmed"}).status_code == 403
    )
    assert c.post("/logout", data={}, follow_redirects=False).status_code == 403
    assert count() == n0
    # sign-in has its own token (a cookie and a field)
    fresh = client_for(app)
    r = fresh.post(
        "/login", data={"username": "rev1", "password": PASSWORDS["rev1"]}, follow_redirects=False
    )
    assert r.status_code == 403
    # with the token it works, and signing out ends the session
    ok = c.post(
        f"/inspections/{iid}/review",
        follow_redirects=False,
        data=dict(form, csrf_token=csrf_of(c.get(f"/inspections/{iid}/review").text)),
    )
    assert ok.status_code == 303 and count() == n0 + 1
    token = csrf_of(c.get("/").text)
    assert c.post("/logout", data={"csrf_token": token}, follow_redirects=False).status_code == 303
    assert c.get("/api/culverts").status_code == 401


def test_sql_and_markup_stay_inert(app: Any, web: WebArchive) -> None:
    iid = _inspection_ids(web)[web.hostile_run.name]
    c = client_for(app, "rev1")
    tok = c.get("/api/me").json()["csrf_token"]
    f = c.get(f"/api/inspections/{iid}").json()["findings"][0]
    for text_ in (SQL, MARKUP):
        r = c.post(
            "/api/reviews",
            json={"finding_id": f["id"], "verdict": "Confirmed", "comment": text_},
            headers={"X-CSRF-Token": tok},
        )
        assert r.status_code == 200 and r.json()["comment"] == text_  # stored as given
        sc = c.post(
            "/api/scene-reviews",
            json={"inspection_id": iid, "scene": f["scene"], "missed": False, "comment": text_},
            headers={"X-CSRF-Token": tok},
        )
        assert sc.status_code == 200 and sc.json()["comment"] == text_
    page = c.get(f"/inspections/{iid}/review").text
    assert "<script>alert" not in page and "<img src=x" not in page
    assert "&lt;script&gt;alert(&quot;pwned&quot;)&lt;/script&gt;" in page  # shown as text
    # the hostile rationale from the run folder: escaped in the review page and the report
    assert "<script>document.title" not in page
    report = c.get(f"/inspections/{iid}").text
    assert "<script" not in report and "&lt;script&gt;document.title" in report
    rationales = [x["rationale"] for x in c.get(f"/api/inspections/{iid}").json()["findings"]]
    assert HOSTILE_RATIONALE in rationales  # stored as the run wrote it
    # SQL in a sign-in name, a path and a query parameter: no effect but a refusal
    fresh = client_for(app)
    page = fresh.get("/login")
    r = fresh.post(
        "/login",
        data={"username": "admin' OR '1'='1", "password": SQL, "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    assert r.status_code == 401
    assert c.get("/api/culverts/culvert-110' OR '1'='1").status_code == 404
    assert c.get("/api/metrics", params={"culvert": "x' OR 1=1 --"}).status_code == 404
    assert c.get("/api/reviews", params={"inspection": "1 OR 1=1"}).status_code == 422
    with web.archive.session() as s:
        assert s.scalar(select(func.count()).select_from(m.User)) == 5  # the table is there


def test_sign_in_is_throttled(web: WebArchive) -> None:
    app = create_app(web.archive, WebConfig(sign_in_limit=2, sign_in_window_s=60.0))
    c = client_for(app)
    for _ in range(2):
        page = c.get("/login")
        r = c.post(
            "/login",
            data={
                "username": "rev1",
                "password": "wrong-password",
                "csrf_token": csrf_of(page.text),
            },
            follow_redirects=False,
        )
        assert r.status_code == 401
    page = c.get("/login")
    r = c.post(
        "/login",
        data={"username": "rev1", "password": PASSWORDS["rev1"], "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    assert "cv_session" not in r.headers.get("set-cookie", "")
    sign_in(client_for(app), "rev2")  # other names are not held up


def test_sign_in_wait() -> None:
    assert sign_in_wait_s([], 100.0) == 0.0
    assert sign_in_wait_s([1.0, 2.0, 3.0, 4.0], 10.0, limit=5) == 0.0
    assert sign_in_wait_s([1.0, 2.0, 3.0, 4.0, 5.0], 10.0, limit=5, window_s=60.0) == 51.0
    assert sign_in_wait_s([1.0, 2.0, 3.0, 4.0, 5.0], 70.0, limit=5, window_s=60.0) == 0.0


def test_review_api_shows_only_own_answers(app: Any, web: WebArchive) -> None:
    iid = _inspection_ids(web)[web.runs[1].name]
    one, two = client_for(app, "rev1"), client_for(app, "rev2")
    scene = one.get(f"/api/inspections/{iid}/review").json()["scenes"][0]["scene"]
    r = one.post(
        "/api/scene-reviews",
        json={"inspection_id": iid, "scene": scene, "missed": True, "comment": "a joint"},
        headers={"X-CSRF-Token": one.get("/api/me").json()["csrf_token"]},
    )
    assert r.status_code == 200
    assert r.json()["id"] in {x["id"] for x in one.get("/api/scene-reviews").json()}
    assert r.json()["id"] not in {x["id"] for x in two.get("/api/scene-reviews").json()}
    form = two.get(f"/api/inspections/{iid}/review").json()
    assert all(sc["missed"] is None or sc["scene"] != scene for sc in form["scenes"])
    assert form["scenes"][0]["frame"] is None or len(form["scenes"][0]["frame"]) == 64


def test_metrics_added_up_in_sql_equal_the_review_score_maths(web: WebArchive) -> None:
    from culvert_vision.archive.services import reviews as rv

    with web.archive.session() as s:
        fast = rv.metrics_of(s)
        slow = rv.metrics(rv.stored_answers(s))
    assert slow["answers"] > 0 and fast["answers"] == slow["answers"]

    def scenes(d: dict[str, Any]) -> dict[tuple[str, str], tuple[Any, ...]]:
        return {(x["group"], x["scene"]): (x["rar"], x["cc"], x["dds"]) for x in d["per_scene"]}

    assert scenes(fast).keys() == scenes(slow).keys()
    for k, v in scenes(slow).items():
        assert scenes(fast)[k] == pytest.approx(v)
    for part in ("per_group", "per_reviewer"):
        assert fast[part].keys() == slow[part].keys()
        for k, v in slow[part].items():
            assert fast[part][k] == pytest.approx(v)
    assert fast["overall"] == pytest.approx(slow["overall"])


def test_metrics_in_sql_equal_the_review_score_maths_on_random_reviews(web: WebArchive) -> None:
    """Random reviewers (two groups and one without), random verdicts, scores (some left
    out) and scene answers, some reviews changed afterwards: the database's sums give what
    ``review-score`` gives from the same answers, scene by scene and reviewer by reviewer."""
    from culvert_vision.archive.services import reviews as rv

    rng = np.random.default_rng(20261215)
    one = _inspection_ids(web)[web.runs[0].name]
    with web.archive.sessions() as s, s.begin():
        users = [
            m.User(username=f"rnd{i}", password_hash="x", role="reviewer", reviewer_group=g)
            for i, g in enumerate(["NAE", "NAE", "SME", "SME", None])
        ]
        s.add_all(users)
        s.flush()
        findings = s.execute(select(m.Finding.id, m.Finding.inspection_id, m.Finding.scene)).all()
        assert len(findings) > 5
        for u in users:
            for fid, _, _ in findings:
                if rng.random() < 0.7:
                    score = int(rng.integers(1, 4)) if rng.random() < 0.6 else None
                    rv.save_finding_review(s, u, fid, str(rng.choice(m.VERDICTS)), score)
            for iid, scene in sorted({(iid, scene) for _, iid, scene in findings}):
                if rng.random() < 0.5:
                    rv.save_scene_review(s, u, iid, scene, bool(rng.random() < 0.3))
        for fid, _, _ in findings[: len(findings) // 3]:  # second thoughts
            rv.save_finding_review(s, users[0], fid, "Partially Confirmed", 2)
        fast = rv.metrics_of(s)
        slow = rv.score_answers([a.as_answer() for a in rv.stored_answers(s)])
        fast_one = rv.metrics_of(s, inspection_ids=[one])
        slow_one = rv.metrics(rv.stored_answers(s, inspection_ids=[one]))
        s.rollback()  # the module's other tests see none of it

    def close(a: dict[str, Any], b: dict[str, Any]) -> bool:
        """Equal keys, equal text and None, numbers equal up to the order of summation."""
        return a.keys() == b.keys() and all(
            a[k] == b[k]
            if a[k] is None or b[k] is None or isinstance(a[k], str)
            else a[k] == pytest.approx(b[k], rel=1e-12, abs=1e-15)
            for k in a
        )

    for f, sl in ((fast, slow), (fast_one, slow_one)):
        assert f["answers"] == sl["answers"] > 0
        assert {f"rnd{i}" for i in range(5)} & set(f["per_reviewer"])
        assert [(x["group"], x["scene"]) for x in f["per_scene"]] == sorted(
            (x["group"], x["scene"]) for x in sl["per_scene"]
        )
        by_key = {(x["group"], x["scene"]): x for x in sl["per_scene"]}
        for x in f["per_scene"]:
            assert close(x, by_key[(x["group"], x["scene"])])
        assert {"NAE", "SME", rv.NO_GROUP} <= set(f["per_group"])
        for part in ("per_group", "per_reviewer"):
            assert f[part].keys() == sl[part].keys()
            for k, v in sl[part].items():
                assert close(f[part][k], v), (part, k)
        assert close(f["overall"], sl["overall"])


def test_metrics_cache_follows_every_review_change(web: WebArchive) -> None:
    from culvert_vision.archive.services import reviews as rv

    cache = rv.MetricsCache()
    iid = _inspection_ids(web)[web.hostile_run.name]
    with web.archive.session() as s:
        sme = s.scalar(select(m.User).where(m.User.username == "sme1"))
        f = s.scalar(select(m.Finding).where(m.Finding.inspection_id == iid).limit(1))
        assert sme is not None and f is not None
        before = cache.get(s, "all", None)["per_group"]["SME"]["rar"]
        assert cache.get(s, "all", None)["per_group"]["SME"]["rar"] == before  # a hit
        old = s.scalar(
            select(m.FindingReview.verdict).where(
                m.FindingReview.finding_id == f.id, m.FindingReview.reviewer_id == sme.id
            )
        )
        new = "Not Confirmed" if old != "Not Confirmed" else "Confirmed"
        rv.save_finding_review(s, sme, f.id, new)
    with web.archive.session() as s:
        after = cache.get(s, "all", None)["per_group"]["SME"]["rar"]
        assert after != before
        assert after == pytest.approx(rv.metrics_of(s)["per_group"]["SME"]["rar"])
