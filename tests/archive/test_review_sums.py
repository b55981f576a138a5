"""The running sums of the reviews (revision 0004's ``review_sums``, kept by triggers): after
every kind of change (reviews created, changed and deleted through the app's functions, through
plain SQL and by cascades; reviewers changing group; users, inspections and findings removed)
the metrics read from the sums equal the metrics added up from the reviews themselves (every
scene's scores and every count exactly, the means over scenes, which the database averages, to
a relative 1e-12), and the table holds exactly the sums of the stored reviews. On SQLite and on
PostgreSQL; and the migration backfills an archive that already holds reviews."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from review_rows import GROUPS, add_culvert, add_inspection, add_reviewer
from sqlalchemy import delete, func, inspect, select, update
from sqlalchemy.orm import Session, sessionmaker

from culvert_vision.archive import models as m
from culvert_vision.archive.db import (
    Archive,
    current_revision,
    downgrade,
    head_revision,
    init_archive,
    make_engine,
    upgrade,
)
from culvert_vision.archive.services import reviews as rv

HALVES = {"Confirmed": 2, "Partially Confirmed": 1, "Not Confirmed": 0}


def expected_sums(s: Session) -> Counter[tuple[Any, ...]]:
    """What ``review_sums`` must hold, added up in Python from the stored reviews."""
    out: Counter[tuple[Any, ...]] = Counter()
    for rid, iid, scene, verdict, score in s.execute(
        select(
            m.FindingReview.reviewer_id,
            m.Finding.inspection_id,
            m.Finding.scene,
            m.FindingReview.verdict,
            m.FindingReview.description_score,
        ).join(m.Finding, m.Finding.id == m.FindingReview.finding_id)
    ):
        for col, v in (
            ("rois", 1),
            ("agreed_halves", HALVES[verdict]),
            ("descriptions", score is not None),
            ("score_sum", score or 0),
        ):
            out[(rid, iid, scene, col)] += int(v)
    for rid, iid, scene, missed in s.execute(
        select(
            m.SceneReview.reviewer_id,
            m.SceneReview.inspection_id,
            m.SceneReview.scene,
            m.SceneReview.missed,
        )
    ):
        out[(rid, iid, scene, "scene_answers")] += 1
        out[(rid, iid, scene, "missed")] += int(missed)
    return out


def by_group(s: Session, sums: Counter[tuple[Any, ...]]) -> Counter[tuple[Any, ...]]:
    """Reviewers' sums added up per their group (as it is now)."""
    group = {u.id: u.reviewer_group or rv.NO_GROUP for u in s.scalars(select(m.User))}
    out: Counter[tuple[Any, ...]] = Counter()
    for (rid, iid, scene, col), v in sums.items():
        out[(group[rid], iid, scene, col)] += v
    return out


def stored_sums(s: Session, table: Any) -> tuple[Counter[tuple[Any, ...]], set[Any]]:
    """A sums table's content (zero entries left out) and its keys."""
    out: Counter[tuple[Any, ...]] = Counter()
    keys = set()
    for r in s.scalars(select(table)).all():
        key = (getattr(r, "reviewer_id", None) or r.reviewer_group, r.inspection_id, r.scene)
        keys.add(key)
        for col in rv.SUMS:
            if getattr(r, col):
                out[(*key, col)] = getattr(r, col)
    return out, keys


def check_exact(s: Session, subset: list[int]) -> None:
    """The sums are the stored reviews' sums (no row without an answer), and the metrics
    read from them equal those added up from the reviews, whole and for ``subset``."""
    want = +expected_sums(s)
    got, keys = stored_sums(s, m.ReviewSums)
    assert got == want
    assert keys == {k[:3] for k in want}, "a row without any answer was left behind"
    group = {u.id: u.reviewer_group or rv.NO_GROUP for u in s.scalars(select(m.User))}
    assert {(r.reviewer_id, r.reviewer_group) for r in s.scalars(select(m.ReviewSums))} <= set(
        group.items()
    ), "a reviewer's rows name an old group"
    got, keys = stored_sums(s, m.ReviewGroupSums)
    assert got == by_group(s, want)
    assert keys == {k[:3] for k in by_group(s, want)}
    assert_same_metrics(rv.metrics_of(s), rv.metrics_from_reviews(s))
    assert_same_metrics(
        rv.metrics_of(s, inspection_ids=subset), rv.metrics_from_reviews(s, inspection_ids=subset)
    )


def assert_same_metrics(fast: dict[str, Any], ref: dict[str, Any]) -> None:
    """The metrics from the sums against the reference: every scene's row and every count
    (scenes, answers) equal exactly; the means over scenes (groups, reviewers, overall) to a
    relative 1e-12, because the database averages them (SQL AVG over the sums' rows) in its
    own order, and a float sum in another order differs in its last digits."""
    assert fast["per_scene"] == ref["per_scene"]
    assert fast["answers"] == ref["answers"] and fast["unanswered"] == ref["unanswered"]
    assert fast["scenes"] == len(ref["per_scene"])
    for part in ("per_group", "per_reviewer"):
        assert list(fast[part]) == list(ref[part]), part
        for name, want in ref[part].items():
            assert fast[part][name].keys() == want.keys()
            for k, x in want.items():
                close(fast[part][name][k], x, (part, name, k))
    assert fast["overall"].keys() == ref["overall"].keys()
    for k, x in ref["overall"].items():
        close(fast["overall"][k], x, ("overall", k))


def close(got: Any, want: Any, where: Any) -> None:
    """Floats to a relative 1e-12; counts, names and None exactly."""
    if isinstance(want, float) and isinstance(got, float):
        assert math.isclose(got, want, rel_tol=1e-12), (where, got, want)
    else:
        assert got == want and type(got) is type(want), (where, got, want)


def check_review_score(s: Session) -> None:
    """Against ``review-score``'s own maths on the stored answers: every scene's scores equal
    to the last digit; the means over scenes (groups, reviewers) up to the order and the
    rounding of their sums."""
    fast, slow = rv.metrics_of(s), rv.metrics(rv.stored_answers(s))
    assert fast["answers"] == slow["answers"]
    key = lambda x: (x["group"], x["scene"])  # noqa: E731
    assert fast["per_scene"] == sorted(slow["per_scene"], key=key)
    for part in ("per_group", "per_reviewer"):
        assert fast[part].keys() == slow[part].keys()
        for g, v in slow[part].items():
            for k, x in v.items():
                y = fast[part][g][k]
                exact = x is None or y is None or isinstance(x, str)
                assert y == x if exact else y == pytest.approx(x, rel=1e-12), (part, g, k)


def random_step(s: Session, rng: np.random.Generator, counter: Iterator[int]) -> str:
    """One random change to the reviews, the reviewers or the inspections; its name."""
    users = s.scalars(select(m.User).order_by(m.User.id)).all()
    findings = s.execute(select(m.Finding.id, m.Finding.inspection_id, m.Finding.scene)).all()
    fr_ids = s.scalars(select(m.FindingReview.id)).all()
    sr_ids = s.scalars(select(m.SceneReview.id)).all()
    pick = lambda seq: seq[int(rng.integers(len(seq)))]  # noqa: E731
    op = str(
        rng.choice(
            [
                "review",
                "review",
                "review",
                "scene",
                "scene",
                "delete_review",
                "delete_scene",
                "sql_update",
                "sql_delete",
                "group",
                "delete_user",
                "delete_inspection",
                "delete_finding",
            ],
            p=[0.2, 0.15, 0.1, 0.12, 0.08, 0.07, 0.05, 0.06, 0.04, 0.06, 0.03, 0.02, 0.02],
        )
    )
    if op == "review" and findings:
        score = int(rng.integers(1, 4)) if rng.random() < 0.7 else None
        verdict = str(rng.choice(m.VERDICTS))
        rv.save_finding_review(s, pick(users), pick(findings)[0], verdict, score)
    elif op == "scene" and findings:
        _, iid, scene = pick(findings)
        rv.save_scene_review(s, pick(users), iid, scene, bool(rng.random() < 0.3))
    elif op == "delete_review" and fr_ids:
        row = s.get(m.FindingReview, pick(fr_ids))
        s.delete(row)
    elif op == "delete_scene" and sr_ids:
        s.execute(delete(m.SceneReview).where(m.SceneReview.id == pick(sr_ids)))
    elif op == "sql_update" and fr_ids:
        # Around the save functions: a script's own UPDATE (verdict, score, even the finding).
        rid = pick(fr_ids)
        values: dict[str, Any] = {"verdict": str(rng.choice(m.VERDICTS))}
        if rng.random() < 0.5:
            values["description_score"] = None
        mine = s.get(m.FindingReview, rid)
        assert mine is not None
        taken = set(
            s.scalars(
                select(m.FindingReview.finding_id).where(
                    m.FindingReview.reviewer_id == mine.reviewer_id
                )
            )
        )
        free = [f for f, _, _ in findings if f not in taken]
        if free and rng.random() < 0.5:
            values["finding_id"] = pick(free)
        s.execute(update(m.FindingReview).where(m.FindingReview.id == rid).values(**values))
        if rng.random() < 0.5 and sr_ids:
            s.execute(
                update(m.SceneReview)
                .where(m.SceneReview.id == pick(sr_ids))
                .values(missed=bool(rng.random() < 0.5))
            )
    elif op == "sql_delete" and fr_ids:
        some = [pick(fr_ids) for _ in range(3)]
        s.execute(delete(m.FindingReview).where(m.FindingReview.id.in_(some)))
    elif op == "group":
        pick(users).reviewer_group = GROUPS[int(rng.integers(len(GROUPS)))]
    elif op == "delete_user" and len(users) > 2:
        s.delete(pick(users))  # its reviews go by ON DELETE CASCADE
        s.flush()
        add_reviewer(s, rng, next(counter))
    elif op == "delete_inspection":
        iids = sorted({iid for _, iid, _ in findings})
        if len(iids) > 2:
            if rng.random() < 0.5:  # the ORM deletes its findings, the database the rest
                s.delete(s.get(m.Inspection, pick(iids)))
            else:  # all by ON DELETE CASCADE
                s.execute(delete(m.Inspection).where(m.Inspection.id == pick(iids)))
            s.flush()
            add_inspection(s, rng, next(counter))
    elif op == "delete_finding" and fr_ids:  # a reviewed one
        row = s.get(m.FindingReview, pick(fr_ids))
        assert row is not None
        s.execute(delete(m.Finding).where(m.Finding.id == row.finding_id))
    else:
        return "nothing"
    s.flush()
    return op


@pytest.fixture
def archive(db_url: str, tmp_path: Path) -> Iterator[Archive]:
    a = init_archive(db_url, tmp_path / "store")
    rng = np.random.default_rng(7)
    with a.session() as s:
        add_culvert(s)
        for k in range(5):
            add_reviewer(s, rng, k)
        for k in range(4):
            add_inspection(s, rng, k)
    try:
        yield a
    finally:
        a.dispose()


def test_sums_stay_exact_through_random_changes(archive: Archive) -> None:
    """A seeded sequence of 160 random changes; after each, the sums and the metrics are
    checked against the reviews (and every 20 steps against review-score's maths). Some steps
    are rolled back: the sums change with the transaction, not beside it."""
    rng = np.random.default_rng(20261215)
    counter = iter(range(100, 10_000))
    done: Counter[str] = Counter()
    for step in range(160):
        with archive.sessions() as s, s.begin():
            subset = sorted(set(s.scalars(select(m.Inspection.id)).all()))[:2]
            before, state = rv.metrics_of(s), rv.review_state(s)
            op = random_step(s, rng, counter)
            done[op] += 1
            check_exact(s, subset)
            if rv.metrics_of(s) != before:  # the cache's fingerprint sees every change
                assert rv.review_state(s) != state, op
            if step % 20 == 19:
                check_review_score(s)
            if rng.random() < 0.15:
                s.rollback()
                done["rolled back"] += 1
                with archive.sessions() as s2:
                    assert rv.metrics_of(s2) == before
                    check_exact(s2, subset)
    with archive.sessions() as s:
        n = s.scalar(select(func.count()).select_from(m.ReviewSums))
        assert n is not None and n > 10, "the sequence left too few reviews to prove much"
    # Every kind of change happened (the seed is fixed; this guards a change of the mix).
    assert {op for op in done if done[op] > 0} >= {
        "review",
        "scene",
        "delete_review",
        "delete_scene",
        "sql_update",
        "sql_delete",
        "group",
        "delete_user",
        "delete_inspection",
        "delete_finding",
        "rolled back",
    }, done


def _reviews_at_0003(url: str, rng: np.random.Generator) -> None:
    """Users, an inspection and reviews written into a database at revision 0003."""
    engine = make_engine(url)
    with sessionmaker(engine)() as s, s.begin():
        add_culvert(s)
        for k in range(4):
            add_reviewer(s, rng, k)
        s.flush()
        iids = [add_inspection(s, rng, k) for k in range(3)]
        users = s.scalars(select(m.User)).all()
        for fid in s.scalars(select(m.Finding.id)):
            for u in users:
                if rng.random() < 0.7:
                    s.add(
                        m.FindingReview(
                            finding_id=fid,
                            reviewer_id=u.id,
                            verdict=str(rng.choice(m.VERDICTS)),
                            description_score=int(rng.integers(1, 4))
                            if rng.random() < 0.6
                            else None,
                        )
                    )
        for iid in iids:
            for scene in s.scalars(
                select(m.Finding.scene).where(m.Finding.inspection_id == iid).distinct()
            ):
                for u in users:
                    if rng.random() < 0.5:
                        s.add(
                            m.SceneReview(
                                inspection_id=iid,
                                scene=scene,
                                reviewer_id=u.id,
                                missed=bool(rng.random() < 0.3),
                            )
                        )
    engine.dispose()


def test_upgrade_from_0003_backfills_and_downgrade_drops_the_sums(db_url: str) -> None:
    engine = make_engine(db_url, create_dir=True)
    upgrade(engine, "0003")
    assert not inspect(engine).has_table("review_sums")
    _reviews_at_0003(db_url, np.random.default_rng(3))
    upgrade(engine)
    assert current_revision(engine) == head_revision(engine)
    sessions = sessionmaker(engine)
    with sessions() as s:
        assert (s.scalar(select(func.count()).select_from(m.FindingReview)) or 0) > 10
        check_exact(s, [1])
        check_review_score(s)
    # Back to 0003: the table and its triggers go, reviews still save; up again backfills them.
    downgrade(engine, "0003")
    assert current_revision(engine) == "0003"
    assert not inspect(engine).has_table("review_sums")
    with sessions() as s, s.begin():
        uid = s.scalar(select(func.min(m.User.id)))
        fid = s.scalar(select(func.min(m.Finding.id)))
        s.execute(delete(m.FindingReview).where(m.FindingReview.reviewer_id == uid))
        s.add(m.FindingReview(finding_id=fid, reviewer_id=uid, verdict="Confirmed"))
    upgrade(engine)
    with sessions() as s, s.begin():
        check_exact(s, [2])
        # ... and the triggers are back.
        user = s.get(m.User, uid)
        assert user is not None and fid is not None
        rv.save_finding_review(s, user, fid, "Not Confirmed", 3)
        check_exact(s, [2])
    engine.dispose()
