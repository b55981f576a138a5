"""The archive server killed (SIGKILL) at seeded random points of a push and of its import:
after each kill the server is started again and the same push is run to the end; it must then
complete, the archive hold exactly one inspection of the run with every file the run lists,
and ``archive check`` find it consistent (no half inspection, no missing or damaged blob, the
review sums right). The server is a real ``culvert-vision archive serve`` process on
127.0.0.1; SQLite and PostgreSQL."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from culvert_vision.archive import models as m
from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import init_archive, open_archive
from culvert_vision.archive.push import PushFailed, build_manifest, push_run
from culvert_vision.archive.services.accounts import create_token
from culvert_vision.archive.testing import archive_server, free_port
from synthetic_runs import write_synthetic_run

#: kill points per database, seeded so a failure reproduces: 5 in the suite (its time), 10 and
#: more with the variable (2 x 10, the issue's 20, passed when this landed)
POINTS = int(os.environ.get("CULVERT_VISION_FAULT_POINTS", "5"))
SEED = 2024


@pytest.fixture(scope="module")
def run_dirs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """One small run per kill point (each push is a new inspection)."""
    root = tmp_path_factory.mktemp("faults")
    return [
        write_synthetic_run(
            root / f"spot-run-{k}",
            seed=100 + k,
            n_defects=3,
            length_m=10.0,
            frame_size=(160, 90),
            closeup_size=(153, 128),
        )
        for k in range(POINTS)
    ]


class KillAt:
    """An httpx event hook that SIGKILLs the server when the push sends its ``at``-th request
    (before it leaves), or, for the import request, ``delay_s`` after it left."""

    def __init__(self, proc: subprocess.Popen[bytes], at: int, delay_s: float) -> None:
        self.proc, self.at, self.delay_s = proc, at, delay_s
        self.n = 0
        self.killed = threading.Event()
        self.timer: threading.Timer | None = None

    def __call__(self, request: httpx.Request) -> None:
        self.n += 1
        if self.killed.is_set():
            return
        if request.url.path.endswith("/commit"):  # the import: kill while it runs
            self.timer = threading.Timer(self.delay_s, self._kill)
            self.timer.start()
        elif self.n == self.at:
            self._kill()

    def settle(self) -> bool:
        """Whether the server was killed, once the import's timer (if any) has fired."""
        if self.timer is not None:
            self.timer.join(timeout=10.0)
        return self.killed.is_set()

    def _kill(self) -> None:
        if not self.killed.is_set():
            self.killed.set()
            os.kill(self.proc.pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_server_killed_at_random_points_of_push_and_import_loses_nothing(
    db_url: str, run_dirs: list[Path], tmp_path: Path
) -> None:
    a = init_archive(db_url, tmp_path / "store")
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 10.0, "diameter_m": 1.2})
        )
        _, token = create_token(s, "spot-07")
    a.dispose()
    rng = np.random.default_rng(SEED)
    port = free_port()
    outcomes: list[str] = []
    n_files = 0
    # One server at a time: the one started after a kill is the next point's victim.
    server = archive_server(db_url, port)
    proc = server.__enter__()
    try:
        for k, run_dir in enumerate(run_dirs):
            per_run = len(build_manifest(run_dir, "synthetic")["files"])
            n_files += per_run
            # a kill at one of the push's requests (manifest, files, import) or inside the import
            hook = KillAt(proc, int(rng.integers(1, per_run + 3)), float(rng.uniform(0.0, 0.6)))
            outcomes.append(_push_once(run_dir, port, token, hook))
            if hook.settle():  # started again (else the same server): the push runs to its end
                server.__exit__(None, None, None)
                server = archive_server(db_url, port)
                proc = server.__enter__()
            res = push_run(run_dir, f"http://127.0.0.1:{port}", token, culvert="synthetic")
            assert res.inspection_id is not None
            _assert_whole(db_url, k + 1, n_files)
    finally:
        server.__exit__(None, None, None)
    assert "cut" in outcomes, outcomes  # the seeds must hit the push, not only its end


def _push_once(run_dir: Path, port: int, token: str, hook: KillAt) -> str:
    """The push the server is killed in: 'cut' (it failed), 'acknowledged' (it finished
    before the kill) or 'done, then killed'."""
    client = httpx.Client(
        base_url=f"http://127.0.0.1:{port}", timeout=30.0, event_hooks={"request": [hook]}
    )
    try:
        push_run(run_dir, "", token, culvert="synthetic", client=client, attempts=1)
        return "acknowledged" if not hook.killed.is_set() else "done, then killed"
    except PushFailed:
        return "cut"
    finally:
        client.close()


def _assert_whole(db_url: str, n_inspections: int, n_files: int) -> None:
    a = open_archive(db_url)
    try:
        with a.session() as s:
            assert s.scalar(select(func.count()).select_from(m.Inspection)) == n_inspections
            assert s.scalar(select(func.count()).select_from(m.InspectionFile)) == n_files
        rep = check_archive(a)
        assert rep.ok, rep.problems
    finally:
        a.dispose()


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def test_two_worker_processes_take_concurrent_pushes_of_one_run_and_of_others(
    db_url: str, run_dirs: list[Path], tmp_path: Path
) -> None:
    """``archive serve --workers 2``: robots pushing the same run and different runs at once
    get one inspection per run, and the archive is consistent."""
    a = init_archive(db_url, tmp_path / "store")
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 10.0, "diameter_m": 1.2})
        )
        _, token = create_token(s, "spot-08")
    a.dispose()
    port = free_port()
    pushes = [run_dirs[0], run_dirs[0], run_dirs[1], run_dirs[2]]  # one run twice at once
    results: list[object] = [None] * len(pushes)

    def push(k: int) -> None:
        try:
            results[k] = push_run(pushes[k], f"http://127.0.0.1:{port}", token, culvert="synthetic")
        except Exception as exc:  # reported below, with the others
            results[k] = exc

    with archive_server(db_url, port, "--workers", "2") as proc:
        assert len(_children(proc.pid)) >= 2
        threads = [threading.Thread(target=push, args=(k,)) for k in range(len(pushes))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=180)
    for r in results:
        assert not isinstance(r, Exception) and r is not None, results
    ids = [r.inspection_id for r in results]  # type: ignore[attr-defined]
    assert ids[0] == ids[1] and len(set(ids)) == 3
    n_files = sum(len(build_manifest(p, "synthetic")["files"]) for p in run_dirs[:3])
    _assert_whole(db_url, 3, n_files)
