"""CPU per request of each route the load benchmark's clients call, server side, on an archive
as ``benchmarks/archive_load.py`` leaves one: ``--culverts`` culverts with ``--inspections``
inspections each (real run folders pushed through the importer: each robot's own series),
thirty reviewers who have reviewed part of them.

The web app runs in this process (FastAPI's TestClient, one request at a time), so this
process's CPU time over a request is that request's cost in the server (a PostgreSQL server's
own CPU is not counted; its share is small next to the app's). Unlike latency under load, the
figure does not depend on what else the machine runs: it is what a route costs every time, and
what a saturated 2-core machine divides between the requests. ``--profile ROUTE`` prints that
route's cProfile (cumulative) as well.

Run: nice -n 15 .venv/bin/python benchmarks/archive_route_cpu.py [--backend postgresql|sqlite]
[--culverts 5] [--inspections 12] [--repeats 20] [--work DIR] [--profile "GET /culverts/{id}"].
Medians (and p95) of ``--repeats`` requests per route, after every culvert page and review
form was viewed once (as the load's thirty reviewers soon have: what the app keeps per culvert
or inspection is then at hand); the last line is JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import pstats
import random
import re
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sqlalchemy import create_engine, select

from archive_load import CSRF, VERDICTS, Setup, build_archive, database, sign_in, write_runs
from culvert_vision.archive.db import open_archive
from culvert_vision.archive.importer import import_run


def fill(db: str, runs: list[list[Path]]) -> None:
    """Every robot's further runs imported into its culvert (the load run's pushes)."""
    a = open_archive(db)
    try:
        for k, series in enumerate(runs):
            for run in series[1:]:
                with a.session() as s:
                    import_run(s, a.store_root, run, f"robot-{k}")
    finally:
        a.dispose()


def built(db: str, work: Path, runs: list[list[Path]], n_culverts: int) -> Setup:
    """The archive at ``db``: built when empty, else the one a run before built."""
    from sqlalchemy import inspect

    from culvert_vision.archive.models import Culvert, User

    a = open_archive(db) if inspect(create_engine(db)).has_table("culverts") else None
    if a is None:
        store = work / f"store-{time.time_ns()}"
        setup = build_archive(db, store, [r[0] for r in runs], n_culverts, 30)
        fill(db, runs)
        return setup
    try:
        with a.session() as s:
            culverts = list(s.scalars(select(Culvert.id).order_by(Culvert.id)))
            names = list(s.scalars(select(User.username).order_by(User.username)))
    finally:
        a.dispose()
    return Setup(db, [], names, culverts)


def signed_in(app: Any, name: str) -> Any:
    from fastapi.testclient import TestClient

    # The session cookie is Secure (__Host-): the client must speak https to get it back.
    client = TestClient(app, base_url="https://testserver")
    sign_in(client, name)  # the load's own sign-in (TestClient is an httpx.Client)
    return client


def routes(client: Any, culverts: list[str], rng: random.Random) -> dict[str, Callable[[], Any]]:
    """One call of each route the load's reviewers make (each on a random culvert/inspection)."""

    def culvert_page() -> Any:
        return client.get(f"/culverts/{rng.choice(culverts)}")

    def inspection_ids() -> list[int]:
        page = client.get(f"/culverts/{rng.choice(culverts)}").text
        return sorted({int(i) for i in re.findall(r"/inspections/(\d+)", page)})

    ids = [i for _ in culverts for i in inspection_ids()]
    for c in culverts:  # every page viewed once, as thirty reviewers soon have
        client.get(f"/culverts/{c}")
    for i in set(ids):
        client.get(f"/inspections/{i}/review")

    def review_form() -> Any:
        return client.get(f"/inspections/{rng.choice(ids)}/review")

    def post_review() -> Any:
        iid = rng.choice(ids)
        form = client.get(f"/inspections/{iid}/review").text
        csrf = CSRF.search(form)
        fids = sorted({int(f) for f in re.findall(r'name="verdict-(\d+)"', form)})
        assert csrf is not None and fids
        data = {"csrf_token": csrf.group(1)}
        for f in rng.sample(fids, min(len(fids), 2)):
            data[f"verdict-{f}"], data[f"score-{f}"] = rng.choice(VERDICTS), "2"
            data[f"comment-{f}"] = "route cpu"
        t0 = time.process_time()
        r = client.post(f"/inspections/{iid}/review", data=data, follow_redirects=False)
        assert r.status_code == 303, r.status_code
        return time.process_time() - t0  # the POST alone, not the form read before it

    return {
        "GET /": lambda: client.get("/"),
        "GET /culverts/{id}": culvert_page,
        "GET /inspections/{id}/review": review_form,
        "POST /inspections/{id}/review": post_review,
        "GET /metrics": lambda: client.get("/metrics"),
    }


def measure(call: Callable[[], Any], repeats: int) -> dict[str, float]:
    """Median and p95 CPU ms of ``repeats`` calls, after one warming call."""
    call()
    cpus = []
    for _ in range(repeats):
        c0 = time.process_time()
        got = call()
        cpus.append(got if isinstance(got, float) else time.process_time() - c0)
        if hasattr(got, "status_code") and got.status_code != 200:
            raise RuntimeError(f"HTTP {got.status_code}")
    qs = statistics.quantiles(cpus, n=20, method="inclusive")
    return {"cpu_ms_p50": 1e3 * statistics.median(cpus), "cpu_ms_p95": 1e3 * qs[18]}


def profile(call: Callable[[], Any], repeats: int) -> str:
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeats):
        call()
    prof.disable()
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(40)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=["sqlite", "postgresql"], default="postgresql")
    ap.add_argument("--culverts", type=int, default=5)
    ap.add_argument("--inspections", type=int, default=12, help="per culvert")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--work", type=Path, default=None, help="keep run folders here")
    ap.add_argument(
        "--db", default=None, help="build into this empty database once; later runs reuse it"
    )
    ap.add_argument("--profile", default=None, help="a route name, e.g. 'GET /culverts/{id}'")
    args = ap.parse_args(argv)
    from culvert_vision.archive.web.app import create_app

    work = args.work or Path(tempfile.mkdtemp(prefix="cv-route-cpu-"))
    runs = write_runs(work / "runs", args.culverts, args.inspections)
    with contextlib.ExitStack() as stack:
        db = args.db or stack.enter_context(database(args.backend, work))
        t0 = time.perf_counter()
        setup = built(db, work, runs, args.culverts)
        built_s = time.perf_counter() - t0
        a = open_archive(db)
        try:
            client = signed_in(create_app(a), setup.reviewers[0])
            calls = routes(client, setup.culverts, random.Random(5))
            out = {name: measure(call, args.repeats) for name, call in calls.items()}
            text = profile(calls[args.profile], args.repeats) if args.profile else ""
        finally:
            a.dispose()
    print(
        f"{args.backend}: {args.culverts} culverts x {args.inspections} inspections "
        f"(built in {built_s:.0f} s); CPU ms per request, this process"
    )
    for name, r in out.items():
        print(f"  {name:34s} p50 {r['cpu_ms_p50']:7.1f}  p95 {r['cpu_ms_p95']:7.1f}")
    if text:
        print(text)
    doc = {
        "backend": args.backend,
        "culverts": args.culverts,
        "inspections_per_culvert": args.inspections,
        "repeats": args.repeats,
        "routes": {k: {q: round(v, 1) for q, v in r.items()} for k, r in out.items()},
    }
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
