"""The inspection archive at an owner's scale: 2,000 culverts with 10 inspections each (the NYS
Canal Corporation inspects 2,065 structures), on SQLite and on PostgreSQL.

Per backend it builds the archive inspection by inspection through the importer's own path
(:func:`culvert_vision.archive.importer.add_inspection`: rows, then the incremental track
update) from synthetic inspections held in memory (findings from ``tests/synthetic_runs.py``'s error
model on a drifting truth: defects grow, get repaired, new ones appear; odometry offsets of a
few decimetres; camera-1 frames every 5 m with their poses), then adds reviews and measures:

- import of one inspection and, inside it, the incremental track update (target < 1 s);
- the culvert page's queries (the web app's ``pages.culvert_page`` when it is installed, and
  the page itself over HTTP through the app), the culverts list, one culvert's history and the
  review metrics (target: a page < 200 ms);
- the database's growth per inspection at checkpoints (linear?).

The store's growth per inspection is measured on real run folders: ``--runs DIR...`` imports
them (e.g. a 66 m ``culvert-vision demo`` run) and compares the store with the folders; without
``--runs`` it writes a series of synthetic run folders at 1/4 camera resolution.

Run: .venv/bin/python benchmarks/archive.py [--small] [--backend sqlite|postgresql|both]
(--small: 60 culverts x 10 inspections). PostgreSQL: $CULVERT_VISION_TEST_POSTGRES_URL, else a
throwaway server of the installed PostgreSQL. Medians; the last line is JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import itertools
import json
import math
import os
import signal
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, selectinload

from culvert_vision.archive import importer as imp
from culvert_vision.archive import models as m
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive, open_archive
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.testing import TemporaryPostgres, temporary_database
from culvert_vision.config.rig import load_rig
from culvert_vision.geometry.rig import Rig
from culvert_vision.runfolder import RunFolder
from culvert_vision.runfolder.findings import SCHEMA_ID, parse_findings

# The synthetic run folders and their error model are test helpers (tests/synthetic_runs.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from synthetic_runs import (
    ErrorModel,
    simulate_findings,
    synthetic_truth,
    write_synthetic_run,
)

PG_ENV = "CULVERT_VISION_TEST_POSTGRES_URL"
TWO_PI = 2.0 * math.pi
ERRORS = ErrorModel(miss_rate=0.1, false_alarm_rate=0.15, jitter_m=0.02, assessment_error_rate=0.05)


# -- synthetic inspections -------------------------------------------------------------------
def _evolve(truth: dict[str, Any], rng: np.random.Generator, k: int) -> dict[str, Any]:
    """The culvert a year later: some defects grow, a few are repaired, some appear."""
    t = json.loads(json.dumps(truth))
    L = float(t["culvert"]["length_m"])
    kept = []
    for d in t["defects"]:
        u = rng.random()
        if u < 0.05:
            continue  # repaired
        if u < 0.20:
            xc, h = 0.5 * (d["x_min_m"] + d["x_max_m"]), 0.65 * (d["x_max_m"] - d["x_min_m"])
            d["x_min_m"], d["x_max_m"] = max(xc - h, 0.0), min(xc + h, L)
            ac, ha = (
                0.5 * (d["angle_start_rad"] + d["angle_end_rad"]),
                0.6 * (d["angle_end_rad"] - d["angle_start_rad"]),
            )
            d["angle_start_rad"], d["angle_end_rad"] = (
                (ac - ha) % TWO_PI,
                (ac - ha) % TWO_PI + 2 * ha,
            )
        kept.append(d)
    for j in range(int(rng.poisson(0.6))):
        x0 = float(rng.uniform(0.0, L - 0.4))
        a0 = float(rng.uniform(0.0, TWO_PI))
        cand = (x0, x0 + float(rng.uniform(0.1, 0.35)), a0, a0 + float(rng.uniform(0.2, 0.6)))
        if all(cand[1] + 0.2 < d["x_min_m"] or d["x_max_m"] + 0.2 < cand[0] for d in kept):
            kind = ["rust", "crack", "spall", "seepage"][j % 4]
            kept.append(
                {
                    "id": f"N{k:02d}{j}",
                    "kind": kind,
                    "x_min_m": cand[0],
                    "x_max_m": cand[1],
                    "angle_start_rad": cand[2],
                    "angle_end_rad": cand[3],
                }
            )
    kept.sort(key=lambda d: d["x_min_m"])
    t["defects"] = kept
    return t


def _shift(f: dict[str, Any], dx: float) -> None:
    f["x_m"] += dx
    f["center_S"][0] += dx
    f["extent"]["x_min_m"] += dx
    f["extent"]["x_max_m"] += dx


def synthetic_inspection(
    culvert: str, k: int, truth: dict[str, Any], rng: np.random.Generator, rig: Rig
) -> RunFolder:
    """Inspection ``k`` of a culvert as a run folder held in memory (findings, journal with
    camera-1 frames and their poses, mission), with an odometry offset."""
    findings = simulate_findings(truth, ERRORS, rng)
    offset = float(rng.normal(0.0, 0.25)) if k else 0.0
    for f in findings:
        f.pop("_truth")
        _shift(f, offset)
    mission_id = f"{culvert}-{2016 + 2 * k}"
    L = float(truth["culvert"]["length_m"])
    events: list[dict[str, Any]] = []
    for wp in range(math.ceil(L / 5.0)):
        x = wp * 5.0 + offset
        T = rig.T_S_C1(x)
        sha = hashlib.sha256(f"{mission_id}/{wp}".encode()).hexdigest()
        frame = {"waypoint": wp, "x_m": x, "path": f"frames/W{wp:02d}.png", "sha256": sha}
        frame["T_S_C1"] = [[float(v) for v in row] for row in T]
        events.append({"type": "observation", "event": {"frame": frame}})
        events.append({"type": "proposal", "event": {"proposal": {"waypoint": wp, "rois": []}}})
    doc = {
        "schema": SCHEMA_ID,
        "mission_id": mission_id,
        "scene": None,
        "findings": findings,
        "summary": {"status": "completed", "waypoints": math.ceil(L / 5.0), "length_covered_m": L},
    }
    started = datetime(2016, 5, 1, tzinfo=UTC) + timedelta(days=730 * k + int(rng.integers(0, 60)))
    mission = {
        "mission_id": mission_id,
        "started": started.isoformat(),
        "config": {"nominal_radius_m": truth["culvert"]["radius_m"]},
    }
    return RunFolder(Path(mission_id), parse_findings(doc), rig, mission, None, events, [])


# -- building ----------------------------------------------------------------------------------
@contextlib.contextmanager
def timed_tracks(sink: list[float]) -> Iterator[None]:
    """Time every call of the importer's incremental track update."""
    orig = imp.update_tracks

    def wrapper(*a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return orig(*a, **kw)
        finally:
            sink.append(time.perf_counter() - t0)

    imp.update_tracks = wrapper  # type: ignore[assignment]
    try:
        yield
    finally:
        imp.update_tracks = orig  # type: ignore[assignment]


def db_bytes(a: Archive) -> int:
    if a.engine.dialect.name == "postgresql":
        with a.engine.connect() as c:
            return int(c.execute(text("SELECT pg_database_size(current_database())")).scalar_one())
    raw = a.engine.raw_connection()  # outside a transaction: a checkpoint cannot run in one
    try:
        db = raw.driver_connection
        assert db is not None
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        pages = db.execute("PRAGMA page_count").fetchone()[0]
        size = db.execute("PRAGMA page_size").fetchone()[0]
        return int(pages) * int(size)
    finally:
        raw.close()


#: State of a build worker process (its archive and rig), set by :func:`_worker_init`.
_WORKER: dict[str, Any] = {}


def _worker_init(url: str) -> None:
    import scipy.stats  # noqa: F401  (history imports it on first use: not a track update's cost)

    _WORKER["archive"] = open_archive(url)
    _WORKER["rig"] = load_rig()
    _WORKER["track_s"] = []
    _WORKER["timer"] = timed_tracks(_WORKER["track_s"])
    _WORKER["timer"].__enter__()


def build_culvert(job: tuple[int, int]) -> tuple[list[float], list[float]]:
    """Register culvert ``c`` and import its ``n`` inspections one by one; returns the import
    times and the track-update times (s)."""
    c, n = job
    a: Archive = _WORKER["archive"]
    rng = np.random.default_rng(1000 + c)
    L = float(rng.uniform(20.0, 90.0))
    R = float(rng.choice([0.45, 0.6, 0.75, 0.9]))
    cid = f"C{c:04d}"
    spec = {
        "id": cid,
        "name": f"Culvert {c}",
        "asset_id": f"{c:05d}",
        "length_m": L,
        "diameter_m": 2 * R,
        "sections": [{"x_m": [0.0, L], "material": "concrete"}],
    }
    with a.session() as s:
        add_culvert(s, parse_spec(spec))
    truth = synthetic_truth(rng, n_defects=int(rng.integers(4, 12)), length_m=L, radius_m=R)
    import_s: list[float] = []
    track_s: list[float] = _WORKER["track_s"]
    track_s.clear()
    for k in range(n):
        if k:
            truth = _evolve(truth, rng, k)
        run = synthetic_inspection(cid, k, truth, rng, _WORKER["rig"])
        t0 = time.perf_counter()
        with a.session() as s:
            imp.add_inspection(s, cid, run, None)
        import_s.append(time.perf_counter() - t0)
    return import_s, list(track_s)


def build(
    a: Archive,
    url: str,
    n_culverts: int,
    n_insp: int,
    workers: int,
    log: Callable[[str], None],
    on_quarter: Callable[[int], None] | None = None,
) -> dict[str, Any]:
    """The archive, a quarter of the culverts at a time (each culvert's inspections in order,
    culverts in parallel over ``workers`` processes); the database size after each quarter."""
    import_s: list[float] = []
    track_s: list[float] = []
    growth: list[tuple[int, int]] = [(0, db_bytes(a))]
    t_start = time.perf_counter()
    bounds = [round(n_culverts * q / 4) for q in range(5)]
    with ProcessPoolExecutor(workers, initializer=_worker_init, initargs=(url,)) as pool:
        for lo, hi in itertools.pairwise(bounds):
            jobs = [(c, n_insp) for c in range(lo, hi)]
            for imp_s, trk_s in pool.map(build_culvert, jobs, chunksize=4):
                import_s += imp_s
                track_s += trk_s
            growth.append((hi * n_insp, db_bytes(a)))
            log(
                f"  {hi} culverts, {hi * n_insp} inspections, db {growth[-1][1] / 1e6:.1f} MB, "
                f"{time.perf_counter() - t_start:.0f} s"
            )
            if on_quarter is not None:
                on_quarter(hi)
    per = [(b1 - b0) / (n1 - n0) for (n0, b0), (n1, b1) in itertools.pairwise(growth) if n1 > n0]
    return {
        "import_median_s": statistics.median(import_s),
        "import_p95_s": float(np.percentile(import_s, 95)),
        "track_update_median_s": statistics.median(track_s),
        "track_update_p95_s": float(np.percentile(track_s, 95)),
        "track_update_max_s": max(track_s),
        "db_bytes": growth[-1][1],
        "db_bytes_per_inspection_by_quarter": per,
        "build_s": time.perf_counter() - t_start,
        "workers": workers,
    }


def add_reviews(a: Archive, share: float, rng: np.random.Generator) -> int:
    """Six reviewers in two groups review ``share`` of the inspections completely."""
    with a.session() as s:
        users = [
            m.User(username=f"rev{g}{i}", password_hash="x", role="reviewer", reviewer_group=g)
            for g in ("NAE", "SME")
            for i in range(3)
        ]
        s.add_all(users)
        s.flush()
        ids = list(s.scalars(select(m.Inspection.id)))
        chosen = rng.choice(ids, size=max(1, int(share * len(ids))), replace=False)
        n = 0
        for iid in chosen.tolist():
            findings = s.execute(
                select(m.Finding.id, m.Finding.scene).where(m.Finding.inspection_id == iid)
            ).all()
            for u in users:
                for fid, _ in findings:
                    s.add(
                        m.FindingReview(
                            finding_id=fid,
                            reviewer_id=u.id,
                            verdict=str(rng.choice(m.VERDICTS, p=[0.6, 0.2, 0.2])),
                            description_score=int(rng.integers(1, 4)),
                        )
                    )
                    n += 1
                for scene in sorted({sc for _, sc in findings}):
                    s.add(
                        m.SceneReview(
                            inspection_id=iid,
                            scene=scene,
                            reviewer_id=u.id,
                            missed=bool(rng.random() < 0.2),
                        )
                    )
    return n


# -- queries -----------------------------------------------------------------------------------
def culvert_page_queries(s: Session, cid: str) -> dict[str, Any]:
    """What a culvert page needs, with the archive's own models (used when the web app is not
    installed): the culvert, its inspections, its tracks with every entry, the latest
    inspection's findings."""
    c = s.scalars(
        select(m.Culvert).where(m.Culvert.id == cid).options(selectinload(m.Culvert.sections))
    ).one()
    insps = s.scalars(
        select(m.Inspection).where(m.Inspection.culvert_id == cid).order_by(m.Inspection.seq)
    ).all()
    tracks = s.scalars(
        select(m.Track)
        .where(m.Track.culvert_id == cid)
        .options(selectinload(m.Track.entries))
        .order_by(m.Track.id)
    ).all()
    latest = s.scalars(select(m.Finding).where(m.Finding.inspection_id == insps[-1].id)).all()
    return {
        "culvert": c.id,
        "inspections": len(insps),
        "tracks": len(tracks),
        "latest": len(latest),
    }


def culvert_history(s: Session, cid: str) -> list[dict[str, Any]]:
    """One culvert's history: every track with its status per inspection and the finding."""
    rows = s.execute(
        select(
            m.Track.track_key,
            m.TrackEntry.seq,
            m.TrackEntry.status,
            m.TrackEntry.area_m2,
            m.Finding.finding_key,
            m.Finding.label,
            m.Inspection.started_at,
        )
        .join(m.TrackEntry, m.TrackEntry.track_id == m.Track.id)
        .join(m.Inspection, m.Inspection.id == m.TrackEntry.inspection_id)
        .outerjoin(m.Finding, m.Finding.id == m.TrackEntry.finding_id)
        .where(m.Track.culvert_id == cid)
        .order_by(m.Track.id, m.TrackEntry.seq)
    ).all()
    return [dict(r._mapping) for r in rows]


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def measure(a: Archive, n_culverts: int, rng: np.random.Generator) -> dict[str, Any]:
    sample = [f"C{c:04d}" for c in rng.choice(n_culverts, size=min(20, n_culverts), replace=False)]
    out: dict[str, Any] = {}
    it = iter(sample * 100)

    def with_session(fn: Callable[[Session], object]) -> Callable[[], object]:
        def call() -> object:
            with a.sessions() as s:
                return fn(s)

        return call

    out["culvert_page_queries_ms"] = median_ms(
        with_session(lambda s: culvert_page_queries(s, next(it))), 20
    )
    out["culvert_history_ms"] = median_ms(with_session(lambda s: culvert_history(s, next(it))), 20)
    try:
        from culvert_vision.archive.web import pages, reviews
    except ImportError:
        return out
    out["web_culvert_page_data_ms"] = median_ms(
        with_session(lambda s: pages.culvert_page(s, next(it))), 20
    )
    out["web_culverts_list_data_ms"] = median_ms(with_session(pages.culverts_page), 5)
    out["review_metrics_all_ms"] = median_ms(
        with_session(lambda s: reviews.metrics(reviews.stored_answers(s))), 3
    )
    # What the metrics page computes (the same scores, added up in SQL), without its cache.
    out["review_metrics_sql_ms"] = median_ms(with_session(reviews.metrics_of), 5)
    out.update(measure_http(a, sample))
    out.update(measure_reviews(a))
    return out


def quarter_queries(a: Archive, log: Callable[[str], None]) -> Callable[[int], None]:
    """After each quarter of the build: the culvert page's queries and one culvert's history
    at that size (so growth in time shows, and a cut-off run still has figures)."""

    def run(n_built: int) -> None:
        rng = np.random.default_rng(n_built)
        ids = [f"C{c:04d}" for c in rng.choice(n_built, size=min(10, n_built), replace=False)]
        it = iter(ids * 100)
        with a.sessions() as s:
            page = median_ms(lambda: culvert_page_queries(s, next(it)), 10)
            hist = median_ms(lambda: culvert_history(s, next(it)), 10)
        log(f"    at {n_built} culverts: page queries {page:.1f} ms, history {hist:.1f} ms")

    return run


def measure_http(a: Archive, sample: list[str]) -> dict[str, Any]:
    """The pages themselves, over HTTP through the web app (signed in as an admin)."""
    try:
        from fastapi.testclient import TestClient

        from culvert_vision.archive.web import auth
        from culvert_vision.archive.web.app import create_app
    except ImportError:
        return {}
    admin = f"bench-admin-{os.getpid()}"  # a fresh account on an archive measured before
    with a.session() as s:
        auth.create_user(s, admin, "bench-password-123", "admin")
    # The session cookie is Secure (__Host-): the client must speak https to get it back.
    client = TestClient(create_app(a), base_url="https://testserver")
    page = client.get("/login")
    token = _csrf_of(page.text)
    resp = client.post(
        "/login",
        data={"username": admin, "password": "bench-password-123", "csrf_token": token},
        follow_redirects=False,
    )
    if resp.status_code >= 400:
        return {"http_error": f"login answered {resp.status_code}"}
    it = iter(sample * 100)

    def get(path: str) -> Callable[[], object]:
        def call() -> object:
            r = client.get(path.format(next(it)) if "{}" in path else path)
            if r.status_code != 200:
                raise RuntimeError(f"GET {path}: {r.status_code}")
            return r

        return call

    t0 = time.perf_counter()
    get("/metrics")()  # the first view computes; later ones may be served from a cache
    first_metrics_ms = 1000.0 * (time.perf_counter() - t0)
    return {
        "http_metrics_page_first_ms": first_metrics_ms,
        "http_culvert_page_ms": median_ms(get("/culverts/{}"), 20),
        "http_culverts_list_ms": median_ms(get("/"), 5),
        "http_metrics_page_ms": median_ms(get("/metrics"), 3),
    }


def measure_reviews(a: Archive, repeats: int = 5) -> dict[str, Any]:
    """The review metrics from the running sums (what the pages read) against the same added
    up from every review; the metrics pages' first view after a review change (over HTTP:
    the change empties the app's cache); and the reviews CSV streamed by a real server (first
    byte, whole, peak Python memory by tracemalloc, server and client together) against
    building it whole as before."""
    import socket
    import threading
    import tracemalloc

    try:
        import httpx
        import uvicorn
        from fastapi.testclient import TestClient

        from culvert_vision.archive.web import auth, reviews
        from culvert_vision.archive.web.app import WebConfig, create_app
    except ImportError:
        return {}
    out: dict[str, Any] = {}

    def timed(fn: Callable[[Session], object]) -> Callable[[], object]:
        def call() -> object:
            with a.sessions() as s:
                return fn(s)

        return call

    out["metrics_from_sums_ms"] = median_ms(timed(reviews.metrics_of), repeats)
    cpu = []
    for _ in range(repeats):
        c0 = time.process_time()
        timed(reviews.metrics_of)()
        cpu.append(1000.0 * (time.process_time() - c0))
    out["metrics_from_sums_cpu_ms"] = statistics.median(cpu)
    out["metrics_from_reviews_ms"] = median_ms(timed(reviews.metrics_from_reviews), 3)
    # What a metrics page computes: the summary (SQL AVG over the sums) and the cache's key.
    out["metrics_summary_ms"] = median_ms(timed(reviews.metrics_summary), repeats)
    out["review_state_ms"] = median_ms(timed(reviews.review_state), 20)
    name = f"bench-rev-{os.getpid()}"
    with a.session() as s:
        auth.create_user(s, name, "bench-password-123", "reviewer", group="SME")
        insp = s.scalars(select(m.Inspection.id).join(m.ReviewSums).limit(1)).first()
        fids = s.scalars(select(m.Finding.id).where(m.Finding.inspection_id == insp)).all()
    app = create_app(a, WebConfig(secure_cookies=False))
    client = TestClient(app, base_url="http://testserver")
    token = _csrf_of(client.get("/login").text)
    form = {"username": name, "password": "bench-password-123", "csrf_token": token}
    client.post("/login", data=form, follow_redirects=False)
    client.get("/metrics")
    client.get(f"/metrics?inspection={insp}")
    views: dict[str, list[float]] = {"all": [], "inspection": [], "all_cpu": []}
    for k in range(repeats):  # a review changes, then the first view of each page
        with a.session() as s:
            me = s.scalars(select(m.User).where(m.User.username == name)).one()
            reviews.save_finding_review(s, me, fids[k % len(fids)], m.VERDICTS[k % 3], 1 + k % 3)
        for scope, path in (("all", "/metrics"), ("inspection", f"/metrics?inspection={insp}")):
            t0, c0 = time.perf_counter(), time.process_time()
            if client.get(path).status_code != 200:
                raise RuntimeError(f"GET {path} failed")
            views[scope].append(1000.0 * (time.perf_counter() - t0))
            if scope == "all":  # CPU time: what the wall time is on a machine not shared
                views["all_cpu"].append(1000.0 * (time.process_time() - c0))
    out["http_metrics_first_view_after_change_ms"] = statistics.median(views["all"])
    out["http_metrics_first_view_after_change_cpu_ms"] = statistics.median(views["all_cpu"])
    out["http_inspection_metrics_first_view_after_change_ms"] = statistics.median(
        views["inspection"]
    )
    # The CSV from a real server (uvicorn in a thread), read as it comes.
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = int(sock.getsockname()[1])
    server = uvicorn.Server(uvicorn.Config(app, port=port, log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    try:
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120)
        admin = f"bench-csv-{os.getpid()}"  # an admin's sheet holds every review
        with a.session() as s:
            auth.create_user(s, admin, "bench-password-123", "admin")
        form.update(username=admin, csrf_token=_csrf_of(http.get("/login").text))
        http.post("/login", data=form, follow_redirects=False)

        def download() -> tuple[float, float, int]:
            t0 = time.perf_counter()
            first, size = None, 0
            with http.stream("GET", "/downloads/reviews.csv") as r:
                for chunk in r.iter_bytes():
                    first = first or time.perf_counter()
                    size += len(chunk)
            return 1000.0 * ((first or t0) - t0), 1000.0 * (time.perf_counter() - t0), size

        runs = [download() for _ in range(3)]
        out["csv_first_byte_ms"] = statistics.median(r[0] for r in runs)
        out["csv_total_ms"] = statistics.median(r[1] for r in runs)
        out["csv_bytes"] = runs[0][2]
        tracemalloc.start()
        download()
        out["csv_stream_peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
    finally:
        server.should_exit = True
        thread.join(timeout=10)
    # Built whole, as before streaming: the answers as a list, the sheet as one string.
    out["csv_whole_ms"] = median_ms(
        timed(lambda s: reviews.sheet_csv(reviews.stored_answers(s))), 3
    )
    tracemalloc.start()
    timed(lambda s: reviews.sheet_csv(reviews.stored_answers(s)))()
    out["csv_whole_peak_mb"] = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    return out


def _csrf_of(html: str) -> str:
    import re

    hit = re.search(r'name="csrf_token"\s+value="([^"]+)"', html)
    return hit.group(1) if hit else ""


# -- the store, on run folders -------------------------------------------------------------------
def store_growth(runs: list[Path], work: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """Import run folders of one culvert in order; the store's growth against the folders."""
    if not runs:
        quarter = {"frame_size": (320, 180), "closeup_size": (612, 512)}
        runs = [
            write_synthetic_run(work / f"syn-{k}", seed=k, n_defects=8, length_m=66.0, **quarter)
            for k in range(4)
        ]
    a = init_archive(f"sqlite:///{work / 'store-bench.db'}", work / "store")
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "bench", "length_m": 66.0, "diameter_m": 1.2}))
    rows = []
    store = BlobStore(a.store_root)
    for run in runs:
        t0 = time.perf_counter()
        with a.session() as s:
            r = imp.import_run(s, a.store_root, run, "bench")
        dt = time.perf_counter() - t0
        rows.append(
            {"run": run.name, "run_bytes": r.run_bytes, "store_added": r.store_bytes_added, "s": dt}
        )
        log(
            f"  {run.name}: run folder {r.run_bytes / 1e6:.1f} MB -> store +"
            f"{r.store_bytes_added / 1e6:.1f} MB ({r.store_bytes_added / max(r.run_bytes, 1):.0%})"
            f", import {dt:.1f} s"
        )
    total = store.total_bytes()
    a.dispose()
    run_total = sum(r["run_bytes"] for r in rows)
    return {
        "runs": rows,
        "store_bytes": total,
        "run_bytes": run_total,
        "store_to_run_ratio": total / max(run_total, 1),
        "import_s_median": statistics.median(r["s"] for r in rows),
    }


def measure_existing(url: str, review_share: float, log: Callable[[str], None]) -> dict[str, Any]:
    """The queries on an archive built earlier (e.g. by a build that was cut off)."""
    a = open_archive(url)
    with a.sessions() as s:
        n_c = int(s.scalar(select(func.count()).select_from(m.Culvert)) or 0)
        n_i = int(s.scalar(select(func.count()).select_from(m.Inspection)) or 0)
        n_r = int(s.scalar(select(func.count()).select_from(m.FindingReview)) or 0)
    log(f"existing archive: {n_c} culverts, {n_i} inspections, {db_bytes(a) / 1e6:.0f} MB")
    out: dict[str, Any] = {"culverts": n_c, "inspections": n_i, "db_bytes": db_bytes(a)}
    if n_r == 0:
        out["finding_reviews"] = add_reviews(a, review_share, np.random.default_rng(5))
    out.update(measure(a, n_c - 1, np.random.default_rng(9)))  # the last may be half built
    for k, v in out.items():
        if k.endswith("_ms"):
            log(f"  {k}: {v:.1f} ms")
    a.dispose()
    return out


# -- main ----------------------------------------------------------------------------------------
@contextlib.contextmanager
def backend_url(name: str, work: Path) -> Iterator[str]:
    if name == "sqlite":
        yield f"sqlite:///{work / 'bench.db'}"
        return
    server = os.environ.get(PG_ENV)
    if server:
        with temporary_database(server) as url:
            yield url
        return
    with TemporaryPostgres() as server_url, temporary_database(server_url) as url:
        yield url


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--culverts", type=int, default=2000)
    ap.add_argument("--inspections", type=int, default=10)
    ap.add_argument("--small", action="store_true", help="60 culverts (a quick run)")
    ap.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    ap.add_argument("--workers", type=int, default=2, help="build processes (culverts in parallel)")
    ap.add_argument("--review-share", type=float, default=0.1, help="share of inspections reviewed")
    ap.add_argument("--skip-store", action="store_true", help="no store-growth part")
    ap.add_argument(
        "--existing", help="measure an archive already built (its URL) instead of building one"
    )
    ap.add_argument("--runs", type=Path, nargs="*", default=[], help="run folders for the store")
    args = ap.parse_args()
    # A kill (SIGTERM) unwinds like Ctrl-C, so a throwaway PostgreSQL is stopped and deleted.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    n_c = 60 if args.small else args.culverts
    results: dict[str, Any] = {"culverts": n_c, "inspections_per_culvert": args.inspections}

    def log(msg: str) -> None:
        print(msg, flush=True)

    with tempfile.TemporaryDirectory(prefix="cv-archive-bench-") as tmp:
        work = Path(tmp)
        if not args.skip_store:
            log("store growth on run folders:")
            results["store"] = store_growth(list(args.runs), work, log)
        if args.existing:
            results["existing"] = measure_existing(args.existing, args.review_share, log)
            print(json.dumps(results))
            return
        backends = ["sqlite", "postgresql"] if args.backend == "both" else [args.backend]
        for name in backends:
            log(f"{name}: building {n_c} culverts x {args.inspections} inspections")
            with backend_url(name, work) as url:
                a = init_archive(url, work / f"store-{name}")
                r = build(a, url, n_c, args.inspections, args.workers, log, quarter_queries(a, log))
                r["finding_reviews"] = add_reviews(a, args.review_share, np.random.default_rng(5))
                with a.sessions() as s:
                    r["findings"] = s.scalar(select(func.count()).select_from(m.Finding))
                    r["track_entries"] = s.scalar(select(func.count()).select_from(m.TrackEntry))
                r.update(measure(a, n_c, np.random.default_rng(9)))
                a.dispose()
            results[name] = r
            log(
                f"{name}: import {1000 * r['import_median_s']:.0f} ms/inspection (median), "
                f"track update {1000 * r['track_update_median_s']:.0f} ms "
                f"(max {1000 * r['track_update_max_s']:.0f} ms), "
                f"db {r['db_bytes'] / 1e6:.0f} MB = "
                f"{r['db_bytes'] / (n_c * args.inspections) / 1e3:.1f} kB/inspection"
            )
            for k, v in r.items():
                if k.endswith("_ms"):
                    log(f"  {k}: {v:.1f} ms")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
