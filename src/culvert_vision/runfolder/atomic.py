"""Files in a run folder are whole or absent: written under a temporary name, fsync'd and
renamed (and the folder fsync'd), never rewritten in place. And their sha256, the one helper."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from culvert_vision.runfolder.codec import encode
from culvert_vision.runfolder.layout import ORPHANS_DIR


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> str:
    """Write ``data`` to ``path`` via a temporary name, fsync and rename; return its sha256."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return sha256_bytes(data)


def atomic_write_text(path: Path, text: str) -> str:
    return atomic_write_bytes(path, text.encode("utf-8"))


def json_bytes(obj: Any) -> bytes:
    """A record, dict or list as indented JSON (records encoded; NaN has no JSON form)."""
    return (json.dumps(encode(obj), indent=2, allow_nan=False) + "\n").encode()


def atomic_write_json(path: Path, obj: Any) -> str:
    return atomic_write_bytes(path, json_bytes(obj))


def write_new(path: Path, data: bytes) -> str:
    """Write a file that must not exist yet; an orphan of a killed attempt (never journaled)
    is moved aside to ``orphans/`` first, so no file is rewritten in place."""
    if path.exists():
        orphans = path.parent / ORPHANS_DIR
        orphans.mkdir(exist_ok=True)
        n = 1
        while (orphans / f"{path.stem}.{n}{path.suffix}").exists():
            n += 1
        os.replace(path, orphans / f"{path.stem}.{n}{path.suffix}")
    return atomic_write_bytes(path, data)


def set_aside(path: Path, label: str) -> Path | None:
    """Move an existing ``name.ext`` to the first free ``name.<label>-N.ext`` beside it (an
    earlier attempt's file is kept under its own name, never overwritten)."""
    if not path.exists():
        return None
    n = 1
    while (target := path.with_name(f"{path.stem}.{label}-{n}{path.suffix}")).exists():
        n += 1
    os.replace(path, target)
    return target
