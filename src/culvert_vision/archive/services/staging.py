"""The server side of ``archive push``: a manifest in, what is missing out, files verified by
their sha256 as they arrive, then the import.

A push is named by the run's manifest sha256 (the importer's identity of a run: sha256 over
its sorted ``path<TAB>sha256`` lines), so the same run pushed again, after an interruption or
by another robot, finds the files that already arrived. Files are staged under
``<store>/incoming/<push id>/<run name>/``: each is streamed to a partial upload, checked
against the manifest's size and sha256 and its type (by content, not only by name), and only
then renamed into place, so a staged file is always a verified one.

Resuming within a file: the partial upload of each (push, file sha256) is kept at
``<push id>/partial/<sha256>`` with the bytes received so far, also when the connection drops
mid-file. The client asks how many arrived (the manifest's answer, or ``GET``/``HEAD`` on the
file: ``received``, header ``Upload-Offset``) and sends the rest with ``Content-Range: bytes
START-END/SIZE``; START must be what the server holds (else 416, naming it). When the last
byte is in, the whole file is checked as above; a partial that fails its sha256 is discarded
with an error that says so. Pushes untouched for longer than an age limit are swept
(:meth:`Staging.sweep`, at every manifest and by ``archive gc``).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.importer import manifest_sha256
from culvert_vision.runfolder.layout import FINDINGS_JSON, RUN_FILE_SUFFIXES

SHA_RE = re.compile(r"^[0-9a-f]{64}$")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,199}$")
#: What a run folder holds, by extension (``runfolder``'s layout, the one list of what the
#: project writes there); anything else is refused at the manifest.
ALLOWED_SUFFIXES = RUN_FILE_SUFFIXES
_MAGIC = {
    ".png": (b"\x89PNG\r\n\x1a\n",),
    ".jpg": (b"\xff\xd8\xff",),
    ".jpeg": (b"\xff\xd8\xff",),
    ".npy": (b"\x93NUMPY",),
    ".npz": (b"PK\x03\x04", b"PK\x05\x06"),
}


class PushError(ArchiveError):
    """A push was refused; ``status`` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int = 422) -> None:
        super().__init__(message)
        self.status = status


#: errno values that mean the store's filesystem has no room left (507 Insufficient Storage)
_NO_SPACE = frozenset({errno.ENOSPC, errno.EDQUOT})


def no_space(exc: OSError, doing: str) -> PushError | None:
    """The 507 a full disk answers with (None for any other OSError): it names the cause and
    what to do, and the caller keeps nothing half-written."""
    if exc.errno not in _NO_SPACE:
        return None
    return PushError(
        f"the archive server's disk is full ({os.strerror(exc.errno or 0)}) while {doing}: "
        "nothing of it was kept; free space on the archive's store, then push again",
        507,
    )


@dataclass(frozen=True)
class Limits:
    max_file_bytes: int = 256 * 1024 * 1024
    max_push_bytes: int = 8 * 1024 * 1024 * 1024
    max_files: int = 50_000
    #: a push (its partial uploads and staged files) untouched this long is swept
    upload_max_age_s: float = 7 * 86400.0


@dataclass(frozen=True)
class ManifestFile:
    path: str
    size: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    run_name: str
    culvert_id: str
    files: tuple[ManifestFile, ...]

    @property
    def push_id(self) -> str:
        """The importer's manifest sha256 of the run."""
        return manifest_sha256((f.path, f.sha256) for f in self.files)

    def by_path(self) -> dict[str, ManifestFile]:
        return {f.path: f for f in self.files}

    def to_json(self) -> dict[str, Any]:
        return {
            "run_name": self.run_name,
            "culvert_id": self.culvert_id,
            "files": [{"path": f.path, "size": f.size, "sha256": f.sha256} for f in self.files],
        }


def check_rel_path(path: Any) -> str:
    """A file's path inside a run folder: relative, '/'-separated, no '..', no hidden part,
    an allowed type."""
    if not isinstance(path, str) or not path or len(path) > 500:
        raise PushError(f"file path {path!r}: give a relative path of 1-500 characters")
    p = PurePosixPath(path)
    if (
        p.is_absolute()
        or "\\" in path
        or "\x00" in path
        or any(part in ("", ".", "..") or part.startswith(".") for part in path.split("/"))
    ):
        raise PushError(f"file path {path!r} must stay inside the run folder (no '..', no '/')")
    if p.suffix.lower() not in ALLOWED_SUFFIXES:
        raise PushError(
            f"file {path!r}: type {p.suffix or '(none)'} is not part of a run folder; allowed: "
            + ", ".join(sorted(ALLOWED_SUFFIXES))
        )
    return path


def parse_manifest(doc: Any, limits: Limits) -> Manifest:
    """A manifest from the client's JSON; every field checked, with a message naming it."""
    if not isinstance(doc, dict):
        raise PushError("the manifest must be a JSON object with run_name, culvert_id, files")
    run_name, culvert = doc.get("run_name"), doc.get("culvert_id")
    if not isinstance(run_name, str) or not NAME_RE.match(run_name):
        raise PushError(f"run_name {run_name!r}: the run folder's name (letters, digits, ._+-)")
    if not isinstance(culvert, str) or not NAME_RE.match(culvert):
        raise PushError(f"culvert_id {culvert!r}: the culvert's id in the archive (culvert-110)")
    files = doc.get("files")
    if not isinstance(files, list) or not files:
        raise PushError("the manifest lists no files")
    if len(files) > limits.max_files:
        raise PushError(f"{len(files)} files: a push holds at most {limits.max_files}", 413)
    out: list[ManifestFile] = []
    seen: set[str] = set()
    total = 0
    for f in files:
        if not isinstance(f, dict):
            raise PushError("each manifest entry is an object with path, size, sha256")
        path = check_rel_path(f.get("path"))
        size, sha = f.get("size"), f.get("sha256")
        if not isinstance(size, int) or isinstance(size, bool) or size < 0:
            raise PushError(f"{path}: size {size!r} must be a whole number of bytes")
        if size > limits.max_file_bytes:
            raise PushError(
                f"{path}: {size} bytes is over the server's limit of {limits.max_file_bytes}", 413
            )
        if not isinstance(sha, str) or not SHA_RE.match(sha):
            raise PushError(f"{path}: sha256 {sha!r} must be 64 lower-case hex digits")
        if path in seen:
            raise PushError(f"{path} is listed twice")
        seen.add(path)
        total += size
        out.append(ManifestFile(path, size, sha))
    if total > limits.max_push_bytes:
        raise PushError(f"{total} bytes in all is over the limit of {limits.max_push_bytes}", 413)
    if FINDINGS_JSON not in seen:
        raise PushError("the manifest has no findings.json: push a run folder")
    return Manifest(run_name, culvert, tuple(sorted(out, key=lambda f: f.path)))


class Staging:
    """The files of pushes in progress, under ``root`` (``<store>/incoming``)."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def folder(self, push_id: str) -> Path:
        if not SHA_RE.match(push_id):
            raise PushError(f"push id {push_id!r} is not a manifest sha256", 404)
        return self.root / push_id

    def open(self, manifest: Manifest) -> Path:
        """Start (or find) the push of ``manifest``; returns its folder."""
        d = self.folder(manifest.push_id)
        (d / manifest.run_name).mkdir(parents=True, exist_ok=True)
        mf = d / "manifest.json"
        if not mf.is_file():
            tmp = d / ".manifest.tmp"
            try:
                tmp.write_text(json.dumps(manifest.to_json()), encoding="utf-8")
            except OSError as exc:
                tmp.unlink(missing_ok=True)
                raise no_space(exc, "starting the push") or exc from None
            tmp.replace(mf)
        return d

    def manifest(self, push_id: str, limits: Limits) -> Manifest:
        mf = self.folder(push_id) / "manifest.json"
        if not mf.is_file():
            raise PushError(f"no push {push_id}: send the manifest first", 404)
        return parse_manifest(json.loads(mf.read_text(encoding="utf-8")), limits)

    def run_dir(self, m: Manifest) -> Path:
        return self.folder(m.push_id) / m.run_name

    def present(self, m: Manifest) -> set[str]:
        """Paths that arrived (and were verified when they did)."""
        root = self.run_dir(m)
        out = set()
        for f in m.files:
            p = root / f.path
            if p.is_file() and p.stat().st_size == f.size:
                out.add(f.path)
        return out

    def discard(self, push_id: str) -> None:
        shutil.rmtree(self.folder(push_id), ignore_errors=True)

    def partial_path(self, m: Manifest, sha256: str) -> Path:
        return self.folder(m.push_id) / "partial" / sha256

    def received(self, m: Manifest, entry: ManifestFile) -> int:
        """Bytes of ``entry`` the server holds: its size once verified, else the partial's."""
        if (self.run_dir(m) / entry.path).is_file():
            return entry.size
        p = self.partial_path(m, entry.sha256)
        return p.stat().st_size if p.is_file() else 0

    def partials(self, m: Manifest) -> dict[str, int]:
        """Missing files of which some bytes arrived: path -> bytes received."""
        present = self.present(m)
        out = {}
        for f in m.files:
            if f.path not in present:
                n = self.received(m, f)
                if n:
                    out[f.path] = n
        return out

    def sweep(
        self, max_age_s: float, *, now: float | None = None, dry_run: bool = False
    ) -> list[str]:
        """Remove pushes nothing touched for ``max_age_s`` (the newest file inside counts);
        returns their folders (``incoming/<push id>``)."""
        now = time.time() if now is None else now
        out: list[str] = []
        if not self.root.is_dir():
            return out
        for d in sorted(self.root.iterdir()):
            if not d.is_dir() or not SHA_RE.match(d.name):
                continue
            try:
                newest = max([d.stat().st_mtime, *(p.stat().st_mtime for p in d.rglob("*"))])
            except FileNotFoundError:  # finished (or swept) meanwhile
                continue
            if now - newest > max_age_s:
                out.append(f"incoming/{d.name}")
                if not dry_run:
                    shutil.rmtree(d, ignore_errors=True)
        return out


def check_content(path: str, head: bytes, data_file: Path) -> None:
    """A file's content against its type: image and array magic numbers, JSON that parses."""
    suffix = PurePosixPath(path).suffix.lower()
    magic = _MAGIC.get(suffix)
    if magic is not None and not any(head.startswith(m) for m in magic):
        raise PushError(f"{path}: the content is not a {suffix[1:].upper()} file", 415)
    if suffix == ".json":
        try:
            json.loads(data_file.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PushError(f"{path}: not valid JSON ({exc})", 415) from None


def parse_content_range(header: str | None, size: int) -> tuple[int, int]:
    """The first and last byte a ``Content-Range: bytes START-END/SIZE`` sends (without one:
    the whole file); SIZE must be the manifest's. A piece may end before the file does."""
    if header is None:
        return 0, size - 1
    m = re.fullmatch(r"bytes (\d+)-(\d+)/(\d+)", header.strip())
    if not m:
        raise PushError(f"Content-Range {header!r}: send 'bytes START-END/SIZE'", 400)
    start, end, total = (int(g) for g in m.groups())
    if total != size or end >= size or start > end:
        raise PushError(
            f"Content-Range {header!r}: this file has {size} bytes: send 'bytes "
            f"START-{size - 1}/{size}' with START the bytes the server has",
            416,
        )
    return start, end


class Receiver:
    """One file being received into its partial upload (kept when the connection drops),
    hashed as it comes, size capped; :meth:`finish` verifies the whole file and moves it into
    place. One connection at a time per partial (a lock on it)."""

    def __init__(
        self, staging: Staging, m: Manifest, path: str, start: int = 0, end: int | None = None
    ) -> None:
        import fcntl

        entry = m.by_path().get(path)
        if entry is None:
            raise PushError(f"{path} is not in this push's manifest", 404)
        self.entry = entry
        self.staging, self.manifest = staging, m
        self.dest = staging.run_dir(m) / path
        self.dest.parent.mkdir(parents=True, exist_ok=True)
        self.partial = staging.partial_path(m, entry.sha256)
        self.partial.parent.mkdir(parents=True, exist_ok=True)
        self.fh = self.partial.open("ab")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.fh.close()
            raise PushError(
                f"{path} is being received on another connection: wait for it, then ask "
                "again how many bytes arrived",
                409,
            ) from None
        have = self.fh.seek(0, os.SEEK_END)
        if start == 0 and have:
            self.fh.truncate(0)  # the whole file again: start over
            have = 0
        if start != have:
            self.fh.close()
            raise PushError(
                f"{path}: the server has {have} bytes of it, not {start}: send from byte {have}",
                416,
            )
        self.h = hashlib.sha256()
        self.head = b""
        with self.partial.open("rb") as old:  # the hash and head of what arrived before
            while chunk := old.read(1 << 20):
                self._note(chunk)
        self.n = have
        self.start = start
        #: bytes this request may bring the file to (its Content-Range's end)
        self.limit = entry.size if end is None else min(entry.size, end + 1)

    def _note(self, chunk: bytes) -> None:
        if len(self.head) < 16:
            self.head += chunk[: 16 - len(self.head)]
        self.h.update(chunk)

    def write(self, chunk: bytes) -> None:
        self.n += len(chunk)
        if self.n > self.limit:
            raise PushError(
                f"{self.entry.path}: more than the {self.entry.size} bytes the manifest says"
                if self.limit == self.entry.size
                else f"{self.entry.path}: more bytes than the Content-Range says",
                413,
            )
        self._note(chunk)
        try:
            self.fh.write(chunk)
            self.fh.flush()  # what arrived is on disk when the link drops
        except OSError as exc:
            raise no_space(exc, f"receiving {self.entry.path}") or exc from None

    def finish(self) -> bool:
        """Verify and move the file into place once complete; False: more bytes to come."""
        try:
            return self._finish()
        except OSError as exc:
            raise no_space(exc, f"storing {self.entry.path}") or exc from None

    def _finish(self) -> bool:
        self.fh.flush()
        os.fsync(self.fh.fileno())
        if self.n < self.entry.size:
            self.fh.close()
            return False
        got = self.h.hexdigest()
        if got != self.entry.sha256:
            raise PushError(
                f"{self.entry.path}: sha256 {got} differs from the manifest's "
                f"{self.entry.sha256}; the partial upload was discarded (the file changed or "
                "was corrupted on the way): push again to send it whole"
            )
        check_content(self.entry.path, self.head, self.partial)
        self.partial.replace(self.dest)
        self.fh.close()
        # the same content at another path of the run arrives with it
        for f in self.manifest.files:
            other = self.staging.run_dir(self.manifest) / f.path
            if f.sha256 == self.entry.sha256 and f.path != self.entry.path and not other.exists():
                other.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(self.dest, other)
        return True

    def keep(self) -> None:
        """The connection dropped: keep what arrived for the resumed upload."""
        if not self.fh.closed:
            self.fh.flush()
            os.fsync(self.fh.fileno())
            self.fh.close()

    def abort(self) -> None:
        """The bytes are wrong (too many, bad hash, wrong type): discard the partial."""
        if not self.fh.closed:
            self.fh.close()
        self.partial.unlink(missing_ok=True)
