"""The inspection archive at an owner's scale: 2,000 culverts with 10 inspections each (the NYS
Canal Corporation inspects 2,065 structures), on SQLite and on PostgreSQL.

Per backend it builds the archive inspection by inspection through the importer's own path
(:func:`culvert_vision.archive.importer.add_inspection`: rows, then the incremental track
update, one transaction per inspection) from synthetic inspections held in memory (findings
from ``tests/synthetic_runs.py``'s error model on a drifting truth: defects grow, get repaired,
new ones appear; odometry offsets of a few decimetres; camera-1 frames every 5 m with their
poses). Every ``--checkpoint`` inspections (2,000) it records, one JSON line per checkpoint:

- the chunk's import and track-update times per inspection, wall and CPU (median, p95, max;
  target < 1 s), and the database size (growth per inspection between checkpoints: linear?);
- reviews of a tenth of the chunk's inspections by six reviewers (inserted in bulk), then the
  culvert page's queries, one culvert's history, and over HTTP through the web app the culvert
  page, the culverts list, a culvert's JSON, the whole archive's and one inspection's review
  metrics (target: a page < 200 ms); medians of several requests, wall and CPU.

With ``--work DIR`` the archives (a SQLite file, a PostgreSQL cluster of the installed server)
and the checkpoints stay in DIR, and a run started again continues where one stopped (chunks
recorded are skipped; a culvert cut off midway gets the inspections it lacks, the same ones).
``--measure-only`` / ``--metrics-only`` measure a finished build again.

The store's growth per inspection is measured on real run folders: ``--runs DIR...`` imports
them (e.g. a 66 m ``culvert-vision demo`` run) and compares the store with the folders; without
``--runs`` it writes a series of synthetic run folders at 1/4 camera resolution.

Run: nice -n 10 .venv/bin/python benchmarks/archive.py [--small] [--backend sqlite|postgresql|
both] [--work DIR] [--workers N] (--small: 60 culverts x 10 inspections; SQLite takes one
writer at a time, so --workers 1 there). PostgreSQL: $CULVERT_VISION_TEST_POSTGRES_URL, else a
server of the installed PostgreSQL. Medians; the last line is JSON.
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
from sqlalchemy import func, insert, select, text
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
def timed_tracks(sink: list[float], cpu_sink: list[float]) -> Iterator[None]:
    """Time every call of the importer's incremental track update: wall time into ``sink``,
    this process's CPU time into ``cpu_sink`` (on a loaded machine the wall time is mostly
    waiting for a core; the CPU time is what the update costs)."""
    orig = imp.update_tracks

    def wrapper(*a: Any, **kw: Any) -> Any:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return orig(*a, **kw)
        finally:
            sink.append(time.perf_counter() - t0)
            cpu_sink.append(time.process_time() - c0)

    imp.update_tracks = wrapper
    try:
        yield
    finally:
        imp.update_tracks = orig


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
    _WORKER["track_cpu_s"] = []
    _WORKER["timer"] = timed_tracks(_WORKER["track_s"], _WORKER["track_cpu_s"])
    _WORKER["timer"].__enter__()


def culvert_spec(c: int, rng: np.random.Generator) -> dict[str, Any]:
    L = float(rng.uniform(20.0, 90.0))
    R = float(rng.choice([0.45, 0.6, 0.75, 0.9]))
    return {
        "id": f"C{c:04d}",
        "name": f"Culvert {c}",
        "asset_id": f"{c:05d}",
        "length_m": L,
        "diameter_m": 2 * R,
        "sections": [{"x_m": [0.0, L], "material": "concrete"}],
    }


def culvert_inspections(c: int, n: int, rig: Rig) -> Iterator[tuple[dict[str, Any], RunFolder]]:
    """Culvert ``c``'s spec with its ``n`` synthetic inspections in time order: the same ones
    on every call (one seeded generator per culvert), so a build cut off inside a culvert
    continues with the inspections it had not imported."""
    rng = np.random.default_rng(1000 + c)
    spec = culvert_spec(c, rng)
    L, R = spec["length_m"], spec["diameter_m"] / 2
    truth = synthetic_truth(rng, n_defects=int(rng.integers(4, 12)), length_m=L, radius_m=R)
    for k in range(n):
        if k:
            truth = _evolve(truth, rng, k)
        yield spec, synthetic_inspection(spec["id"], k, truth, rng, rig)


def build_culvert(job: tuple[int, int]) -> tuple[list[float], list[float], list[float]]:
    """Register culvert ``c`` (unless it is) and import those of its ``n`` inspections the
    archive lacks, one by one, each in its own transaction as the importer runs; returns the
    import times, the track-update times and their CPU times (s) of those imported."""
    c, n = job
    a: Archive = _WORKER["archive"]
    cid = f"C{c:04d}"
    with a.sessions() as s:
        known = s.get(m.Culvert, cid) is not None
        have = set(s.scalars(select(m.Inspection.mission_id).where(m.Inspection.culvert_id == cid)))
    import_s: list[float] = []
    track_s: list[float] = _WORKER["track_s"]
    track_cpu_s: list[float] = _WORKER["track_cpu_s"]
    track_s.clear()
    track_cpu_s.clear()
    for spec, run in culvert_inspections(c, n, _WORKER["rig"]):
        if not known:
            with a.session() as s:
                add_culvert(s, parse_spec(spec))
            known = True
        if run.mission_id in have:
            continue
        t0 = time.perf_counter()
        with a.session() as s:
            imp.add_inspection(s, cid, run, None)
        import_s.append(time.perf_counter() - t0)
    return import_s, list(track_s), list(track_cpu_s)


def chunks(n_culverts: int, n_insp: int, every: int) -> list[tuple[int, int]]:
    """Culvert ranges [lo, hi) of about ``every`` inspections each (at least one culvert),
    the last one ending at ``n_culverts``: the build's checkpoints."""
    if n_culverts <= 0 or n_insp <= 0 or every <= 0:
        raise ValueError(
            f"culverts, inspections and checkpoint must be > 0, got {n_culverts}, {n_insp}, {every}"
        )
    step = max(1, round(every / n_insp))
    return [(lo, min(lo + step, n_culverts)) for lo in range(0, n_culverts, step)]


def spread(xs: list[float]) -> dict[str, float]:
    """Median, p95 and max (NaN for none)."""
    if not xs:
        return {"n": 0, "median": math.nan, "p95": math.nan, "max": math.nan}
    return {
        "n": len(xs),
        "median": statistics.median(xs),
        "p95": float(np.percentile(xs, 95)),
        "max": max(xs),
    }


class Checkpoints:
    """The build's checkpoints of one backend, one JSON line each in ``path``: what a resumed
    run skips, and what the summary is made of."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        if path.exists():
            for line in path.read_text().splitlines():
                if line.strip():
                    self.rows.append(json.loads(line))

    def done(self, hi: int) -> bool:
        return any(r.get("culverts") == hi and r.get("kind") == "build" for r in self.rows)

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as fh:  # a line is whole or absent (json is written at once)
            fh.write(json.dumps(row) + "\n")

    def builds(self) -> list[dict[str, Any]]:
        return sorted(
            (r for r in self.rows if r.get("kind") == "build"), key=lambda r: r["culverts"]
        )


def build(
    a: Archive,
    url: str,
    n_culverts: int,
    n_insp: int,
    workers: int,
    every: int,
    review_share: float,
    points: Checkpoints,
    log: Callable[[str], None],
    measure_at: Callable[[int], dict[str, Any]],
) -> None:
    """The archive, ``every`` inspections at a time (each culvert's inspections in order,
    culverts in parallel over ``workers`` processes); at each checkpoint the chunk's import
    and track-update times, the database size, reviews of a share of the chunk and the
    queries at that size, recorded in ``points``. Chunks recorded before are skipped."""
    with ProcessPoolExecutor(workers, initializer=_worker_init, initargs=(url,)) as pool:
        for lo, hi in chunks(n_culverts, n_insp, every):
            if points.done(hi):
                continue
            t0 = time.perf_counter()
            import_s: list[float] = []
            track_s: list[float] = []
            track_cpu_s: list[float] = []
            jobs = [(c, n_insp) for c in range(lo, hi)]
            for imp_s, trk_s, trk_cpu_s in pool.map(build_culvert, jobs, chunksize=2):
                import_s += imp_s
                track_s += trk_s
                track_cpu_s += trk_cpu_s
            build_s = time.perf_counter() - t0
            row: dict[str, Any] = {
                "kind": "build",
                "culverts": hi,
                "inspections": count(a, m.Inspection),
                "db_bytes": db_bytes(a),
                "chunk_build_s": build_s,
                "imported": len(import_s),
                "import": spread(import_s),
                "track_update": spread(track_s),
                "track_s": [round(t, 5) for t in track_s],
                "track_update_cpu": spread(track_cpu_s),
                "track_cpu_s": [round(t, 5) for t in track_cpu_s],
                "load": os.getloadavg(),
            }
            t1 = time.perf_counter()
            row["finding_reviews_added"] = add_reviews(
                a, range(lo, hi), review_share, np.random.default_rng(hi)
            )
            row["reviews_s"] = time.perf_counter() - t1
            row.update(measure_at(hi))
            row["time"] = datetime.now(UTC).isoformat(timespec="seconds")
            row["code"] = git_head()
            points.add(row)
            tr = row["track_update"]
            log(
                f"  {hi} culverts, {row['inspections']} inspections: db "
                f"{row['db_bytes'] / 1e6:.1f} MB, chunk {build_s:.0f} s, track update median "
                f"{1000 * tr['median']:.0f} ms p95 {1000 * tr['p95']:.0f} max "
                f"{1000 * tr['max']:.0f} ms (CPU median "
                f"{1000 * row['track_update_cpu']['median']:.0f} ms); "
                + ", ".join(f"{k[:-3]} {v:.0f}" for k, v in row.items() if k.endswith("_ms"))
                + f" ms; load {row['load'][0]:.1f}"
            )


def count(a: Archive, model: type[m.Base]) -> int:
    with a.sessions() as s:
        return int(s.scalar(select(func.count()).select_from(model)) or 0)


def reviewers(a: Archive) -> list[int]:
    """Six reviewers in two groups (created on first use)."""
    names = [(f"rev{g}{i}", g) for g in ("NAE", "SME") for i in range(3)]
    with a.session() as s:
        have = {n: i for n, i in s.execute(select(m.User.username, m.User.id))}
        for name, g in names:
            if name not in have:
                u = m.User(username=name, password_hash="x", role="reviewer", reviewer_group=g)
                s.add(u)
                s.flush()
                have[name] = u.id
    return [have[name] for name, _ in names]


def add_reviews(a: Archive, culverts: range, share: float, rng: np.random.Generator) -> int:
    """The six reviewers review ``share`` of the inspections of ``culverts`` completely (every
    finding, every scene), inserted in bulk in one transaction; inspections reviewed before
    (a resumed run) are left as they are. Returns the finding reviews added."""
    users = reviewers(a)
    ids = [f"C{c:04d}" for c in culverts]
    with a.session() as s:
        insp_ids = sorted(
            s.scalars(select(m.Inspection.id).where(m.Inspection.culvert_id.in_(ids)))
        )
        if not insp_ids:
            return 0
        chosen = sorted(
            rng.choice(insp_ids, size=max(1, round(share * len(insp_ids))), replace=False).tolist()
        )
        done = set(
            s.scalars(
                select(m.SceneReview.inspection_id)
                .where(m.SceneReview.inspection_id.in_(chosen))
                .distinct()
            )
        )
        findings = s.execute(
            select(m.Finding.id, m.Finding.inspection_id, m.Finding.scene)
            .where(m.Finding.inspection_id.in_([i for i in chosen if i not in done]))
            .order_by(m.Finding.id)
        ).all()
        now = m.utcnow()
        verdicts = rng.choice(m.VERDICTS, p=[0.6, 0.2, 0.2], size=(len(findings), len(users)))
        scores = rng.integers(1, 4, size=(len(findings), len(users)))
        f_rows = [
            {
                "finding_id": fid,
                "reviewer_id": u,
                "verdict": str(verdicts[i, j]),
                "description_score": int(scores[i, j]),
                "comment": "",
                "updated_at": now,
            }
            for i, (fid, _, _) in enumerate(findings)
            for j, u in enumerate(users)
        ]
        scenes = sorted({(iid, sc) for _, iid, sc in findings})
        missed = rng.random((len(scenes), len(users))) < 0.2
        s_rows = [
            {
                "inspection_id": iid,
                "scene": sc,
                "reviewer_id": u,
                "missed": bool(missed[i, j]),
                "comment": "",
                "updated_at": now,
            }
            for i, (iid, sc) in enumerate(scenes)
            for j, u in enumerate(users)
        ]
        if f_rows:
            s.execute(insert(m.FindingReview), f_rows)
        if s_rows:
            s.execute(insert(m.SceneReview), s_rows)
    return len(f_rows)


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


def median_ms(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and CPU time (ms) of ``repeats`` calls, after one call that warms caches and
    connections. The CPU time is this process's (the web app runs in it; a PostgreSQL server's
    own is not counted): on a loaded machine the wall time is mostly waiting for a core."""
    fn()
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return 1000.0 * statistics.median(walls), 1000.0 * statistics.median(cpus)


def timing(out: dict[str, Any], name: str, fn: Callable[[], object], repeats: int) -> None:
    """``out[name_ms]`` and ``out[name_cpu_ms]``: :func:`median_ms` of ``fn``."""
    out[f"{name}_ms"], out[f"{name}_cpu_ms"] = median_ms(fn, repeats)


def measure(a: Archive, n_built: int, rng: np.random.Generator) -> dict[str, Any]:
    """The queries and pages at the archive's present size: on ``n_built`` culverts, a sample
    of 20 (each request another culvert): the culvert page's queries and one culvert's history
    (the archive's models), then the web app's pages over HTTP and the review metrics."""
    sample = [f"C{c:04d}" for c in rng.choice(n_built, size=min(20, n_built), replace=False)]
    it = itertools.cycle(sample)
    out: dict[str, Any] = {}

    def with_session(fn: Callable[[Session], object]) -> Callable[[], object]:
        def call() -> object:
            with a.sessions() as s:
                return fn(s)

        return call

    timing(
        out, "culvert_page_queries", with_session(lambda s: culvert_page_queries(s, next(it))), 20
    )
    timing(out, "culvert_history", with_session(lambda s: culvert_history(s, next(it))), 20)
    client = web_client(a)
    if client is None:
        return out
    timing(out, "http_culvert_page", get(client, lambda: f"/culverts/{next(it)}"), 20)
    timing(out, "http_culverts_list", get(client, lambda: "/"), 5)
    timing(out, "http_culvert_history_json", get(client, lambda: f"/api/culverts/{next(it)}"), 10)
    out.update(measure_metrics(a, client, rng))
    return out


def measure_metrics(a: Archive, client: Any, rng: np.random.Generator) -> dict[str, Any]:
    """The review metrics: the whole archive's page (its first view computes, later ones may be
    served from the app's cache until a review changes) and its computation without the cache;
    one inspection's page (each request another reviewed inspection, so none is cached)."""
    from culvert_vision.archive.services import reviews

    with a.sessions() as s:
        reviewed = sorted(set(s.scalars(select(m.SceneReview.inspection_id).distinct())))
    out: dict[str, Any] = {}
    if not reviewed:
        return out
    t0, c0 = time.perf_counter(), time.process_time()
    get(client, lambda: "/metrics")()
    out["http_metrics_first_ms"] = 1000.0 * (time.perf_counter() - t0)
    out["http_metrics_first_cpu_ms"] = 1000.0 * (time.process_time() - c0)
    timing(out, "http_metrics", get(client, lambda: "/metrics"), 5)
    picks = itertools.cycle(rng.choice(reviewed, size=min(30, len(reviewed)), replace=False))
    timing(
        out,
        "http_metrics_inspection",
        get(client, lambda: f"/metrics?inspection={next(picks)}"),
        20,
    )

    def all_uncached() -> object:
        with a.sessions() as s:
            return reviews.metrics_of(s)

    timing(out, "metrics_all_uncached", all_uncached, 3)
    return out


def web_client(a: Archive) -> Any:
    """A client of the web app signed in as a fresh admin (None without the web extra)."""
    try:
        from fastapi.testclient import TestClient

        from culvert_vision.archive.services import accounts
        from culvert_vision.archive.web.app import create_app
    except ImportError:
        return None
    import secrets

    admin = f"bench-admin-{secrets.token_hex(4)}"  # an archive measured before has others
    with a.session() as s:
        accounts.create_user(s, admin, "bench-password-123", "admin")
    # The session cookie is Secure (__Host-): the client must speak https to get it back.
    client = TestClient(create_app(a), base_url="https://testserver")
    token = _csrf_of(client.get("/login").text)
    resp = client.post(
        "/login",
        data={"username": admin, "password": "bench-password-123", "csrf_token": token},
        follow_redirects=False,
    )
    if resp.status_code >= 400:
        raise RuntimeError(f"benchmark sign-in answered {resp.status_code}")
    return client


def get(client: Any, path: Callable[[], str]) -> Callable[[], object]:
    """A GET of ``path()`` that must answer 200."""

    def call() -> object:
        url = path()
        r = client.get(url)
        if r.status_code != 200:
            raise RuntimeError(f"GET {url}: {r.status_code}")
        return r

    return call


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

        from culvert_vision.archive.services import accounts, reviews
        from culvert_vision.archive.web.app import WebConfig, create_app
    except ImportError:
        return {}
    out: dict[str, Any] = {}

    def timed(fn: Callable[[Session], object]) -> Callable[[], object]:
        def call() -> object:
            with a.sessions() as s:
                return fn(s)

        return call

    timing(out, "metrics_from_sums", timed(reviews.metrics_of), repeats)
    timing(out, "metrics_from_reviews", timed(reviews.metrics_from_reviews), 3)
    # What a metrics page computes: the summary (SQL AVG over the sums) and the cache's key.
    timing(out, "metrics_summary", timed(reviews.metrics_summary), repeats)
    timing(out, "review_state", timed(reviews.review_state), 20)
    name = f"bench-rev-{os.getpid()}"
    with a.session() as s:
        accounts.create_user(s, name, "bench-password-123", "reviewer", group="SME")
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
            accounts.create_user(s, admin, "bench-password-123", "admin")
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
    timing(out, "csv_whole", timed(lambda s: reviews.sheet_csv(reviews.stored_answers(s))), 3)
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
    work.mkdir(parents=True, exist_ok=True)
    if not runs:
        quarter = {"frame_size": (320, 180), "closeup_size": (612, 512)}
        runs = [
            write_synthetic_run(work / f"syn-{k}", seed=k, n_defects=8, length_m=66.0, **quarter)
            for k in range(4)
        ]
    a = init_archive(f"sqlite:///{work / 'store-bench.db'}", work / "store")
    with a.session() as s:
        add_culvert(s, parse_spec({"id": "bench", "length_m": 66.0, "diameter_m": 1.2}))
    rows: list[dict[str, Any]] = []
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
    run_total = sum(int(r["run_bytes"]) for r in rows)
    return {
        "runs": rows,
        "store_bytes": total,
        "run_bytes": run_total,
        "store_to_run_ratio": total / max(run_total, 1),
        "import_s_median": statistics.median(float(r["s"]) for r in rows),
    }


def measure_existing(url: str, review_share: float, log: Callable[[str], None]) -> dict[str, Any]:
    """The queries on an archive built earlier by this script (e.g. a build that was cut off);
    reviews are added first where it has none."""
    a = open_archive(url)
    n_c, n_i = count(a, m.Culvert), count(a, m.Inspection)
    log(f"existing archive: {n_c} culverts, {n_i} inspections, {db_bytes(a) / 1e6:.0f} MB")
    out: dict[str, Any] = {"culverts": n_c, "inspections": n_i, "db_bytes": db_bytes(a)}
    if count(a, m.FindingReview) == 0:
        out["finding_reviews"] = add_reviews(a, range(n_c), review_share, np.random.default_rng(5))
    out.update(measure(a, n_c - 1, np.random.default_rng(9)))  # the last may be half built
    for k, v in out.items():
        if k.endswith("_ms"):
            log(f"  {k}: {v:.1f} ms")
    a.dispose()
    return out


def summary(points: Checkpoints) -> dict[str, Any]:
    """The whole build from its checkpoints: import and track-update times over every
    inspection imported, the database's growth per inspection between checkpoints (linear:
    about the same in each), and the last checkpoint's queries."""
    rows = points.builds()
    if not rows:
        return {}
    track_s = [t for r in rows for t in r["track_s"]]
    track_cpu_s = [t for r in rows for t in r.get("track_cpu_s", [])]
    empty = [r["db_bytes"] for r in points.rows if r.get("kind") == "empty"]
    sizes = [(0, empty[0])] if empty else []
    sizes += [(r["inspections"], r["db_bytes"]) for r in rows]
    per = [(b1 - b0) / (n1 - n0) for (n0, b0), (n1, b1) in itertools.pairwise(sizes) if n1 > n0]
    last = rows[-1]
    out: dict[str, Any] = {
        "culverts": last["culverts"],
        "inspections": last["inspections"],
        "db_bytes": last["db_bytes"],
        "db_bytes_per_inspection": last["db_bytes"] / max(last["inspections"], 1),
        "db_bytes_per_inspection_by_checkpoint": per,
        "track_update": spread(track_s),
        "track_update_cpu": spread(track_cpu_s),
        "track_update_cpu_checkpoints": sum("track_cpu_s" in r for r in rows),
        "import_median_s": statistics.median(r["import"]["median"] for r in rows if r["imported"]),
        "build_s": sum(r["chunk_build_s"] for r in rows),
        "load_range": [min(r["load"][0] for r in rows), max(r["load"][0] for r in rows)],
    }
    out.update({k: v for k, v in last.items() if k.endswith("_ms")})
    final = [r for r in points.rows if r.get("kind") == "final"]
    if final:  # measured again once the build was done
        out["final"] = final[-1]
    later = [r for r in points.rows if r.get("kind") == "metrics"]
    if later:
        out["metrics_rerun"] = later[-1]
    return out


def git_head() -> str:
    """The commit the benchmark ran (the build may span restarts with changed code)."""
    import subprocess

    out = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"],
        cwd=Path(__file__).parent,
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.strip() or "unknown"


# -- main ----------------------------------------------------------------------------------------
@contextlib.contextmanager
def backend_url(name: str, work: Path, keep: bool) -> Iterator[str]:
    """The backend's database: a SQLite file in ``work``; on PostgreSQL a database of
    $CULVERT_VISION_TEST_POSTGRES_URL's server, else of a throwaway server of the installed
    PostgreSQL, kept in ``work/pg`` (and the database with it) when ``keep``."""
    if name == "sqlite":
        yield f"sqlite:///{work / 'bench.db'}"
        return
    server = os.environ.get(PG_ENV)
    if server and not keep:
        with temporary_database(server) as url:
            yield url
        return
    if server:
        yield _ensure_database(server, "cv_archive_bench")
        return
    with TemporaryPostgres(root=work / "pg" if keep else None) as server_url:
        if keep:
            yield _ensure_database(server_url, "cv_archive_bench")
        else:
            with temporary_database(server_url) as url:
                yield url


def _ensure_database(server_url: str, name: str) -> str:
    from sqlalchemy import create_engine
    from sqlalchemy.engine import make_url

    admin = create_engine(server_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as c:
            there = c.execute(text("SELECT 1 FROM pg_database WHERE datname = :n"), {"n": name})
            if there.first() is None:
                c.execute(text(f'CREATE DATABASE "{name}"'))
    finally:
        admin.dispose()
    return make_url(server_url).set(database=name).render_as_string(hide_password=False)


def run_backend(
    args: argparse.Namespace, name: str, work: Path, log: Callable[[str], None]
) -> dict[str, Any]:
    """Build (or continue building) one backend's archive in ``work/name`` and measure it."""
    n_c = 60 if args.small else args.culverts
    folder = work / name
    folder.mkdir(parents=True, exist_ok=True)
    points = Checkpoints(folder / "checkpoints.jsonl")
    with backend_url(name, folder, keep=args.work is not None) as url:
        a = init_archive(url, folder / "store")
        if args.measure_only or args.metrics_only:
            # A finished build measured again: everything, or the metrics only.
            if args.measure_only:
                kind, what = "final", "measured"
                measured = measure(a, n_c, np.random.default_rng(7))
            else:
                kind, what = "metrics", "metrics"
                measured = measure_metrics(a, web_client(a), np.random.default_rng(9))
            row = {
                "kind": kind,
                "inspections": count(a, m.Inspection),
                "finding_reviews": count(a, m.FindingReview),
                "load": os.getloadavg(),
                "time": datetime.now(UTC).isoformat(timespec="seconds"),
                **measured,
                **measure_reviews(a),
                "code": git_head(),
            }
            points.add(row)
            log(f"{name}: {what} at {row['inspections']} inspections: " + json.dumps(row))
        else:
            have = count(a, m.Inspection)
            log(
                f"{name}: building {n_c} culverts x {args.inspections} inspections"
                + (f" (continuing from {have})" if have else "")
            )
            if not points.rows and have == 0:
                points.add({"kind": "empty", "db_bytes": db_bytes(a)})
            build(
                a,
                url,
                n_c,
                args.inspections,
                args.workers,
                args.checkpoint,
                args.review_share,
                points,
                log,
                lambda hi: measure(a, hi, np.random.default_rng(hi)),
            )
        a.dispose()
    r = summary(points)
    if r:
        tr = r["track_update"]
        log(
            f"{name}: {r['inspections']} inspections, track update median "
            f"{1000 * tr['median']:.0f} ms, p95 {1000 * tr['p95']:.0f} ms, max "
            f"{1000 * tr['max']:.0f} ms; db {r['db_bytes'] / 1e6:.0f} MB = "
            f"{r['db_bytes_per_inspection'] / 1e3:.1f} kB/inspection"
        )
        for k, v in r.items():
            if k.endswith("_ms"):
                log(f"  {k}: {v:.1f} ms")
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--culverts", type=int, default=2000)
    ap.add_argument("--inspections", type=int, default=10)
    ap.add_argument("--small", action="store_true", help="60 culverts (a quick run)")
    ap.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    ap.add_argument("--workers", type=int, default=2, help="build processes (culverts in parallel)")
    ap.add_argument(
        "--checkpoint", type=int, default=2000, help="measure every this many inspections"
    )
    ap.add_argument(
        "--work",
        type=Path,
        help="keep the archives (SQLite file, PostgreSQL cluster) and checkpoints here, and "
        "continue a build found there; default: a temporary folder, deleted at the end",
    )
    ap.add_argument(
        "--metrics-only",
        action="store_true",
        help="no building: measure the review metrics of the archives in --work again",
    )
    ap.add_argument(
        "--measure-only",
        action="store_true",
        help="no building: measure the pages and metrics of the archives in --work again",
    )
    ap.add_argument(
        "--review-share",
        type=float,
        default=0.1,
        help="share of each checkpoint's inspections the six reviewers review completely",
    )
    ap.add_argument("--skip-store", action="store_true", help="no store-growth part")
    ap.add_argument("--store-only", action="store_true", help="only the store-growth part")
    ap.add_argument(
        "--existing", help="measure an archive already built (its URL) instead of building one"
    )
    ap.add_argument("--runs", type=Path, nargs="*", default=[], help="run folders for the store")
    args = ap.parse_args()
    if (args.metrics_only or args.measure_only) and args.work is None:
        ap.error("--metrics-only and --measure-only measure the archives of --work DIR: pass it")
    # A kill (SIGTERM) unwinds like Ctrl-C, so a throwaway PostgreSQL is stopped (and deleted).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    n_c = 60 if args.small else args.culverts
    results: dict[str, Any] = {"culverts": n_c, "inspections_per_culvert": args.inspections}

    def log(msg: str) -> None:
        print(msg, flush=True)

    with contextlib.ExitStack() as stack:
        if args.work is None:
            work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="cv-archive-")))
        else:
            work = args.work.resolve()
            work.mkdir(parents=True, exist_ok=True)
        if not (args.skip_store or args.metrics_only or args.measure_only):
            log("store growth on run folders:")
            results["store"] = store_growth(list(args.runs), work / "store-bench", log)
        if args.store_only:
            print(json.dumps(results))
            return
        if args.existing:
            results["existing"] = measure_existing(args.existing, args.review_share, log)
            print(json.dumps(results))
            return
        backends = ["sqlite", "postgresql"] if args.backend == "both" else [args.backend]
        for name in backends:
            results[name] = run_backend(args, name, work, log)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
