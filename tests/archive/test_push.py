"""``archive push``: a run folder arrives verified by its hashes and is imported; a push that
was cut off resumes without sending again what arrived; uploads are size-limited and
type-checked; only robot tokens push; the CLI reads the token from the environment and never
prints it. One test over a real socket (uvicorn on 127.0.0.1)."""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from typer.testing import CliRunner
from web_helpers import PASSWORDS, client_for, real_server

from culvert_vision.archive import models as m
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.push import TOKEN_ENV, PushFailed, build_manifest, push_run
from culvert_vision.archive.services.accounts import create_token, create_user, revoke_token
from culvert_vision.archive.services.staging import Limits
from culvert_vision.archive.web.app import WebConfig, create_app
from culvert_vision.cli.main import build_app
from synthetic_runs import write_synthetic_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_run(
        tmp_path_factory.mktemp("push") / "spot-run-1",
        seed=21,
        n_defects=4,
        length_m=15.0,
        frame_size=(320, 180),
        closeup_size=(306, 256),
        closeups_per_finding=2,
    )


@pytest.fixture
def archive(tmp_path: Path) -> Iterator[tuple[Archive, str]]:
    a = init_archive(f"sqlite:///{tmp_path / 'archive.db'}")
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 15.0, "diameter_m": 1.2})
        )
        create_user(s, "admin", PASSWORDS["admin"], "admin")
        _, token = create_token(s, "spot-01")
    yield a, token
    a.dispose()


def _inspections(a: Archive) -> int:
    with a.session() as s:
        return int(s.scalar(select(func.count()).select_from(m.Inspection)) or 0)


class CutAfter(TestClient):
    """A client whose connection drops after ``n`` file uploads (the robot lost its link)."""

    def __init__(self, app: Any, n: int) -> None:
        super().__init__(app, base_url="https://testserver")
        self.left = n

    def put(self, *args: Any, **kwargs: Any) -> Any:  # type: ignore[override]
        if self.left == 0:
            raise httpx.ConnectError("link lost")
        self.left -= 1
        return super().put(*args, **kwargs)


def test_interrupted_push_resumes_without_resending(
    archive: tuple[Archive, str], run_dir: Path
) -> None:
    a, token = archive
    app = create_app(a)
    n_files = len(build_manifest(run_dir, "synthetic")["files"])
    with pytest.raises(PushFailed, match="push again"):
        push_run(run_dir, "", token, culvert="synthetic", client=CutAfter(app, 3), attempts=1)
    assert _inspections(a) == 0
    res = push_run(run_dir, "", token, culvert="synthetic", client=client_for(app))
    # the 3 files that arrived (and any file of the same content, which arrived with them)
    assert len(res.already_there) >= 3
    assert len(res.already_there) + len(res.uploaded) == n_files
    assert not set(res.already_there) & set(res.uploaded)
    assert res.created and res.inspection_id is not None and _inspections(a) == 1
    # what was imported is the run, byte for byte (the importer's manifest sha256)
    with a.session() as s:
        insp = s.get(m.Inspection, res.inspection_id)
        assert insp is not None and insp.manifest_sha256 == res.push_id
        assert insp.imported_by is None
    assert not (a.store_root / "incoming" / res.push_id).exists()  # staging cleared
    again = push_run(run_dir, "", token, culvert="synthetic", client=client_for(app))
    assert again.uploaded == [] and again.inspection_id == res.inspection_id
    assert _inspections(a) == 1


def test_retries_within_one_push(archive: tuple[Archive, str], run_dir: Path) -> None:
    a, token = archive
    client = CutAfter(create_app(a), 2)

    def heal(*_: Any) -> None:
        client.left = -1  # the link comes back

    import culvert_vision.archive.push as push_mod

    orig = push_mod.time.sleep
    push_mod.time.sleep = heal  # type: ignore[assignment]
    try:
        res = push_run(run_dir, "", token, culvert="synthetic", client=client, attempts=3)
    finally:
        push_mod.time.sleep = orig
    assert res.created and _inspections(a) == 1


def _start(c: TestClient, token: str, files: list[dict[str, Any]]) -> dict[str, Any]:
    r = c.post(
        "/api/push",
        json={"run_name": "r1", "culvert_id": "synthetic", "files": files},
        headers={"Authorization": f"Bearer {token}"},
    )
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_uploads_are_verified_size_limited_and_type_checked(
    archive: tuple[Archive, str], tmp_path: Path
) -> None:
    a, token = archive
    c = TestClient(
        create_app(a, WebConfig(limits=Limits(max_file_bytes=4096))), base_url="https://testserver"
    )
    auth = {"Authorization": f"Bearer {token}"}
    png = b"\x89PNG\r\n\x1a\n" + b"\0" * 100
    text = b"not an image at all, but called one"
    findings = json.dumps({"findings": []}).encode()

    def entry(path: str, data: bytes) -> dict[str, Any]:
        return {"path": path, "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}

    ans = _start(
        c,
        token,
        [
            entry("findings.json", findings),
            entry("frames/W00.png", png),
            entry("frames/W01.png", text),
        ],
    )
    pid = ans["push_id"]
    assert sorted(ans["missing"]) == ["findings.json", "frames/W00.png", "frames/W01.png"]
    # bytes that do not match the manifest's hash are refused and not kept
    r = c.put(f"/api/push/{pid}/files/frames/W00.png", content=png[:-1] + b"\1", headers=auth)
    assert r.status_code == 422 and "sha256" in r.json()["detail"]
    # a text file named .png is refused by its content
    r = c.put(f"/api/push/{pid}/files/frames/W01.png", content=text, headers=auth)
    assert r.status_code == 415
    # more bytes than the manifest says
    r = c.put(f"/api/push/{pid}/files/frames/W00.png", content=png + b"x", headers=auth)
    assert r.status_code == 413
    ok = c.put(f"/api/push/{pid}/files/frames/W00.png", content=png, headers=auth)
    assert ok.status_code == 200 and ok.json()["verified"]
    again = _start(
        c,
        token,
        [
            entry("findings.json", findings),
            entry("frames/W00.png", png),
            entry("frames/W01.png", text),
        ],
    )
    assert again["present"] == ["frames/W00.png"]
    # a file not in the manifest; the commit before everything arrived
    assert (
        c.put(f"/api/push/{pid}/files/frames/X.png", content=png, headers=auth).status_code == 404
    )
    assert c.post(f"/api/push/{pid}/commit", headers=auth).status_code == 409
    # manifests: over the size limit, paths out of the run, unknown types, bad hashes
    big = {"path": "frames/big.png", "size": 5000, "sha256": "0" * 64}
    for bad, status in (
        ([entry("findings.json", findings), big], 413),
        ([entry("findings.json", findings), entry("../evil.json", findings)], 422),
        ([entry("findings.json", findings), entry("/etc/passwd.json", findings)], 422),
        ([entry("findings.json", findings), entry("frames/x.exe", png)], 422),
        ([entry("findings.json", findings), {"path": "a.json", "size": 1, "sha256": "zz"}], 422),
        ([entry("frames/W00.png", png)], 422),  # no findings.json
    ):
        r = c.post(
            "/api/push",
            json={"run_name": "r1", "culvert_id": "synthetic", "files": bad},
            headers=auth,
        )
        assert r.status_code == status, (bad, r.text)
    r = c.post(
        "/api/push",
        json={
            "run_name": "r1",
            "culvert_id": "nowhere",
            "files": [entry("findings.json", findings)],
        },
        headers=auth,
    )
    assert r.status_code == 404 and "archive culvert add" in r.json()["detail"]
    assert not list((a.store_root / "incoming").rglob("*.exe"))


def test_only_live_robot_tokens_push(archive: tuple[Archive, str], run_dir: Path) -> None:
    a, token = archive
    app = create_app(a)
    with pytest.raises(PushFailed, match="refused the token"):
        push_run(run_dir, "", "cvr_not-a-token", culvert="synthetic", client=client_for(app))
    with a.session() as s:
        tid = s.scalar(select(m.ApiToken.id))
        assert tid is not None
        revoke_token(s, tid)
    with pytest.raises(PushFailed, match="refused the token"):
        push_run(run_dir, "", token, culvert="synthetic", client=client_for(app))
    assert _inspections(a) == 0


def test_cli_push_over_a_real_socket(
    archive: tuple[Archive, str], run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    a, token = archive
    run = shutil.copytree(run_dir, tmp_path / "spot-run-1")
    cli = build_app()
    with real_server(create_app(a)) as url:
        monkeypatch.delenv(TOKEN_ENV, raising=False)
        res = CliRunner().invoke(
            cli, ["archive", "push", str(run), "--server", url, "--culvert", "synthetic"]
        )
        assert res.exit_code == 2 and TOKEN_ENV in res.output
        monkeypatch.setenv(TOKEN_ENV, token)
        res = CliRunner().invoke(
            cli, ["archive", "push", str(run), "--server", url, "--culvert", "synthetic", "--json"]
        )
        assert res.exit_code == 0, res.output
        out = json.loads(res.output)
        assert out["created"] and out["inspection_id"] == 1
        assert token not in res.output
        # the pushed inspection is on the pages, over the same socket, for a signed-in user
        with httpx.Client(base_url=url) as h:
            assert h.get("/api/culverts").status_code == 401
            assert (
                h.get(f"/inspections/{out['inspection_id']}", follow_redirects=False).status_code
                == 303
            )
    assert _inspections(a) == 1


# -- resuming within a file ---------------------------------------------------------------------
class CutMidFile(httpx.BaseTransport):
    """A real connection whose first upload of ``path`` is cut after ``cut_at`` bytes: the
    bytes go out, the server is given time to write them (its status says so), then the link
    drops (``httpx.WriteError``), as when the robot loses its radio mid-file."""

    def __init__(self, url: str, token: str, path: str, cut_at: int) -> None:
        self.inner = httpx.HTTPTransport()
        self.url, self.token, self.path, self.cut_at = url, token, path, cut_at
        self.cut = False

    def _wait_for_server(self, status_url: str) -> None:
        with httpx.Client(base_url=self.url) as h:
            for _ in range(200):
                got = h.get(status_url, headers={"Authorization": f"Bearer {self.token}"})
                if got.json()["received"] >= self.cut_at:
                    return
                time.sleep(0.02)
        raise AssertionError("the server never held the bytes sent before the cut")

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        if request.method == "PUT" and request.url.path.endswith("/" + self.path) and not self.cut:
            self.cut = True
            body, status_url = request.stream, request.url.path

            def cut_stream() -> Iterator[bytes]:
                n = 0
                for chunk in body:  # type: ignore[union-attr]
                    take = chunk[: self.cut_at - n]
                    n += len(take)
                    if take:
                        yield take
                    if n >= self.cut_at:
                        self._wait_for_server(status_url)
                        raise httpx.WriteError("link lost mid-file")

            request.stream = _Iter(cut_stream())
        return self.inner.handle_request(request)

    def close(self) -> None:
        self.inner.close()


class _Iter(httpx.SyncByteStream):
    def __init__(self, it: Iterator[bytes]) -> None:
        self.it = it

    def __iter__(self) -> Iterator[bytes]:
        return self.it


def _record(a: Archive, inspection_id: int) -> dict[str, Any]:
    """What an inspection is, byte for byte: its files, blobs and findings."""
    with a.session() as s:
        insp = s.get(m.Inspection, inspection_id)
        assert insp is not None
        return {
            "manifest": insp.manifest_sha256,
            "files": [(f.path, f.sha256, f.size_bytes) for f in insp.files],
            "blobs": sorted(
                (f.blob.sha256, f.blob.encoding, f.blob.stored_bytes) for f in insp.files
            ),
            "findings": [f.data for f in insp.findings],
            "frames": [(f.path, f.sha256) for f in insp.frames],
            "closeups": [(c.path, c.sha256) for c in insp.closeups],
        }


def test_push_cut_mid_file_resumes_with_only_the_rest(
    archive: tuple[Archive, str], run_dir: Path, tmp_path: Path
) -> None:
    a, token = archive
    files = build_manifest(run_dir, "synthetic")["files"]
    big = max(files, key=lambda f: f["size"])
    cut_at = big["size"] // 3
    assert cut_at > 1000
    auth = {"Authorization": f"Bearer {token}"}
    with real_server(create_app(a)) as url:
        cutting = httpx.Client(base_url=url, transport=CutMidFile(url, token, big["path"], cut_at))
        with pytest.raises(PushFailed, match="push again"):
            push_run(run_dir, url, token, culvert="synthetic", client=cutting, attempts=1)
        cutting.close()
        with httpx.Client(base_url=url) as h:
            ans = h.post("/api/push", json=build_manifest(run_dir, "synthetic"), headers=auth)
            ans = ans.json()
            assert ans["partial"] == {big["path"]: cut_at}  # kept across the drop
            status = h.head(f"/api/push/{ans['push_id']}/files/{big['path']}", headers=auth)
            assert status.headers["Upload-Offset"] == str(cut_at)
        missing = [f for f in files if f["path"] in ans["missing"]]
        res = push_run(run_dir, url, token, culvert="synthetic")
    assert res.created and res.resumed == {big["path"]: cut_at}
    # only the rest of the cut file went again, and the files that had not arrived
    assert res.bytes_sent == sum(f["size"] for f in missing) - cut_at
    assert big["path"] in res.uploaded
    # the same inspection as one pushed in one go into another archive
    b = init_archive(f"sqlite:///{tmp_path / 'other.db'}")
    try:
        with b.session() as s:
            add_culvert(
                s,
                parse_spec({"id": "synthetic", "name": "S", "length_m": 15.0, "diameter_m": 1.2}),
            )
            _, tok_b = create_token(s, "spot-02")
        once = push_run(run_dir, "", tok_b, culvert="synthetic", client=client_for(create_app(b)))
        assert once.bytes_sent == sum(f["size"] for f in files) and not once.resumed
        assert res.inspection_id is not None and once.inspection_id is not None
        assert _record(a, res.inspection_id) == _record(b, once.inspection_id)
    finally:
        b.dispose()
    assert not (a.store_root / "incoming" / res.push_id).exists()


def test_content_range_pieces_offsets_and_a_bad_partial(
    archive: tuple[Archive, str], tmp_path: Path
) -> None:
    a, token = archive
    c = TestClient(create_app(a), base_url="https://testserver")
    auth = {"Authorization": f"Bearer {token}"}
    rng = np.random.default_rng(5)
    png = b"\x89PNG\r\n\x1a\n" + rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    other = b"\x89PNG\r\n\x1a\n" + rng.integers(0, 256, 3000, dtype=np.uint8).tobytes()
    findings = json.dumps({"findings": []}).encode()

    def entry(path: str, data: bytes) -> dict[str, Any]:
        return {"path": path, "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}

    ans = _start(
        c,
        token,
        [
            entry("findings.json", findings),
            entry("frames/W00.png", png),
            entry("frames/W01.png", other),
        ],
    )
    pid = ans["push_id"]
    url = f"/api/push/{pid}/files/frames/W00.png"
    # a first piece (the connection gave out after 1000 bytes): kept, not yet verified
    r = c.put(url, content=png[:1000], headers=auth)
    assert r.status_code == 200 and r.json() == {
        "path": "frames/W00.png",
        "sha256": entry("x", png)["sha256"],
        "received": 1000,
        "verified": False,
    }
    assert c.get(url, headers=auth).json()["received"] == 1000
    assert _start(
        c,
        token,
        [
            entry("findings.json", findings),
            entry("frames/W00.png", png),
            entry("frames/W01.png", other),
        ],
    )["partial"] == {"frames/W00.png": 1000}
    size = len(png)
    # a resumed piece must start where the server is
    r = c.put(
        url, content=png[500:], headers={**auth, "Content-Range": f"bytes 500-{size - 1}/{size}"}
    )
    assert r.status_code == 416 and "has 1000 bytes" in r.json()["detail"]
    for bad, status in ((f"bytes 1000-{size}/{size + 1}", 416), ("bytes=1000-", 400)):
        r = c.put(url, content=png[1000:], headers={**auth, "Content-Range": bad})
        assert r.status_code == status, bad
    assert c.get(url, headers=auth).json()["received"] == 1000  # refusals keep the partial
    r = c.put(
        url, content=png[1000:], headers={**auth, "Content-Range": f"bytes 1000-{size - 1}/{size}"}
    )
    assert r.status_code == 200 and r.json()["verified"]
    assert c.get(url, headers=auth).json() == {
        "path": "frames/W00.png",
        "size": size,
        "received": size,
        "complete": True,
    }
    # a partial whose rest does not fit its hash is discarded, with an error saying so
    url1 = f"/api/push/{pid}/files/frames/W01.png"
    assert c.put(url1, content=other[:2000], headers=auth).json()["received"] == 2000
    r = c.put(
        url1,
        content=b"\0" * (size - 2000),
        headers={**auth, "Content-Range": f"bytes 2000-{size - 1}/{size}"},
    )
    assert r.status_code == 422 and "partial upload was discarded" in r.json()["detail"]
    assert c.get(url1, headers=auth).json()["received"] == 0
    assert not list((a.store_root / "incoming" / pid / "partial").iterdir())
    # a whole PUT (no Content-Range) starts over whatever was there
    assert c.put(url1, content=other[:10], headers=auth).json()["received"] == 10
    assert c.put(url1, content=other, headers=auth).json()["verified"]
    # pushes nobody touched for longer than the limit are swept
    from culvert_vision.archive.services.staging import Staging

    staging = Staging(a.store_root / "incoming")
    assert staging.sweep(3600.0) == []
    assert staging.sweep(3600.0, now=time.time() + 7200.0, dry_run=True) == [f"incoming/{pid}"]
    assert (a.store_root / "incoming" / pid).exists()
    assert staging.sweep(3600.0, now=time.time() + 7200.0) == [f"incoming/{pid}"]
    assert not (a.store_root / "incoming" / pid).exists()
