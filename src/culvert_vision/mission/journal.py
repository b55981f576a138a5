"""The crash-safe run folder: an append-only, fsync'd journal and files written atomically.

``journal.jsonl`` holds one JSON event a line, each with ``seq``, ``type``, ``t_sim_s`` and
``t_wall``. Controller events carry ``event`` (the record, encoded) and ``event_type`` so that
:func:`read_journal` can fold them again. A line cut short by a kill is detected on reading
(it does not parse) and skipped with a warning; the writer then starts on a fresh line, so
the file stays append-only. Images and JSON files are written under a temporary name,
fsync'd and renamed: a file in a run folder is either whole or absent.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from culvert_vision.mission.controller import EVENT_TYPES, Event
from culvert_vision.mission.records import decode, encode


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
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return hashlib.sha256(data).hexdigest()


def atomic_write_json(path: Path, obj: Any) -> str:
    return atomic_write_bytes(
        path, (json.dumps(encode(obj), indent=2, allow_nan=False) + "\n").encode()
    )


def write_new(path: Path, data: bytes) -> str:
    """Write a file that must not exist yet; an orphan of a killed attempt (never journaled)
    is moved aside to ``orphans/`` first, so no file is rewritten in place."""
    if path.exists():
        orphans = path.parent / "orphans"
        orphans.mkdir(exist_ok=True)
        n = 1
        while (orphans / f"{path.stem}.{n}{path.suffix}").exists():
            n += 1
        os.replace(path, orphans / f"{path.stem}.{n}{path.suffix}")
    return atomic_write_bytes(path, data)


def png_bytes(rgb: NDArray[np.uint8], *, compress_level: int = 1) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(
        buf, format="PNG", compress_level=compress_level
    )
    return buf.getvalue()


def depth_png_bytes(depth: NDArray[np.floating]) -> bytes:
    """Depth (H, W) metres as a 16-bit PNG in millimetres (0 = no depth), lossless to 1 mm."""
    from PIL import Image

    d = np.asarray(depth, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.clip(np.round(d * 1000.0), 0, 65535), 0).astype(
        np.uint16
    )
    buf = io.BytesIO()
    Image.fromarray(mm).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def read_png(path: Path) -> NDArray[np.uint8]:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def decode_depth_png(data: bytes) -> NDArray[np.float32]:
    """Inverse of :func:`depth_png_bytes`: metres (H, W), NaN where there was no depth."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        mm = np.asarray(im, dtype=np.float64)
    d = mm / 1000.0
    d[mm == 0] = np.nan
    return d.astype(np.float32)


def read_depth_png(path: Path) -> NDArray[np.float32]:
    return decode_depth_png(path.read_bytes())


def truth_bytes(truth: dict[str, Any]) -> bytes:
    """Simulator ground truth as a compressed .npz: numeric arrays as arrays, everything else
    (ids, counts, names) as one JSON document, so it loads without pickle."""
    arrays: dict[str, Any] = {}
    other: dict[str, Any] = {}
    for k, v in truth.items():
        if isinstance(v, np.ndarray) and v.dtype != object:
            arrays[k] = v
        else:
            other[k] = v
    arrays["__json__"] = np.frombuffer(json.dumps(encode(other)).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def read_truth(path: Path) -> dict[str, Any]:
    with np.load(path, allow_pickle=False) as z:
        out: dict[str, Any] = {k: z[k] for k in z.files if k != "__json__"}
        if "__json__" in z.files:
            out.update(json.loads(bytes(z["__json__"]).decode()))
    return out


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class JournalContents:
    entries: list[dict[str, Any]]
    warnings: list[str]

    def events(self) -> list[Event]:
        """The controller events, decoded, in journal order."""
        out: list[Event] = []
        for e in self.entries:
            if "event_type" in e:
                out.append(decode(EVENT_TYPES[e["event_type"]], e.get("event", {})))
        return out

    def of_type(self, type_: str) -> list[dict[str, Any]]:
        return [e for e in self.entries if e.get("type") == type_]

    @property
    def last_seq(self) -> int:
        return max((int(e.get("seq", 0)) for e in self.entries), default=0)

    @property
    def last_t_sim(self) -> float:
        return max((float(e.get("t_sim_s") or 0.0) for e in self.entries), default=0.0)


def read_journal(path: Path) -> JournalContents:
    """All whole lines of a journal; torn or garbled lines are skipped with a warning."""
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: no journal here; is this a run folder of culvert-vision inspect?"
        )
    entries: list[dict[str, Any]] = []
    warnings: list[str] = []
    data = path.read_bytes()
    lines = data.split(b"\n")
    for i, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            obj = json.loads(raw)
            if not isinstance(obj, dict) or "type" not in obj:
                raise ValueError("not a journal event")
        except (ValueError, UnicodeDecodeError):
            where = "at the end" if i == len(lines) else f"on line {i}"
            warnings.append(
                f"{path.name}: dropped a partial or garbled line {where} "
                f"({len(raw)} bytes; a kill mid-write)"
            )
            continue
        entries.append(obj)
    return JournalContents(entries, warnings)


class Journal:
    """Append-only, fsync'd JSON-lines writer. One process writes a journal at a time."""

    def __init__(self, path: Path, *, start_seq: int = 0) -> None:
        self.path = path
        self._seq = start_seq
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(path, "ab")  # noqa: SIM115 - held open for the mission's life
        # A kill mid-write leaves a line without its newline: start on a fresh line.
        if self._fh.tell() > 0:
            with open(path, "rb") as r:
                r.seek(-1, os.SEEK_END)
                if r.read(1) != b"\n":
                    self._fh.write(b"\n")
                    self._fh.flush()

    @property
    def seq(self) -> int:
        return self._seq

    def append(self, type_: str, t_sim_s: float, **payload: Any) -> int:
        self._seq += 1
        entry = {
            "seq": self._seq,
            "type": type_,
            "t_sim_s": round(float(t_sim_s), 6),
            "t_wall": time.time(),
        }
        entry.update(payload)
        line = json.dumps(encode(entry), separators=(",", ":"), allow_nan=False) + "\n"
        self._fh.write(line.encode())
        self._fh.flush()
        os.fsync(self._fh.fileno())
        return self._seq

    def append_event(self, type_: str, t_sim_s: float, event: Event, **extra: Any) -> int:
        return self.append(
            type_, t_sim_s, event_type=type(event).__name__, event=encode(event), **extra
        )

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
