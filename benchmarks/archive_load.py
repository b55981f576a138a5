"""The archive under load: robots pushing run folders while reviewers browse and review, against
a real ``culvert-vision archive serve --workers N`` on 127.0.0.1, on SQLite and PostgreSQL.

For a fixed time (``--duration``) a bounded number of simulated clients work at once:

- ``--robots`` robots, each pushing its own run folders one after another (``archive push``'s
  own client: manifest, files, import) to a culvert of its own, pausing ``--robot-pause-s``
  between pushes; the run folders are written once (tests/synthetic_runs.py: 10 m, 3 defects,
  camera-1 frames and close-ups as PNG) and reused by every backend;
- ``--reviewers`` reviewers, each signed in through the login form, then in a loop: the
  culverts list, a culvert's page, an inspection's review form, and a posted review of one
  to three of its findings (every fifth time the metrics page), with an exponential think
  time of mean ``--think-s`` between requests.

It prints requests per second, p50/p95/p99 latency (time to the response's headers, ms) per
route and the errors (every 5xx, unexpected 4xx, transport errors). After the run it opens the
database and verifies every acknowledged write: each push answered with an inspection is that
inspection with all its files, each review answered 303 is in the database as the reviewer's
last acknowledged answer (verdict and comment), and ``archive check`` finds the archive
consistent. The machine's load average (before, after) is part of the figures, and the CPU
the server's processes and PostgreSQL's used per request (Linux /proc), which a machine shared
with other work inflates far less than the latencies.

Run: nice -n 15 .venv/bin/python benchmarks/archive_load.py [--backend sqlite|postgresql|both]
[--workers 2] [--duration 60] [--robots 5] [--reviewers 30] [--work DIR]. PostgreSQL:
$CULVERT_VISION_TEST_POSTGRES_URL, else a throwaway server of the installed PostgreSQL. The
last line is JSON. ``tests/archive/test_archive_load.py`` runs a short version.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import re
import statistics
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import func, select

from culvert_vision.archive import models as m
from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import init_archive, open_archive
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.push import PushFailed, build_manifest, push_run
from culvert_vision.archive.services.accounts import create_token, create_user
from culvert_vision.archive.testing import (
    PostgresUnavailable,
    TemporaryPostgres,
    archive_server,
    free_port,
    temporary_database,
)

# The synthetic run folders are test helpers (tests/synthetic_runs.py).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from synthetic_runs import write_synthetic_run

PASSWORD = "reviewer-load-pass"
VERDICTS = ("Confirmed", "Partially Confirmed", "Not Confirmed")
#: paths as route names: ids replaced by placeholders
ROUTES = (
    (re.compile(r"^/culverts/[^/]+$"), "GET /culverts/{id}"),
    (re.compile(r"^/inspections/\d+/review$"), "{method} /inspections/{id}/review"),
    (re.compile(r"^/api/push/[^/]+/files/.*$"), "PUT /api/push/{id}/files/{path}"),
    (re.compile(r"^/api/push/[^/]+/commit$"), "POST /api/push/{id}/commit"),
)


def route_of(method: str, path: str) -> str:
    for rx, name in ROUTES:
        if rx.match(path):
            return name.format(method=method, id="{id}", path="{path}")
    return f"{method} {path}"


@dataclass
class Recorder:
    """Latencies per route and the errors, from every client thread."""

    latencies: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    errors: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, route: str, seconds: float, status: int, expected: tuple[int, ...]) -> None:
        with self.lock:
            self.latencies[route].append(seconds)
            if status >= 500 or status not in expected:
                self.errors.append(f"{route}: HTTP {status}")

    def failed(self, what: str) -> None:
        with self.lock:
            self.errors.append(what)


class Timed:
    """httpx event hooks timing each request to its response's headers, by route."""

    def __init__(self, rec: Recorder, expected: tuple[int, ...] = (200, 303)) -> None:
        self.rec, self.expected = rec, expected

    def request(self, request: httpx.Request) -> None:
        request.extensions["t0"] = time.perf_counter()

    def response(self, response: httpx.Response) -> None:
        req = response.request
        dt = time.perf_counter() - req.extensions["t0"]
        self.rec.add(route_of(req.method, req.url.path), dt, response.status_code, self.expected)


@dataclass
class Setup:
    db: str
    tokens: list[str]
    reviewers: list[str]
    culverts: list[str]


def write_runs(root: Path, robots: int, per_robot: int) -> list[list[Path]]:
    """Each robot's run folders (written once; a later call with the same root reuses them)."""
    out: list[list[Path]] = []
    for k in range(robots):
        runs = []
        for j in range(per_robot):
            d = root / f"robot-{k}" / f"run-{j:03d}"
            if not (d / "findings.json").is_file():
                write_synthetic_run(
                    d,
                    seed=1000 + 100 * k + j,
                    n_defects=3,
                    length_m=10.0,
                    frame_size=(320, 180),
                    closeup_size=(306, 256),
                )
            runs.append(d)
        out.append(runs)
    return out


def build_archive(
    db: str, store: Path, base_runs: list[Path], robots: int, reviewers: int
) -> Setup:
    """An archive with one culvert per robot (each holding one first inspection, so every
    culvert page has content), robot tokens and reviewer accounts (two groups)."""
    a = init_archive(db, store)
    culverts = [f"robot-{k}" for k in range(robots)]
    with a.session() as s:
        for cid in culverts:
            add_culvert(
                s, parse_spec({"id": cid, "name": cid, "length_m": 10.0, "diameter_m": 1.2})
            )
        for cid, run in zip(culverts, base_runs, strict=True):
            import_run(s, a.store_root, run, cid)
        tokens = [create_token(s, f"spot-{k:02d}")[1] for k in range(robots)]
        names = [f"rev{k:02d}" for k in range(reviewers)]
        for k, name in enumerate(names):
            create_user(s, name, PASSWORD, "reviewer", group="NAE" if k % 2 else "SME")
    a.dispose()
    return Setup(db, tokens, names, culverts)


@dataclass
class Acked:
    """The writes the server acknowledged: pushes (mission id, inspection id, files) and each
    reviewer's last acknowledged answer per finding."""

    pushes: list[tuple[str, int, int]] = field(default_factory=list)
    reviews: dict[tuple[str, int], tuple[str, str]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)


def robot(
    base: str, token: str, culvert: str, runs: list[Path], deadline: float, pause_s: float,
    rec: Recorder, acked: Acked,
) -> None:  # fmt: skip
    t = Timed(rec)
    hooks = {"request": [t.request], "response": [t.response]}
    with httpx.Client(base_url=base, timeout=120.0, event_hooks=hooks) as client:  # type: ignore[arg-type]
        for run in runs:
            if time.monotonic() > deadline:
                return
            t0 = time.perf_counter()
            try:
                res = push_run(run, "", token, culvert=culvert, client=client, attempts=1)
            except PushFailed as exc:
                rec.failed(f"push of {run.name} failed: {exc}")
                continue
            rec.add("push (whole)", time.perf_counter() - t0, 200, (200,))
            if res.inspection_id is not None and res.mission_id is not None:
                with acked.lock:
                    acked.pushes.append((res.mission_id, res.inspection_id, res.files))
            time.sleep(pause_s)


CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')


def sign_in(client: httpx.Client, name: str) -> None:
    page = client.get("/login")
    token = CSRF.search(page.text)
    assert token, "no CSRF token on the login form"
    r = client.post(
        "/login",
        data={"username": name, "password": PASSWORD, "csrf_token": token.group(1), "next": "/"},
        follow_redirects=False,
    )
    if r.status_code != 303:
        raise RuntimeError(f"{name} could not sign in: HTTP {r.status_code}")


def review_step(
    client: httpx.Client, name: str, culvert: str, rng: random.Random, n: int, acked: Acked
) -> None:
    """One culvert page, one inspection's review form, one posted review."""
    page = client.get(f"/culverts/{culvert}")
    ids = sorted({int(i) for i in re.findall(r"/inspections/(\d+)", page.text)})
    if not ids:
        return
    iid = rng.choice(ids)
    form = client.get(f"/inspections/{iid}/review")
    csrf = CSRF.search(form.text)
    fids = sorted({int(f) for f in re.findall(r'name="verdict-(\d+)"', form.text)})
    if csrf is None or not fids:
        return
    chosen = rng.sample(fids, min(len(fids), rng.randint(1, 3)))
    answers = {f: (rng.choice(VERDICTS), f"{name} pass {n}") for f in chosen}
    data = {"csrf_token": csrf.group(1)}
    for f, (verdict, comment) in answers.items():
        data[f"verdict-{f}"], data[f"score-{f}"], data[f"comment-{f}"] = verdict, "2", comment
    r = client.post(f"/inspections/{iid}/review", data=data, follow_redirects=False)
    if r.status_code == 303:
        with acked.lock:
            for f, answer in answers.items():
                acked.reviews[(name, f)] = answer


def reviewer(
    base: str, name: str, culverts: list[str], deadline: float, think_s: float, seed: int,
    rec: Recorder, acked: Acked,
) -> None:  # fmt: skip
    rng = random.Random(seed)
    t = Timed(rec)
    hooks = {"request": [t.request], "response": [t.response]}
    with httpx.Client(base_url=base, timeout=60.0, event_hooks=hooks) as client:  # type: ignore[arg-type]
        try:
            sign_in(client, name)
        except (RuntimeError, httpx.TransportError) as exc:
            rec.failed(str(exc))
            return
        n = 0
        while n == 0 or time.monotonic() < deadline:  # one round at least
            n += 1
            try:
                client.get("/")
                time.sleep(rng.expovariate(1.0 / think_s))
                review_step(client, name, rng.choice(culverts), rng, n, acked)
                if n % 5 == 0:
                    client.get("/metrics")
            except httpx.TransportError as exc:
                rec.failed(f"{name}: {type(exc).__name__}: {exc}")
            time.sleep(rng.expovariate(1.0 / think_s))


def verify(db: str, acked: Acked) -> dict[str, Any]:
    """Every acknowledged write in the database, and ``archive check``'s verdict."""
    a = open_archive(db)
    lost: list[str] = []
    try:
        with a.session() as s:
            for mission, iid, n_files in acked.pushes:
                insp = s.scalar(select(m.Inspection).where(m.Inspection.mission_id == mission))
                files = s.scalar(
                    select(func.count())
                    .select_from(m.InspectionFile)
                    .where(m.InspectionFile.inspection_id == iid)
                )
                if insp is None or insp.id != iid or files != n_files:
                    lost.append(f"push of {mission} (inspection {iid})")
            users = {u.username: u.id for u in s.scalars(select(m.User))}
            for (name, fid), (verdict, comment) in acked.reviews.items():
                row = s.scalar(
                    select(m.FindingReview).where(
                        m.FindingReview.reviewer_id == users[name],
                        m.FindingReview.finding_id == fid,
                    )
                )
                if row is None or (row.verdict, row.comment) != (verdict, comment):
                    lost.append(f"review of finding {fid} by {name}")
        rep = check_archive(a)
    finally:
        a.dispose()
    return {"lost": lost, "check_ok": rep.ok, "check_problems": rep.problems}


def tree_cpu_s(pid: int) -> float | None:
    """CPU seconds a process and its descendants have used (Linux /proc: its own and its
    reaped children's, and every live descendant's the same way); None where unreadable."""
    tick = os.sysconf("SC_CLK_TCK")
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total = sum(int(v) for v in fields[11:15]) / tick  # utime stime cutime cstime
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                total += tree_cpu_s(int(child)) or 0.0
    except (OSError, ValueError, IndexError):
        return None
    return total


def postgres_pid(db: str) -> int | None:
    """The local PostgreSQL server's postmaster (the parent of a backend), else None."""
    if not db.startswith("postgresql"):
        return None
    from sqlalchemy import create_engine, text

    eng = create_engine(db)
    try:
        with eng.connect() as c:
            backend = int(c.execute(text("SELECT pg_backend_pid()")).scalar_one())
        status = Path(f"/proc/{backend}/status").read_text()
    except OSError:
        return None
    finally:
        eng.dispose()
    return next((int(ln.split()[1]) for ln in status.splitlines() if ln.startswith("PPid:")), None)


def cpu_ms_per_request(before: float | None, after: float | None, n: int) -> float | None:
    if before is None or after is None or not n:
        return None
    return round(1e3 * (after - before) / n, 1)


def percentiles(xs: list[float]) -> dict[str, float]:
    qs = statistics.quantiles(xs, n=100, method="inclusive") if len(xs) > 1 else xs * 99
    return {"p50_ms": 1e3 * qs[49], "p95_ms": 1e3 * qs[94], "p99_ms": 1e3 * qs[98]}


def run_load(
    db: str,
    store: Path,
    runs: list[list[Path]],
    *,
    workers: int = 2,
    duration_s: float = 60.0,
    reviewers: int = 30,
    think_s: float = 1.0,
    robot_pause_s: float = 1.0,
    log: Path | None = None,
) -> dict[str, Any]:
    """One load run against a fresh archive at ``db`` (see the module docstring); its figures."""
    setup = build_archive(db, store, [r[0] for r in runs], len(runs), reviewers)
    rec, acked = Recorder(), Acked()
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    serve = ("--workers", str(workers), "--insecure-cookie")  # plain http on 127.0.0.1
    load_before = os.getloadavg()
    pg = postgres_pid(db)
    with archive_server(db, port, *serve, log=log, start_s=300.0) as proc:
        cpu0 = (tree_cpu_s(proc.pid), tree_cpu_s(pg) if pg else None)
        deadline = time.monotonic() + duration_s
        threads = [
            threading.Thread(
                target=robot,
                args=(base, tok, cid, r[1:], deadline, robot_pause_s, rec, acked),
            )
            for tok, cid, r in zip(setup.tokens, setup.culverts, runs, strict=True)
        ] + [
            threading.Thread(
                target=reviewer,
                args=(base, name, setup.culverts, deadline, think_s, 7 + k, rec, acked),
            )
            for k, name in enumerate(setup.reviewers)
        ]
        t0 = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        elapsed = time.monotonic() - t0
        cpu1 = (tree_cpu_s(proc.pid), tree_cpu_s(pg) if pg else None)
    load_after = os.getloadavg()
    n_requests = sum(len(v) for k, v in rec.latencies.items() if k != "push (whole)")
    checked = verify(db, acked)
    return {
        "backend": db.split(":", 1)[0].split("+")[0],
        "workers": workers,
        "robots": len(runs),
        "reviewers": reviewers,
        "duration_s": round(elapsed, 1),
        "requests": n_requests,
        "requests_per_s": round(n_requests / elapsed, 1),
        "routes": {
            k: {"n": len(v), **{q: round(x, 1) for q, x in percentiles(v).items()}}
            for k, v in sorted(rec.latencies.items())
        },
        "errors": len(rec.errors),
        "error_samples": rec.errors[:10],
        "five_xx": sum("HTTP 5" in e for e in rec.errors),
        "pushes_acknowledged": len(acked.pushes),
        "reviews_acknowledged": len(acked.reviews),
        "lost_writes": checked["lost"],
        "check_ok": checked["check_ok"],
        "check_problems": {k: v for k, v in checked["check_problems"].items() if v},
        # CPU the server's processes (and PostgreSQL's) used per request: unlike latency, a
        # figure a machine shared with other work does not inflate much
        "server_cpu_ms_per_request": cpu_ms_per_request(cpu0[0], cpu1[0], n_requests),
        "postgres_cpu_ms_per_request": cpu_ms_per_request(cpu0[1], cpu1[1], n_requests),
        "loadavg_before": [round(x, 2) for x in load_before],
        "loadavg_after": [round(x, 2) for x in load_after],
    }


@contextlib.contextmanager
def database(backend: str, work: Path) -> Iterator[str]:
    """An empty database of the backend: a SQLite file in ``work``, or a new database on
    $CULVERT_VISION_TEST_POSTGRES_URL's server or on a throwaway one."""
    if backend == "sqlite":
        path = work / "load-sqlite" / "archive.db"
        path.parent.mkdir(parents=True, exist_ok=True)
        for p in path.parent.glob("archive.db*"):
            p.unlink()
        yield f"sqlite:///{path}"
        return
    env = os.environ.get("CULVERT_VISION_TEST_POSTGRES_URL")
    if env:
        with temporary_database(env) as url:
            yield url
        return
    with TemporaryPostgres() as server, temporary_database(server) as url:
        yield url


def print_figures(fig: dict[str, Any]) -> None:
    print(
        f"\n{fig['backend']}, {fig['workers']} workers, {fig['robots']} robots, "
        f"{fig['reviewers']} reviewers, {fig['duration_s']} s: {fig['requests']} requests, "
        f"{fig['requests_per_s']} /s; load average {fig['loadavg_before']} -> "
        f"{fig['loadavg_after']}"
    )
    print(
        f"  CPU per request: server {fig['server_cpu_ms_per_request']} ms, PostgreSQL "
        f"{fig['postgres_cpu_ms_per_request']} ms"
    )
    print(f"  {'route':40s} {'n':>6s} {'p50 ms':>8s} {'p95 ms':>8s} {'p99 ms':>8s}")
    for route, r in fig["routes"].items():
        print(f"  {route:40s} {r['n']:6d} {r['p50_ms']:8.1f} {r['p95_ms']:8.1f} {r['p99_ms']:8.1f}")
    print(
        f"  errors {fig['errors']} (5xx {fig['five_xx']}), pushes acknowledged "
        f"{fig['pushes_acknowledged']}, reviews acknowledged {fig['reviews_acknowledged']}, "
        f"lost {len(fig['lost_writes'])}, archive check {'ok' if fig['check_ok'] else 'FAILED'}"
    )
    for e in fig["error_samples"]:
        print(f"    {e}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=["sqlite", "postgresql", "both"], default="both")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of load")
    ap.add_argument("--robots", type=int, default=5)
    ap.add_argument("--reviewers", type=int, default=30)
    ap.add_argument("--think-s", type=float, default=1.0, help="reviewers' mean think time")
    ap.add_argument("--robot-pause-s", type=float, default=1.0)
    ap.add_argument("--runs-per-robot", type=int, default=20, help="run folders each robot has")
    ap.add_argument("--work", type=Path, default=None, help="keep run folders and logs here")
    args = ap.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="cv-load-"))
    work.mkdir(parents=True, exist_ok=True)
    runs = write_runs(work / "runs", args.robots, args.runs_per_robot + 1)
    backends = ["sqlite", "postgresql"] if args.backend == "both" else [args.backend]
    out: list[dict[str, Any]] = []
    for backend in backends:
        try:
            with database(backend, work) as db:
                fig = run_load(
                    db,
                    work / f"store-{backend}-{time.time_ns()}",
                    runs,
                    workers=args.workers,
                    duration_s=args.duration,
                    reviewers=args.reviewers,
                    think_s=args.think_s,
                    robot_pause_s=args.robot_pause_s,
                    log=work / f"serve-{backend}.log",
                )
        except PostgresUnavailable as exc:
            print(f"{backend}: skipped ({exc})")
            continue
        print_figures(fig)
        out.append(fig)
    n_files = len(build_manifest(runs[0][0], None)["files"])
    print(json.dumps({"runs": out, "files_per_run": n_files}))
    ok = all(not f["five_xx"] and not f["lost_writes"] and f["check_ok"] for f in out)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
