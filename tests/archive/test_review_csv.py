"""The review sheet download (``/downloads/reviews.csv``) streams: it holds each stored
verdict, description score and scene answer once (checked against the review rows read one by
one), for an admin (everything, one inspection) and a reviewer (only their own), on SQLite and
PostgreSQL; it comes in pieces; and a cell a spreadsheet would run as a formula (= + - @ at its
start: rationales, descriptions, usernames, groups) is neutralised, numbers are not."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from review_rows import add_culvert, add_inspection, add_reviewer
from sqlalchemy import select
from sqlalchemy.orm import Session
from web_helpers import sign_in

from culvert_vision.archive import models as m
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.services.accounts import create_user
from culvert_vision.report.findings import _csv_safe
from culvert_vision.report.review import SHEET_COLUMNS

FORMULAS = (
    '=HYPERLINK("http://evil.example/?"&A1,"click")',
    "+cmd|' /C calc'!A0",
    "-2 mm wide, along the joint",
    "@SUM(1+1)*cmd|' /C calc'!A0",
    "\tTab first",
    "-1.5",  # a number: stays as it is
    'a "quoted", comma\nand a second line',
    "plain text",
)


# -- what the sheet must hold, from the review rows themselves ------------------------------------
Row = tuple[str, str, str, str, str]  # reviewer, scene, item, roi_id, answer


def expected_rows(
    s: Session, *, inspection_ids: Sequence[int] | None = None, reviewer_id: int | None = None
) -> list[Row]:
    """One row per ROI verdict, per description score and per scene answer of the stored
    reviews (of the inspections, of one reviewer), read entity by entity: what the streamed
    sheet must contain, whatever order and query it uses."""
    out: list[Row] = []
    for r in s.scalars(select(m.FindingReview)):
        f = s.get(m.Finding, r.finding_id)
        assert f is not None
        user = s.get(m.User, r.reviewer_id)
        assert user is not None
        if (inspection_ids is not None and f.inspection_id not in inspection_ids) or (
            reviewer_id is not None and r.reviewer_id != reviewer_id
        ):
            continue
        out.append((user.username, f.scene, "roi", f.finding_key, rv.VERDICT_ANSWER[r.verdict]))
        if r.description_score is not None:
            out.append(
                (user.username, f.scene, "description", f.finding_key, str(r.description_score))
            )
    for sr in s.scalars(select(m.SceneReview)):
        user = s.get(m.User, sr.reviewer_id)
        assert user is not None
        if (inspection_ids is not None and sr.inspection_id not in inspection_ids) or (
            reviewer_id is not None and sr.reviewer_id != reviewer_id
        ):
            continue
        out.append((user.username, sr.scene, "scene", "", "yes" if sr.missed else "no"))
    return sorted(out)


def _unsafe(v: str) -> str:
    """A cell as it was before the formula guard put a quote in front."""
    return v[1:] if v[:1] == "'" and _csv_safe(v[1:]) == v else v


def sheet_rows(content: bytes) -> list[Row]:
    rows = csv.DictReader(io.StringIO(content.decode("utf-8")))
    return sorted(
        (_unsafe(r["reviewer"]), r["scene"], r["item"], r["roi_id"], r["answer"]) for r in rows
    )


# -- the archive ---------------------------------------------------------------------------------
PASSWORD = "a-password-for-tests"


@pytest.fixture
def archive(db_url: str, tmp_path: Path) -> Iterator[Archive]:
    """Reviewers (one named like a formula, groups like formulas), inspections whose texts are
    formulas, quotes and line breaks, and random reviews of them."""
    a = init_archive(db_url, tmp_path / "store")
    rng = np.random.default_rng(11)
    with a.session() as s:
        add_culvert(s)
        create_user(s, "boss", PASSWORD, "admin")
        create_user(s, "@sum", PASSWORD, "reviewer", group="=cmd")
        create_user(s, "-rev", PASSWORD, "reviewer", group="+SME")
        for k in range(3):
            add_reviewer(s, rng, k)
        for k in range(6):
            add_inspection(s, rng, k, FORMULAS)
        s.flush()
        users = s.scalars(select(m.User).where(m.User.role == "reviewer")).all()
        for fid, iid, scene in s.execute(
            select(m.Finding.id, m.Finding.inspection_id, m.Finding.scene)
        ):
            for u in users:
                if rng.random() < 0.7:
                    score = int(rng.integers(1, 4)) if rng.random() < 0.6 else None
                    rv.save_finding_review(s, u, fid, str(rng.choice(m.VERDICTS)), score)
                if rng.random() < 0.3:
                    rv.save_scene_review(s, u, iid, scene, bool(rng.random() < 0.3))
    try:
        yield a
    finally:
        a.dispose()


def expected(a: Archive, **kw: Any) -> list[Row]:
    with a.sessions() as s:
        return expected_rows(s, **kw)


def client(a: Archive, user: str) -> Any:
    from fastapi.testclient import TestClient

    from culvert_vision.archive.web.app import create_app

    return sign_in(TestClient(create_app(a), base_url="https://testserver"), user, PASSWORD)


def test_streamed_sheet_holds_every_review_once(archive: Archive) -> None:
    boss = client(archive, "boss")
    r = boss.get("/downloads/reviews.csv")
    assert r.status_code == 200
    assert r.headers["content-type"] == "text/csv; charset=utf-8"
    assert r.headers["content-disposition"] == 'attachment; filename="reviews.csv"'
    assert "content-length" not in r.headers  # streamed, not built whole
    assert sheet_rows(r.content) == expected(archive)
    assert r.content.count(b"\n") > 200
    with archive.sessions() as s:
        iid = s.scalars(select(m.Inspection.id).order_by(m.Inspection.id)).all()[2]
        rid = s.scalar(select(m.User.id).where(m.User.username == "@sum"))
    one = boss.get(f"/downloads/reviews.csv?inspection={iid}").content
    assert sheet_rows(one) == expected(archive, inspection_ids=[iid]) and 0 < len(one) < len(
        r.content
    )
    # A reviewer downloads their own answers only.
    mine = client(archive, "@sum").get("/downloads/reviews.csv").content
    assert sheet_rows(mine) == expected(archive, reviewer_id=rid) and 0 < len(mine) < len(r.content)
    # Nothing without a session.
    from fastapi.testclient import TestClient

    from culvert_vision.archive.web.app import create_app

    anon = TestClient(create_app(archive), base_url="https://testserver")
    got = anon.get("/downloads/reviews.csv", follow_redirects=False)
    assert got.status_code in (303, 401) and b"reviewer,group" not in got.content


def test_sheet_comes_in_pieces_of_rows(archive: Archive) -> None:
    with archive.sessions() as s:
        chunks = list(rv.sheet_csv_chunks(rv.iter_stored_answers(s), rows_per_chunk=7))
        whole = rv.sheet_csv(rv.stored_answers(s))
    assert len(chunks) > 20 and "".join(chunks) == whole
    assert all(c.count("\r\n") >= 7 for c in chunks[:-1])  # whole rows (and quoted breaks)
    assert list(rv.sheet_csv_chunks([])) == [",".join(SHEET_COLUMNS) + "\r\n"]


def test_formulas_are_neutralised_and_numbers_kept(archive: Archive) -> None:
    text = client(archive, "boss").get("/downloads/reviews.csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    cells = [v for row in rows for v in row.values()]
    for formula in FORMULAS[:5]:
        assert formula not in cells, formula
        assert "'" + formula in cells, formula
    assert "-1.5" in cells and "'-1.5" not in cells  # a number is not a formula
    assert FORMULAS[6] in cells and "plain text" in cells  # quotes, commas, breaks round-trip
    assert {"'@sum", "'-rev"} <= {r["reviewer"] for r in rows}
    assert {"'=cmd", "'+SME"} <= {r["group"] for r in rows}
    for row in rows:  # nothing else starts like a formula
        for v in row.values():
            assert v[:1] not in ("=", "+", "-", "@", "\t", "\r") or v == _csv_safe(v), v
    # Negative positions are numbers, kept as they are.
    assert any(r["x_m"].startswith("-") for r in rows)
