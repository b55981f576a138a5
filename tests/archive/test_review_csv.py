"""The review sheet download (``/downloads/reviews.csv``) streams: its bytes are those the
in-memory sheet of the previous release gave (a verbatim copy of that code is the reference
here), for an admin (everything, one inspection) and a reviewer (only their own), on SQLite and
PostgreSQL; it comes in pieces; and a cell a spreadsheet would run as a formula (= + - @ at its
start: rationales, descriptions, usernames, groups) is neutralised, numbers are not."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator, Sequence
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
from culvert_vision.archive.web import reviews as rv
from culvert_vision.archive.web.auth import create_user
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


# -- the previous release's sheet, verbatim (stored_answers + sheet_csv before streaming) ------
def legacy_stored_answers(
    s: Session,
    *,
    inspection_ids: Sequence[int] | None = None,
    reviewer_id: int | None = None,
) -> list[rv.StoredAnswer]:
    """Every stored review (of the inspections, of one reviewer) as sheet answers."""
    # Columns, not entities: a finding's row carries its whole findings.json entry, and
    # loading tens of thousands of them as objects took seconds.
    q = (
        select(
            m.FindingReview.verdict,
            m.FindingReview.description_score,
            m.Finding.scene,
            m.Finding.finding_key,
            m.Finding.x_m,
            m.Finding.clock,
            m.Finding.clock_label,
            m.Finding.rationale,
            m.Finding.description,
            m.Inspection.mission_id,
            m.User.username,
            m.User.reviewer_group,
        )
        .select_from(m.FindingReview)
        .join(m.Finding, m.FindingReview.finding_id == m.Finding.id)
        .join(m.Inspection, m.Finding.inspection_id == m.Inspection.id)
        .join(m.User, m.FindingReview.reviewer_id == m.User.id)
        .order_by(
            m.Inspection.id, m.Finding.scene, m.Finding.x_m, m.Finding.finding_key, m.User.username
        )
    )
    sq = (
        select(
            m.SceneReview.scene,
            m.SceneReview.missed,
            m.Inspection.mission_id,
            m.User.username,
            m.User.reviewer_group,
        )
        .select_from(m.SceneReview)
        .join(m.Inspection, m.SceneReview.inspection_id == m.Inspection.id)
        .join(m.User, m.SceneReview.reviewer_id == m.User.id)
        .order_by(m.Inspection.id, m.SceneReview.scene, m.User.username)
    )
    if inspection_ids is not None:
        q = q.where(m.Finding.inspection_id.in_(list(inspection_ids)))
        sq = sq.where(m.SceneReview.inspection_id.in_(list(inspection_ids)))
    if reviewer_id is not None:
        q = q.where(m.FindingReview.reviewer_id == reviewer_id)
        sq = sq.where(m.SceneReview.reviewer_id == reviewer_id)
    out: list[rv.StoredAnswer] = []
    for (
        verdict,
        dscore,
        scene,
        key,
        x_m,
        clock_h,
        clock_label,
        rationale,
        description,
        mission,
        name,
        grp,
    ) in s.execute(q):
        group = grp or rv.NO_GROUP
        clock = clock_label or (f"{clock_h:.1f} h" if clock_h is not None else "")
        out.append(
            rv.StoredAnswer(
                name,
                group,
                mission,
                scene,
                "roi",
                key,
                x_m,
                clock,
                rationale,
                rv.VERDICT_ANSWER[verdict],
                rv.VERDICT_VALUE[verdict],
            )
        )
        if dscore is not None:
            out.append(
                rv.StoredAnswer(
                    name,
                    group,
                    mission,
                    scene,
                    "description",
                    key,
                    x_m,
                    clock,
                    description or "",
                    str(dscore),
                    float(dscore),
                )
            )
    for scene, missed, mission, name, grp in s.execute(sq):
        out.append(
            rv.StoredAnswer(
                name,
                grp or rv.NO_GROUP,
                mission,
                scene,
                "scene",
                "",
                None,
                "",
                "Were significant defects missed in this scene? (yes/no)",
                "yes" if missed else "no",
                1.0 if missed else 0.0,
            )
        )
    return out


def legacy_sheet_csv(answers: Iterable[rv.StoredAnswer]) -> str:
    """Stored answers as a review sheet (``review-score`` reads it back to the same scores)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(SHEET_COLUMNS))
    w.writeheader()
    for a in answers:
        row = {
            "reviewer": a.reviewer,
            "group": a.group,
            "mission": a.mission,
            "scene": a.scene,
            "item": a.item,
            "roi_id": a.roi_id,
            "x_m": "" if a.x_m is None else f"{a.x_m:.2f}",
            "clock": a.clock,
            "text": a.text,
            "answer": a.answer,
        }
        w.writerow({k: _csv_safe(v) for k, v in row.items()})
    return buf.getvalue()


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


def legacy(a: Archive, **kw: Any) -> bytes:
    with a.sessions() as s:
        return legacy_sheet_csv(legacy_stored_answers(s, **kw)).encode("utf-8")


def client(a: Archive, user: str) -> Any:
    from fastapi.testclient import TestClient

    from culvert_vision.archive.web.app import create_app

    return sign_in(TestClient(create_app(a), base_url="https://testserver"), user, PASSWORD)


def test_streamed_sheet_is_the_previous_sheet_byte_for_byte(archive: Archive) -> None:
    boss = client(archive, "boss")
    r = boss.get("/downloads/reviews.csv")
    assert r.status_code == 200
    assert r.headers["content-type"] == "text/csv; charset=utf-8"
    assert r.headers["content-disposition"] == 'attachment; filename="reviews.csv"'
    assert "content-length" not in r.headers  # streamed, not built whole
    assert r.content == legacy(archive)
    assert r.content.count(b"\n") > 200
    with archive.sessions() as s:
        iid = s.scalars(select(m.Inspection.id).order_by(m.Inspection.id)).all()[2]
        rid = s.scalar(select(m.User.id).where(m.User.username == "@sum"))
    one = boss.get(f"/downloads/reviews.csv?inspection={iid}").content
    assert one == legacy(archive, inspection_ids=[iid]) and 0 < len(one) < len(r.content)
    # A reviewer downloads their own answers only: the same rows as before.
    mine = client(archive, "@sum").get("/downloads/reviews.csv").content
    assert mine == legacy(archive, reviewer_id=rid) and 0 < len(mine) < len(r.content)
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
