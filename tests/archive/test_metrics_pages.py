"""The whole-archive metrics page, its API and its downloads, on SQLite and PostgreSQL: the
page and ``/api/metrics`` show the summary and one page of scenes (the newest inspections
first, ``offset``/``limit`` to walk the rest, which adds up to every scene exactly once); the
CSV and JSON downloads hold every scene; and the cache's fingerprint (revision 0006's version)
sees a change made by plain SQL that leaves ``updated_at`` alone."""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from review_rows import add_culvert, add_inspection
from sqlalchemy import select, update
from web_helpers import client_for, sign_in

from culvert_vision.archive import models as m
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.web.app import create_app

PASSWORD = "metrics-pages-password-1"


@pytest.fixture
def archive(db_url: str, tmp_path: Path) -> Iterator[Archive]:
    """Twelve inspections reviewed by three reviewers (two groups and one without)."""
    a = init_archive(db_url, tmp_path / "store")
    rng = np.random.default_rng(20261215)
    with a.session() as s:
        add_culvert(s)
        for k in range(12):
            add_inspection(s, rng, k)
        accounts.create_user(s, "boss", PASSWORD, "admin")
        users = [
            accounts.create_user(s, f"rev{k}", PASSWORD, "reviewer", group=g)
            for k, g in enumerate(["NAE", "SME", None])
        ]
        s.flush()
        findings = s.execute(select(m.Finding.id, m.Finding.inspection_id, m.Finding.scene)).all()
        for u in users:
            for fid, _, _ in findings:
                if rng.random() < 0.8:
                    score = int(rng.integers(1, 4)) if rng.random() < 0.7 else None
                    rv.save_finding_review(s, u, fid, str(rng.choice(m.VERDICTS)), score)
            for iid, scene in sorted({(iid, scene) for _, iid, scene in findings}):
                if rng.random() < 0.6:
                    rv.save_scene_review(s, u, iid, scene, bool(rng.random() < 0.3))
    try:
        yield a
    finally:
        a.dispose()


def _client(a: Archive, name: str) -> Any:
    return sign_in(client_for(create_app(a)), name, PASSWORD)


def test_pages_of_scenes_add_up_to_every_scene_once(archive: Archive) -> None:
    c = _client(archive, "boss")
    with archive.session() as s:
        full = rv.metrics_of(s)
    total = len(full["per_scene"])
    assert total > 40, "too few scenes to need several pages"
    seen: list[tuple[Any, ...]] = []
    offset: int | None = 0
    while offset is not None:
        page = c.get("/api/metrics", params={"offset": offset, "limit": 7}).json()
        assert page["scenes"] == total and page["scene_offset"] == offset
        assert 1 <= len(page["per_scene"]) <= 7
        assert page["prev_offset"] == (None if offset == 0 else max(0, offset - 7))
        # The summary is the whole archive's, whatever the page.
        assert page["per_group"] == json.loads(json.dumps(full["per_group"]))
        assert page["overall"] == pytest.approx(full["overall"])
        seen += [(x["inspection"], x["group"], x["scene"]) for x in page["per_scene"]]
        offset = page["next_offset"]
    assert len(seen) == len(set(seen)) == total
    assert [x[0] for x in seen] == sorted((x[0] for x in seen), reverse=True)  # newest first
    want = {(x["group"], x["scene"]): x for x in full["per_scene"]}
    assert {(g, sc) for _, g, sc in seen} == set(want)
    assert c.get("/api/metrics", params={"limit": 0}).status_code == 422
    assert c.get("/api/metrics", params={"limit": rv.MAX_SCENE_PAGE + 1}).status_code == 422
    assert c.get("/api/metrics", params={"offset": -1}).status_code == 422


def test_the_page_shows_one_page_of_scenes_with_links(archive: Archive) -> None:
    c = _client(archive, "boss")
    html = c.get("/metrics", params={"limit": 10}).text
    table = html.split('id="per-scene"', 1)[1].split("</table>", 1)[0]
    assert table.count("<tr>") == 1 + 10  # the header and ten scenes
    assert "offset=10&amp;limit=10" in html and 'rel="prev"' not in html
    assert re.search(r'href="/metrics\?inspection=\d+"', table)
    assert "Scenes 1–10 of" in html
    last = c.get("/api/metrics", params={"limit": 10}).json()["scenes"] - 1
    html = c.get("/metrics", params={"limit": 10, "offset": last}).text
    assert 'rel="prev"' in html and 'rel="next"' not in html
    # one inspection's page: its scenes only, and still the summary of that inspection
    hit = re.search(r'href="/metrics\?inspection=(\d+)"', table)
    assert hit is not None
    iid = int(hit.group(1))
    one = c.get("/api/metrics", params={"inspection": iid, "limit": 1000}).json()
    assert one["per_scene"] and {x["inspection"] for x in one["per_scene"]} == {iid}
    assert one["scenes"] == len(one["per_scene"]) and one["next_offset"] is None
    assert c.get(f"/metrics?inspection={iid}").status_code == 200


def test_downloads_hold_every_scene(archive: Archive) -> None:
    c = _client(archive, "boss")
    with archive.session() as s:
        full = rv.metrics_of(s)
    rows = list(csv.reader(io.StringIO(c.get("/downloads/metrics.csv").text)))
    assert rows[0] == ["level", "group", "scene", "rar", "cc", "dds", "inspection"]
    levels = [r[0] for r in rows[1:]]
    assert levels.count("scene") == len(full["per_scene"])
    assert levels.count("group") == len(full["per_group"]) and levels[-1] == "overall"
    data = json.loads(c.get("/downloads/metrics.json").text)
    got = sorted((x["group"], x["scene"], x["rar"], x["cc"], x["dds"]) for x in data["per_scene"])
    assert got == sorted(
        (x["group"], x["scene"], x["rar"], x["cc"], x["dds"]) for x in full["per_scene"]
    )
    assert data["per_group"].keys() == full["per_group"].keys()
    assert set(data["per_reviewer"]) == {"rev0", "rev1", "rev2"}
    # a reviewer's download names only their own reviewer row
    mine = json.loads(_client(archive, "rev1").get("/downloads/metrics.json").text)
    assert set(mine["per_reviewer"]) == {"rev1"} and len(mine["per_scene"]) == len(got)


def test_the_cache_sees_a_change_made_by_plain_sql(archive: Archive) -> None:
    c = _client(archive, "boss")
    before = c.get("/api/metrics").json()
    assert c.get("/api/metrics").json() == before  # from the cache
    with archive.session() as s:  # a script's own SQL: every verdict Confirmed, no updated_at
        s.execute(update(m.FindingReview).values(verdict="Confirmed"))
    after = c.get("/api/metrics").json()
    assert after["overall"]["rar"] == pytest.approx(1.0)
    assert before["overall"]["rar"] < 1.0
