"""``culvert-vision archive push RUN_DIR --server URL``: the robot's upload of a run folder
after a mission, resumable and verified by hashes.

1. The client sends the manifest (every file's path, size and sha256, the importer's own scan
   of the run folder) with the culvert's id; the server answers which files it is missing.
2. The client uploads those, one request each, streamed; the server checks each against its
   size and sha256 (and its type by content) before keeping it.
3. The client asks the server to import; the server verifies every file again through the
   importer, which names the run by the same manifest sha256.

A push that is interrupted (network, power, Ctrl-C) and started again sends only what had not
arrived: whole files that had not, and of a file cut mid-way only the rest (the server keeps
the bytes that arrived and says how many; the client sends from there with a
``Content-Range``). Transient network failures are retried within one push. The robot's
token comes from $CULVERT_VISION_ARCHIVE_TOKEN, never the command line, and is never printed.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from culvert_vision.archive.errors import ArchiveError

TOKEN_ENV = "CULVERT_VISION_ARCHIVE_TOKEN"
CHUNK = 1 << 20


class PushFailed(ArchiveError):
    """The server refused the push or could not be reached; the message says why."""


def token_from_env() -> str:
    token = os.environ.get(TOKEN_ENV, "").strip()
    if not token:
        raise PushFailed(
            f"no robot token: set ${TOKEN_ENV} to the token an admin made with "
            "`culvert-vision archive token add ROBOT` (it is never passed on the command line)"
        )
    return token


@dataclass
class PushResult:
    push_id: str
    mission_id: str | None
    culvert_id: str
    inspection_id: int | None
    created: bool
    files: int
    uploaded: list[str] = field(default_factory=list)
    already_there: list[str] = field(default_factory=list)
    #: file bytes handed to the connection (a cut upload's too)
    bytes_sent: int = 0
    #: files sent from a byte the server already had: path -> that byte
    resumed: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def culvert_of_run(run_dir: Path) -> str | None:
    """The run's scene (findings.json, else mission.json): the culvert's usual id."""
    for name in ("findings.json", "mission.json"):
        p = run_dir / name
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        if isinstance(doc, dict) and isinstance(doc.get("scene"), str) and doc["scene"]:
            return str(doc["scene"])
    return None


def check_server_url(server: str) -> str:
    """The archive's base URL, refused unless it is ``http(s)://host[:port]``."""
    from urllib.parse import urlsplit

    u = urlsplit(server.strip())
    if u.scheme not in ("http", "https") or not u.hostname:
        raise PushFailed(
            f"--server {server!r}: give the archive's URL with its scheme, e.g. "
            f"http://{server.strip() or 'host:8000'} (or https://...)"
        )
    return server.strip().rstrip("/")


def build_manifest(run_dir: str | Path, culvert: str | None) -> dict[str, Any]:
    """The manifest of a run folder (the importer's scan: the same files and hashes), refused
    when the folder is no run folder or is damaged (``runfolder.integrity``)."""
    from culvert_vision.archive.importer import scan_run
    from culvert_vision.runfolder import FINDINGS_JSON, JOURNAL, check_run_folder

    scan = scan_run(run_dir)
    have = {f.path: f.sha256 for f in scan.files}
    lacking = [n for n in (FINDINGS_JSON, JOURNAL) if n not in have]
    if lacking:
        raise PushFailed(
            f"{scan.root}: not a run folder ({' and '.join(lacking)} missing): push a folder "
            "that `culvert-vision inspect` wrote, runs/<mission-id>/"
        )
    state = check_run_folder(scan.root, have)
    if not state.ok:
        raise PushFailed(f"not pushed: {state.message()}")
    cid = culvert or culvert_of_run(scan.root)
    if not cid:
        raise PushFailed(
            f"{scan.root}: the run names no scene; pass --culvert ID (the culvert's id in the "
            "archive)"
        )
    return {
        "run_name": scan.root.name,
        "culvert_id": cid,
        "files": [{"path": f.path, "size": f.size_bytes, "sha256": f.sha256} for f in scan.files],
    }


def _detail(resp: Any) -> str:
    try:
        d = resp.json()
        if isinstance(d, dict) and "detail" in d:
            return str(d["detail"])
    except ValueError:
        pass
    return (resp.text or "")[:300]


class _AskAgain(PushFailed):
    """An answer that means the push's state moved under it (another robot pushing the same
    run: a file being received on another connection, the push imported and its staging gone):
    ask the server again what is missing, as after a dropped connection."""


def _check(resp: Any, what: str) -> dict[str, Any]:
    # 503: the server's database went away mid-request (rolled back): ask again, as here
    if resp.status_code in (409, 503) or (resp.status_code == 404 and "no push" in _detail(resp)):
        raise _AskAgain(f"{what}: the server answered {resp.status_code}: {_detail(resp)}")
    if resp.status_code == 401:
        raise PushFailed(
            f"{what}: the server refused the token ({_detail(resp)}); check "
            f"${TOKEN_ENV} or ask an admin for a new one"
        )
    if resp.status_code >= 400:
        raise PushFailed(f"{what}: the server answered {resp.status_code}: {_detail(resp)}")
    out: dict[str, Any] = resp.json()
    return out


def _file_chunks(
    path: Path, size: int, sha256: str, start: int = 0, sent: list[int] | None = None
) -> Iterator[bytes]:
    """The file's bytes from ``start`` (those before are read for the hash only); a file
    that changed since the manifest fails here, not later. ``sent[0]`` counts what went."""
    h = hashlib.sha256()
    n = 0
    with path.open("rb") as fh:
        while chunk := fh.read(CHUNK):
            h.update(chunk)
            skip = max(0, min(len(chunk), start - n))
            n += len(chunk)
            if skip < len(chunk):
                if sent is not None:
                    sent[0] += len(chunk) - skip
                yield chunk[skip:]
    if n != size or h.hexdigest() != sha256:
        raise PushFailed(f"{path} changed while it was being pushed; push again")


def _put_file(
    c: Any,
    url: str,
    path: Path,
    size: int,
    sha256: str,
    start: int,
    headers: dict[str, str],
    sent: list[int],
) -> Any:
    """One PUT of a file from byte ``start`` (all of it from 0)."""
    h = {
        **headers,
        "Content-Length": str(size - start),
        "Content-Type": "application/octet-stream",
    }
    if start:
        h["Content-Range"] = f"bytes {start}-{size - 1}/{size}"
    return c.put(url, content=_file_chunks(path, size, sha256, start, sent), headers=h)


def push_run(
    run_dir: str | Path,
    server: str,
    token: str | None,
    *,
    culvert: str | None = None,
    client: Any = None,
    attempts: int = 4,
    backoff_s: float = 1.0,
    timeout_s: float = 120.0,
) -> PushResult:
    """Push a run folder (module docstring). ``client``: an ``httpx.Client`` to use (tests
    pass one over the ASGI app); transport errors are retried ``attempts`` times in all,
    each retry asking the server again what is missing. ``token`` None: read from
    $CULVERT_VISION_ARCHIVE_TOKEN once the URL and the run folder have passed their checks."""
    import httpx

    root = Path(run_dir)
    server = check_server_url(server) if client is None else server
    manifest = build_manifest(root, culvert)
    token = token_from_env() if token is None else token
    sizes = {f["path"]: (f["size"], f["sha256"]) for f in manifest["files"]}
    own = client is None
    c = client or httpx.Client(base_url=server, timeout=timeout_s)
    headers = {"Authorization": f"Bearer {token}"}
    result = PushResult("", None, manifest["culvert_id"], None, False, len(sizes))
    uploaded: set[str] = set()
    try:
        for attempt in range(attempts):
            try:
                ans = _check(c.post("/api/push", json=manifest, headers=headers), "manifest")
                result.push_id = ans["push_id"]
                if attempt == 0:
                    result.already_there = list(ans["present"])
                if ans.get("imported"):
                    result.inspection_id = ans["inspection_id"]
                    result.mission_id = ans.get("mission_id")
                    break
                partial = ans.get("partial") or {}
                for path in ans["missing"]:
                    size, sha = sizes[path]
                    url = f"/api/push/{result.push_id}/files/{quote(path, safe='/')}"
                    start = int(partial.get(path, 0))
                    if 0 < start < size:
                        result.resumed[path] = start
                    else:
                        start = 0
                    sent = [0]
                    try:
                        r = _put_file(c, url, root / path, size, sha, start, headers, sent)
                        if r.status_code == 416:  # the server holds another count: ask it
                            start = int(_check(c.get(url, headers=headers), path)["received"])
                            result.resumed[path] = start
                            r = _put_file(c, url, root / path, size, sha, start, headers, sent)
                        _check(r, path)
                    finally:
                        result.bytes_sent += sent[0]
                    uploaded.add(path)
                done = _check(
                    c.post(f"/api/push/{result.push_id}/commit", headers=headers), "import"
                )
                result.inspection_id = done["inspection_id"]
                result.created = bool(done["created"])
                result.mission_id = done.get("mission_id")
                result.notes = list(done.get("notes") or [])
                break
            except _AskAgain:
                if attempt == attempts - 1:
                    raise
                time.sleep(backoff_s * 2**attempt)
            except httpx.TransportError as exc:
                if attempt == attempts - 1:
                    raise PushFailed(
                        f"cannot reach {server} ({type(exc).__name__}: {exc}); what arrived is "
                        "kept there: push again to send the rest"
                    ) from None
                time.sleep(backoff_s * 2**attempt)
    finally:
        if own:
            c.close()
    result.uploaded = sorted(uploaded)
    return result
