"""Faults of the database and the store, each ending in a clear error to the client, a push
that completes when sent again, and an archive ``archive check`` finds consistent:

- PostgreSQL restarted (as a crash: ``pg_ctl restart -m immediate``) in the middle of a push's
  import, and the server's connections cut (``pg_terminate_backend``) in the middle of one:
  the robot gets a 503 naming the database, nothing half imported is kept, the push sent
  again completes;
- a blob damaged on disk: ``archive check`` names it, the image download refuses it (500
  naming the blob and the fix), and importing its run again stores it whole.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text
from web_helpers import real_server, sign_in

from culvert_vision.archive import importer as imp
from culvert_vision.archive import models as m
from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.push import PushFailed, push_run
from culvert_vision.archive.services.accounts import create_token, create_user
from culvert_vision.archive.testing import TemporaryPostgres
from culvert_vision.archive.web.app import WebConfig, create_app
from synthetic_runs import write_synthetic_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_run(
        tmp_path_factory.mktemp("dbfaults") / "spot-run-db",
        seed=31,
        n_defects=3,
        length_m=10.0,
        frame_size=(320, 180),
        closeup_size=(306, 256),
    )


def fresh(db_url: str, store: Path) -> tuple[Archive, str]:
    a = init_archive(db_url, store)
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 10.0, "diameter_m": 1.2})
        )
        _, token = create_token(s, "spot-31")
    return a, token


def assert_whole(a: Archive, n_inspections: int) -> None:
    with a.session() as s:
        assert s.scalar(select(func.count()).select_from(m.Inspection)) == n_inspections
    rep = check_archive(a)
    assert rep.ok, rep.problems


def fault_in_import(monkeypatch: pytest.MonkeyPatch, fault: Callable[[], None]) -> list[int]:
    """``fault`` runs once inside the next import's transaction (its rows being added)."""
    fired: list[int] = []
    add_inspection = imp.add_inspection

    def faulty(*args: Any, **kw: Any) -> Any:
        if not fired:
            fired.append(1)
            fault()
        return add_inspection(*args, **kw)

    monkeypatch.setattr(imp, "add_inspection", faulty)
    return fired


def _terminate_backends(db_url: str) -> None:
    eng = create_engine(db_url, isolation_level="AUTOCOMMIT")
    with eng.connect() as c:
        c.execute(
            text(
                "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                "WHERE datname = current_database() AND pid <> pg_backend_pid()"
            )
        )
    eng.dispose()


@pytest.mark.postgres
def test_the_throwaway_cluster_keeps_every_acknowledged_commit_across_a_crash_restart(
    request: pytest.FixtureRequest,
) -> None:
    """The restart test's premise: what committed before ``restart()`` (as a crash) is there
    after it. With ``synchronous_commit=off`` the tables just created were lost every time
    (and the restart test answered 500 on 'relation "blobs" does not exist')."""
    from culvert_vision.archive.testing import temporary_database

    cluster: TemporaryPostgres | None = request.getfixturevalue("postgres_cluster")
    if cluster is None:
        pytest.skip("restarting needs the suite's own PostgreSQL (not $..._POSTGRES_URL)")
    with temporary_database(request.getfixturevalue("postgres_server")) as db_url:
        eng = create_engine(db_url)
        try:
            with eng.begin() as c:
                c.execute(text("CREATE TABLE acknowledged (x int)"))
                c.execute(text("INSERT INTO acknowledged VALUES (7)"))
            cluster.restart()
            eng.dispose()  # its connections died with the server
            with eng.connect() as c:
                assert c.execute(text("SELECT x FROM acknowledged")).scalar() == 7
        finally:
            eng.dispose()


@pytest.mark.postgres
@pytest.mark.parametrize("fault", ["restart", "terminate"])
def test_postgres_restarted_or_cut_mid_import_is_a_503_and_the_push_completes(
    fault: str,
    request: pytest.FixtureRequest,
    run_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from culvert_vision.archive.testing import temporary_database

    cluster: TemporaryPostgres | None = request.getfixturevalue("postgres_cluster")
    if fault == "restart" and cluster is None:
        pytest.skip("restarting needs the suite's own PostgreSQL (not $..._POSTGRES_URL)")
    with temporary_database(request.getfixturevalue("postgres_server")) as db_url:
        a, token = fresh(db_url, tmp_path / "store")
        try:

            def do() -> None:
                if cluster is not None and fault == "restart":
                    cluster.restart()  # as a crash: recovered at start
                else:
                    _terminate_backends(db_url)

            fired = fault_in_import(monkeypatch, do)
            with real_server(create_app(a)) as url:
                with pytest.raises(PushFailed, match=r"503.*database could not finish") as err:
                    push_run(run_dir, url, token, culvert="synthetic", attempts=1)
                assert fired and "nothing of it was kept" in str(err.value)
                assert_whole(a, 0)  # nothing half imported
                res = push_run(run_dir, url, token, culvert="synthetic")  # sent again
            assert res.created and res.inspection_id is not None
            assert_whole(a, 1)
        finally:
            a.dispose()


def test_a_blob_damaged_on_disk_is_named_refused_and_repaired_by_importing_again(
    db_url: str, run_dir: Path, tmp_path: Path
) -> None:
    a, _ = fresh(db_url, tmp_path / "store")
    with a.session() as s:
        imp.import_run(s, a.store_root, run_dir, "synthetic")
        create_user(s, "insp", "inspector-password", "inspector")
        closeup = s.scalars(select(m.Blob).where(m.Blob.media_type == "image/png")).first()
        text_blob = s.scalars(select(m.Blob).where(m.Blob.encoding == "gzip")).first()
    assert closeup is not None and text_blob is not None
    for b in (closeup, text_blob):  # one byte flipped in the middle: the size stays
        p = a.store_root / b.stored_path
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 0xFF
        p.write_bytes(bytes(data))
    rep = check_archive(a)
    named = " ".join(rep.problems.get("blobs", []))
    assert not rep.ok and closeup.stored_path in named and text_blob.stored_path in named
    app = create_app(a, WebConfig(secure_cookies=False))
    with real_server(app) as url, httpx.Client(base_url=url) as c:
        sign_in(c, "insp", "inspector-password")
        r = c.get(f"/images/{closeup.sha256}")
        assert r.status_code == 500 and closeup.stored_path in r.text
        assert "archive restore" in r.text
        with a.session() as s:  # the run imported again stores it whole
            res = imp.import_run(s, a.store_root, run_dir, "synthetic")
        assert not res.created and "2 damaged or missing blob(s)" in res.notes[0]
        assert c.get(f"/images/{closeup.sha256}").status_code == 200
    assert_whole(a, 1)
    a.dispose()
