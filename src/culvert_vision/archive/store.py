"""The content-addressed blob store beside the database: every file of an imported run kept
once, by the sha256 of its original bytes, lossless but not wasteful.

- 8-bit RGB/RGBA/L images (frames, close-ups): lossless WebP when Pillow has it and it is
  smaller (about 20 % under the mission's fast PNG), else PNG at maximum compression; the
  decoded pixels are compared with the original's before the copy is kept, and their sha256
  is recorded. 16-bit images (depth in mm) as lossless WebP too, their low and high bytes in
  two channels (``webp-lossless-u16``: about 15 % under PNG at maximum compression, in a tenth
  of its time; zlib's level 9 on depth took 7-20 s a frame), else PNG at maximum compression.
  :meth:`BlobStore.read` gives any of them back as a PNG of the identical pixels.
- Text (journal, findings, mission): gzip when that saves a tenth; already compressed files
  (``.npz``, JPEG) as they are.

Files are written to a temporary name and renamed, so a crash leaves no half blob. An import
that fails removes the blobs it wrote that nothing lists (:meth:`BlobStore.discard`, guarded
by each file's mark: a blob another import wrote again since is kept); what a crash left is
swept by ``archive gc`` after a grace period. Layout: ``<root>/blobs/<sha[:2]>/<sha>.<ext>``.

What the archive hands out is verified first (:meth:`BlobStore.read_checked`: raw and gzip
blobs by the sha256 of their bytes, images by that of their decoded pixels): a blob damaged on
disk is refused with :class:`DamagedBlob`, never served as if whole.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import os
import tempfile
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from culvert_vision.archive.errors import ArchiveError, DamagedBlob
from culvert_vision.runfolder import sha256_bytes

#: Lossless WebP effort: method 3 with quality 0 (the effort knob in lossless mode) is within
#: 1 % of the slowest setting on rendered culvert frames at a tenth of its time.
WEBP_METHOD = 3
WEBP_QUALITY = 0
TEXT_SUFFIXES = {".json", ".jsonl", ".csv", ".txt", ".yaml", ".yml", ".html", ".md", ".log"}
IMAGE_SUFFIXES = {".png", ".tif", ".tiff", ".bmp", ".ppm"}
MEDIA_TYPES = {
    ".png": "image/png",
    ".jpg": "image/jpeg",
    ".jpeg": "image/jpeg",
    ".webp": "image/webp",
    ".json": "application/json",
    ".jsonl": "application/x-ndjson",
    ".csv": "text/csv",
    ".html": "text/html",
    ".npz": "application/x-npz",
    ".npy": "application/x-npy",
    ".mcap": "application/x-mcap",
    ".pdf": "application/pdf",
}
ENCODING_SUFFIX = {
    "webp-lossless": ".webp",
    "webp-lossless-u16": ".u16.webp",
    "png": ".png",
    "gzip": ".gz",
    "raw": "",
}


def media_type_of(name: str) -> str:
    return MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


@dataclass(frozen=True)
class Encoded:
    """A file's content as it will be stored."""

    sha256: str
    data: bytes
    encoding: str
    media_type: str
    size_bytes: int
    width: int | None = None
    height: int | None = None
    pixels_sha256: str | None = None

    @property
    def stored_path(self) -> str:
        return f"blobs/{self.sha256[:2]}/{self.sha256}{ENCODING_SUFFIX[self.encoding]}"


def _pixels_sha(im: object) -> str:
    from PIL import Image

    assert isinstance(im, Image.Image)
    h = hashlib.sha256(f"{im.mode}:{im.width}x{im.height}:".encode())
    h.update(im.tobytes())
    return h.hexdigest()


def _u16_to_webp(im: object) -> bytes | None:
    """A 16-bit grey image (``I;16``) as a lossless RGB WebP: low byte in R, high byte in G,
    B zero (the high byte of depth is smooth, so WebP's predictors take most of it); None
    where WebP cannot hold it (larger than 16383 px)."""
    import numpy as np
    from PIL import Image

    assert isinstance(im, Image.Image)
    a = np.asarray(im, dtype=np.uint16)
    rgb = np.zeros((*a.shape, 3), dtype=np.uint8)
    rgb[..., 0] = a & 0xFF
    rgb[..., 1] = a >> 8
    buf = io.BytesIO()
    try:
        Image.fromarray(rgb).save(
            buf, format="WEBP", lossless=True, quality=WEBP_QUALITY, method=WEBP_METHOD
        )
    except (OSError, ValueError):
        return None
    return buf.getvalue()


def _webp_to_u16(data: bytes) -> object:
    """Inverse of :func:`_u16_to_webp`: the ``I;16`` image."""
    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        rgb = np.asarray(im.convert("RGB"))
    a = rgb[..., 0].astype(np.uint16) | (rgb[..., 1].astype(np.uint16) << 8)
    return Image.fromarray(a)  # uint16 (H, W): mode I;16


def _decoded(enc: str, blob: bytes) -> object:
    """The image a stored blob holds (opened and loaded)."""
    from PIL import Image

    if enc == "webp-lossless-u16":
        return _webp_to_u16(blob)
    with Image.open(io.BytesIO(blob)) as back:
        back.load()
        return back.copy()


def _encode_image(data: bytes, name: str, sha: str) -> Encoded | None:
    """A smaller lossless copy of an image, or None (keep it as it is)."""
    from PIL import Image, UnidentifiedImageError, features

    try:
        with Image.open(io.BytesIO(data)) as src:
            src.load()
            im = src.copy()
    except (UnidentifiedImageError, OSError, ValueError):
        return None
    pix = _pixels_sha(im)
    candidates: list[tuple[str, bytes]] = []
    if im.mode in ("RGB", "RGBA") and features.check("webp"):
        buf = io.BytesIO()
        im.save(buf, format="WEBP", lossless=True, quality=WEBP_QUALITY, method=WEBP_METHOD)
        candidates.append(("webp-lossless", buf.getvalue()))
    if im.mode == "I;16" and features.check("webp"):
        u16 = _u16_to_webp(im)
        if u16 is not None:
            candidates.append(("webp-lossless-u16", u16))
    # PNG only where WebP cannot be had: lossless WebP beats it on photographs, at half the time.
    if not candidates and im.mode in ("RGB", "RGBA", "L", "LA", "P", "I;16", "I", "1"):
        buf = io.BytesIO()
        im.save(buf, format="PNG", compress_level=9)
        candidates.append(("png", buf.getvalue()))
    best: Encoded | None = None
    for enc, blob in sorted(candidates, key=lambda c: len(c[1])):
        if len(blob) >= len(data):
            break
        back = _decoded(enc, blob)
        assert isinstance(back, Image.Image)
        # WebP decodes RGB as RGB; compare like with like, and refuse anything not exact.
        if back.mode != im.mode or _pixels_sha(back) != pix:
            continue
        best = Encoded(sha, blob, enc, media_type_of(name), len(data), im.width, im.height, pix)
        break
    if best is None:
        return Encoded(sha, data, "raw", media_type_of(name), len(data), im.width, im.height, pix)
    return best


def encode_file(data: bytes, name: str, sha: str | None = None) -> Encoded:
    """How a file's bytes are stored (see the module docstring). Pure: no file I/O."""
    sha = sha or sha256_bytes(data)
    suffix = Path(name).suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        enc = _encode_image(data, name, sha)
        if enc is not None:
            return enc
    if suffix in TEXT_SUFFIXES and len(data) > 256:
        z = gzip.compress(data, compresslevel=9, mtime=0)
        if len(z) < 0.9 * len(data):
            return Encoded(sha, z, "gzip", media_type_of(name), len(data))
    return Encoded(sha, data, "raw", media_type_of(name), len(data))


class BlobRow(Protocol):
    """What the store needs of a ``blobs`` row to check a blob."""

    stored_path: str
    encoding: str
    sha256: str
    pixels_sha256: str | None


def content_problem(data: bytes, blob: BlobRow) -> str | None:
    """Why ``data`` (a blob's bytes as stored) is not what its row says ("damaged: ..."), or
    None: raw and gzip blobs by the sha256 of their original bytes, re-encoded images by the
    sha256 of their decoded pixels."""
    try:
        if blob.encoding == "gzip":
            data = gzip.decompress(data)
        if blob.encoding in ("webp-lossless", "webp-lossless-u16", "png"):
            got = _pixels_sha(_decoded(blob.encoding, data))
            want = blob.pixels_sha256
            return None if got == want else f"damaged: its pixels' sha256 is {got}, not {want}"
    except (OSError, ValueError, EOFError, zlib.error) as exc:
        return f"damaged: cannot be decoded ({exc})"
    got = sha256_bytes(data)
    return None if got == blob.sha256 else f"damaged: its sha256 is {got}"


class BlobStore:
    """A folder of blobs by sha256 (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path_of(self, stored_path: str) -> Path:
        """The file of a blob (``Blob.stored_path``); refuses paths that leave the store."""
        p = (self.root / stored_path).resolve()
        if not p.is_relative_to(self.root.resolve()):
            raise ArchiveError(f"blob path {stored_path!r} leaves the store")
        return p

    def find(self, sha256: str) -> str | None:
        """The stored path of a content, whatever its encoding, or None."""
        for suffix in ENCODING_SUFFIX.values():
            rel = f"blobs/{sha256[:2]}/{sha256}{suffix}"
            if (self.root / rel).is_file():
                return rel
        return None

    def put(self, enc: Encoded, *, replace: bool = False) -> int:
        """Write a blob unless it is there; returns the bytes added (0 if it was there, whose
        time is then moved on: a failed import that wrote it leaves it, gc's grace restarts).
        ``replace``: write it anyway (a damaged one repaired)."""
        dest = self.path_of(enc.stored_path)
        if not replace and dest.is_file() and dest.stat().st_size == len(enc.data):
            self._touch(dest)
            return 0
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(enc.data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, dest)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return len(enc.data)

    @staticmethod
    def _touch(p: Path) -> None:
        try:
            old = p.stat().st_mtime_ns
            now = max(time.time_ns(), old + 1)  # a mark that differs even on coarse clocks
            os.utime(p, ns=(now, now))
        except OSError:
            pass

    def mark(self, stored_path: str) -> tuple[int, int]:
        """A blob file's identity now (inode, mtime in ns): it changes when it is written
        or reused."""
        st = self.path_of(stored_path).stat()
        return st.st_ino, st.st_mtime_ns

    def discard(self, marks: dict[str, tuple[int, int]]) -> int:
        """Remove the blob files of ``marks`` (stored path: the mark taken when it was
        written) that nobody wrote or reused since; returns how many went."""
        n = 0
        for rel, mark in marks.items():
            try:
                if self.mark(rel) == mark:
                    self.path_of(rel).unlink()
                    n += 1
            except FileNotFoundError:
                continue
        return n

    def files(self) -> Iterator[tuple[str, Path]]:
        """Every file under ``blobs/`` (temporary ones too), as (stored path, file)."""
        base = self.root / "blobs"
        if not base.is_dir():
            return
        for p in sorted(base.rglob("*")):
            if p.is_file():
                yield p.relative_to(self.root).as_posix(), p

    def read_stored(self, stored_path: str) -> bytes:
        """A blob's bytes as stored (WebP/PNG for re-encoded images, gzip for text)."""
        p = self.path_of(stored_path)
        if not p.is_file():
            raise ArchiveError(
                f"blob {stored_path} is missing from the store at {self.root}: restore the store "
                "from a backup (the database lists it)"
            )
        return p.read_bytes()

    def problem(self, blob: BlobRow) -> str | None:
        """Why the stored blob is not what its row says ("missing", "damaged: ..."), or None."""
        p = self.path_of(blob.stored_path)
        if not p.is_file():
            return "missing"
        return content_problem(p.read_bytes(), blob)

    def read_checked(self, blob: BlobRow, *, as_stored: bool = False) -> bytes:
        """A blob's content (as :meth:`read` gives it, or as stored), once it is verified;
        :class:`DamagedBlob` naming it and the fix when it is not whole."""
        data = self.read_stored(blob.stored_path)
        why = content_problem(data, blob)
        if why is not None:
            raise DamagedBlob(
                f"blob {blob.stored_path} in the store at {self.root} is {why}: not handing it "
                "out. Restore it from a backup (`culvert-vision archive restore`) or import its "
                "run folder again, then run `culvert-vision archive check`"
            )
        return data if as_stored else self.decoded(data, blob.encoding)

    def read(self, stored_path: str, encoding: str) -> bytes:
        """A blob's content in its original format: the original bytes for raw and gzip
        blobs; for re-encoded images, a PNG of the identical pixels."""
        return self.decoded(self.read_stored(stored_path), encoding)

    @staticmethod
    def decoded(data: bytes, encoding: str) -> bytes:
        """Stored bytes in their original format (see :meth:`read`)."""
        if encoding == "gzip":
            return gzip.decompress(data)
        if encoding in ("webp-lossless", "webp-lossless-u16"):
            from PIL import Image

            im = _decoded(encoding, data)
            assert isinstance(im, Image.Image)
            buf = io.BytesIO()
            im.save(buf, format="PNG", compress_level=1)
            return buf.getvalue()
        return data

    def total_bytes(self) -> int:
        """Bytes of every blob in the store (for the size figures)."""
        return sum(p.stat().st_size for p in (self.root / "blobs").rglob("*") if p.is_file())
