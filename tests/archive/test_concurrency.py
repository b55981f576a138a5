"""What the archive guarantees to concurrent users, enforced by the database (not by locks of
one process), on SQLite and PostgreSQL:

- reviewers saving at once on one inspection: every save lands (no deadlock, no 500 on the
  unique key when one reviewer's first save comes from two tabs at once);
- two edits of one review made from the same version: one wins, the other is refused with
  409 naming the change, never overwritten silently;
- an import and ``gc`` at once: no blob a committed inspection lists is removed;
- two servers (each its own engine and staging) on one database and one store: the same run
  pushed to both at once is one inspection, and the archive is consistent.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select
from web_helpers import real_server, sign_in

from culvert_vision.archive import gc
from culvert_vision.archive import importer as imp
from culvert_vision.archive import models as m
from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive, open_archive
from culvert_vision.archive.push import push_run
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.services.accounts import create_token, create_user
from culvert_vision.archive.web.app import WebConfig, create_app
from synthetic_runs import write_synthetic_run

PASSWORD = "reviewer-pass-123"


def small_run(root: Path, seed: int) -> Path:
    return write_synthetic_run(
        root / f"run-{seed}",
        seed=seed,
        n_defects=4,
        length_m=10.0,
        frame_size=(160, 90),
        closeup_size=(153, 128),
    )


def archive_with(db_url: str, store: Path, runs: list[Path], reviewers: int = 0) -> Archive:
    a = init_archive(db_url, store)
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 10.0, "diameter_m": 1.2})
        )
        for r in runs:
            imp.import_run(s, a.store_root, r, "synthetic")
        for k in range(reviewers):
            create_user(s, f"rev{k}", PASSWORD, "reviewer", group="NAE" if k % 2 else "SME")
    return a


def at_once(jobs: list[Callable[[], Any]], timeout: float = 120.0) -> list[Any]:
    """Run the jobs in threads started together; their results or exceptions."""
    out: list[Any] = [None] * len(jobs)
    start = threading.Barrier(len(jobs))

    def go(k: int) -> None:
        start.wait()
        try:
            out[k] = jobs[k]()
        except Exception as exc:  # returned and asserted on by the test
            out[k] = exc

    threads = [threading.Thread(target=go, args=(k,)) for k in range(len(jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout)
    return out


def test_reviewers_saving_at_once_on_one_inspection_all_land(db_url: str, tmp_path: Path) -> None:
    a = archive_with(db_url, tmp_path / "store", [small_run(tmp_path, 3)], reviewers=4)
    with a.session() as s:
        fids = list(s.scalars(select(m.Finding.id).order_by(m.Finding.id)))
        users = list(s.scalars(select(m.User).order_by(m.User.id)))
    rng = np.random.default_rng(24)
    expected: dict[tuple[int, int], str] = {}
    jobs: list[Callable[[], Any]] = []
    # each reviewer twice at once (two tabs), each save a random order of every finding
    for k, user in enumerate(users * 2):
        order = [int(f) for f in rng.permutation(fids)]

        def save(user: m.User = user, order: list[int] = order, k: int = k) -> int:
            with a.session() as s:
                for f in order:
                    rv.save_finding_review(s, user, f, "Confirmed", 2, f"tab {k}")
            return k

        jobs.append(save)
    results = at_once(jobs)
    assert not [r for r in results if isinstance(r, Exception)], results
    with a.session() as s:
        n = s.scalar(select(func.count()).select_from(m.FindingReview))
        for r in s.scalars(select(m.FindingReview)):
            expected[(r.reviewer_id, r.finding_id)] = r.comment
    assert n == len(users) * len(fids)  # one review per reviewer and finding, none lost
    assert set(expected.values()) <= {f"tab {k}" for k in range(2 * len(users))}
    rep = check_archive(a)
    assert rep.ok, rep.problems  # the running sums equal a recount
    a.dispose()


def test_two_edits_of_one_review_from_the_same_version_one_wins_one_is_told(
    db_url: str, tmp_path: Path
) -> None:
    """Two servers (two engines), one reviewer signed in on each, both editing the review
    they read at the same version: one 200, one 409; the stored review is the winner's."""
    a = archive_with(db_url, tmp_path / "store", [small_run(tmp_path, 4)], reviewers=1)
    with a.session() as s:
        fid = s.scalars(select(m.Finding.id).order_by(m.Finding.id)).first()
    cfg = WebConfig(secure_cookies=False)  # plain http on 127.0.0.1
    b = open_archive(db_url)
    with real_server(create_app(a, cfg)) as url1, real_server(create_app(b, cfg)) as url2:
        clients = [sign_in(httpx.Client(base_url=u), "rev0", PASSWORD) for u in (url1, url2)]
        csrf = [c.get("/api/me").json()["csrf_token"] for c in clients]
        first = clients[0].post(
            "/api/reviews",
            json={"finding_id": fid, "verdict": "Confirmed", "comment": "first"},
            headers={"X-CSRF-Token": csrf[0]},
        )
        assert first.status_code == 200, first.text
        base = first.json()

        def edit(k: int) -> httpx.Response:
            return clients[k].put(
                f"/api/reviews/{base['id']}",
                json={"comment": f"edit {k}", "base_updated_at": base["updated_at"]},
                headers={"X-CSRF-Token": csrf[k]},
            )

        answers = at_once([lambda: edit(0), lambda: edit(1)])
        for c in clients:
            c.close()
    codes = sorted(r.status_code for r in answers)
    assert codes == [200, 409], [r.text for r in answers]
    won = next(r for r in answers if r.status_code == 200).json()["comment"]
    lost = next(r for r in answers if r.status_code == 409)
    assert "changed since" in lost.text
    with a.session() as s:
        assert s.get(m.FindingReview, base["id"]).comment == won  # type: ignore[union-attr]
    a.dispose()
    b.dispose()


def test_gc_while_an_import_runs_removes_no_blob_the_inspection_lists(
    db_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run's contents are in the store already, unlisted and old (as a failed import
    leaves them, past gc's grace); ``gc`` starts while the import is in its transaction.
    The import must commit an inspection whose every blob is there."""
    a = archive_with(db_url, tmp_path / "store", [])
    run = small_run(tmp_path, 5)
    store = imp.BlobStore(a.store_root)
    imp.store_new_contents(store, imp.scan_run(run))
    old = 1_000_000_000.0
    for _, p in store.files():
        os.utime(p, (old, old))
    reports: list[gc.GcReport] = []
    add_inspection = imp.add_inspection

    def add_inspection_while_gc_runs(*args: Any, **kw: Any) -> Any:
        # the blob rows are added (uncommitted), their files touched: gc now
        t = threading.Thread(target=lambda: reports.append(gc.collect(a, grace_hours=0.0)))
        t.start()
        t.join(timeout=3.0)  # gc waits for the store lock (or SQLite's write lock)
        threads.append(t)
        return add_inspection(*args, **kw)

    threads: list[threading.Thread] = []
    monkeypatch.setattr(imp, "add_inspection", add_inspection_while_gc_runs)
    with a.session() as s:
        res = imp.import_run(s, a.store_root, run, "synthetic")
    for t in threads:
        t.join(timeout=60.0)
    assert res.created and reports
    rep = check_archive(a)
    assert rep.ok, rep.problems
    assert reports[0].ok and not reports[0].missing
    a.dispose()


def test_two_servers_on_one_database_and_store_take_one_run_at_once(
    db_url: str, tmp_path: Path
) -> None:
    a = archive_with(db_url, tmp_path / "store", [])
    with a.session() as s:
        _, token = create_token(s, "spot-24")
    runs = [small_run(tmp_path, 6), small_run(tmp_path, 7)]
    b = open_archive(db_url)
    with real_server(create_app(a)) as url1, real_server(create_app(b)) as url2:
        pushes = [(runs[0], url1), (runs[0], url2), (runs[1], url2)]
        results = at_once(
            [lambda r=r, u=u: push_run(r, u, token, culvert="synthetic") for r, u in pushes]
        )
    assert not [r for r in results if isinstance(r, Exception)], results
    assert results[0].inspection_id == results[1].inspection_id != results[2].inspection_id
    with a.session() as s:
        assert s.scalar(select(func.count()).select_from(m.Inspection)) == 2
    rep = check_archive(a)
    assert rep.ok, rep.problems
    a.dispose()
    b.dispose()
