"""The blob store: every encoding it picks gives back the exact pixels (any image mode the
mission writes), text exactly, and it never stores more than the original."""

from __future__ import annotations

import gzip
import io
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.store import BlobStore, encode_file, sha256_bytes


def _png(arr: np.ndarray, mode: str | None = None, level: int = 1) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr, mode).save(buf, format="PNG", compress_level=level)
    return buf.getvalue()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    shape=st.tuples(st.integers(1, 48), st.integers(1, 48)),
    kind=st.sampled_from(["rgb", "rgba", "gray", "depth16", "flat"]),
)
def test_images_come_back_pixel_for_pixel(seed: int, shape: tuple[int, int], kind: str) -> None:
    rng = np.random.default_rng(seed)
    h, w = shape
    if kind == "rgb":
        arr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    elif kind == "rgba":
        arr = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    elif kind == "gray":
        arr = rng.integers(0, 256, (h, w), dtype=np.uint8)
    elif kind == "depth16":  # the mission's depth PNGs: millimetres in 16 bits
        arr = rng.integers(0, 65536, (h, w), dtype=np.uint16)
    else:
        arr = np.full((h, w, 3), 77, dtype=np.uint8)
    data = _png(arr)
    enc = encode_file(data, "frames/W00.png")
    assert enc.sha256 == sha256_bytes(data) and enc.size_bytes == len(data)
    assert len(enc.data) <= len(data)
    with tempfile.TemporaryDirectory() as tmp:  # back through the store, as every reader does
        store = BlobStore(tmp)
        store.put(enc)
        back = store.read(enc.stored_path, enc.encoding)
    with Image.open(io.BytesIO(data)) as a, Image.open(io.BytesIO(back)) as b:
        assert b.mode == a.mode and b.size == a.size and b.tobytes() == a.tobytes()


def test_rendered_frame_is_kept_smaller_as_lossless_webp() -> None:
    rng = np.random.default_rng(0)
    _, xx = np.mgrid[0:180, 0:320]
    g = 90 + 40 * np.sin(xx / 9.0) + rng.normal(0, 3, (180, 320))
    arr = np.clip(np.stack([g, g * 0.9, g * 0.8], -1), 0, 255).astype(np.uint8)
    data = _png(arr)
    enc = encode_file(data, "closeups/W01-R1.png")
    assert enc.encoding == "webp-lossless" and len(enc.data) < 0.9 * len(data)


def _depth_mm(h: int, w: int, seed: int) -> np.ndarray:
    """A rendered depth frame's kind of content: a smooth wall in mm with sensor noise, holes
    (0) where nothing was measured, and the extremes of 16 bits."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    z = 900 + 15000 * (xx / w) ** 3 + 300 * np.cos(yy / h * np.pi) + rng.normal(0, 2, (h, w))
    d = np.clip(z, 1, 65535).astype(np.uint16)
    d[rng.random((h, w)) < 0.05] = 0
    d[0, 0], d[-1, -1] = 65535, 0
    return d


def test_depth_is_kept_as_two_byte_webp_pixel_for_pixel(tmp_path: Path) -> None:
    """16-bit depth: stored as lossless WebP of its low and high bytes, smaller than PNG at
    maximum compression, and read back as a 16-bit PNG of exactly the same millimetres."""
    d = _depth_mm(180, 320, 1)
    data = _png(d, level=1)
    enc = encode_file(data, "frames/W03.depth.png")
    assert enc.encoding == "webp-lossless-u16"
    assert enc.stored_path.endswith(".u16.webp")
    assert len(enc.data) < len(_png(d, level=9))
    store = BlobStore(tmp_path)
    store.put(enc)
    assert store.find(enc.sha256) == enc.stored_path
    with Image.open(io.BytesIO(store.read(enc.stored_path, enc.encoding))) as back:
        assert back.mode == "I;16"
        assert np.array_equal(np.asarray(back), d)


def test_text_gzip_and_raw(tmp_path: Path) -> None:
    journal = b"".join(b'{"seq": %d, "type": "observation"}\n' % i for i in range(200))
    enc = encode_file(journal, "journal.jsonl")
    assert enc.encoding == "gzip" and gzip.decompress(enc.data) == journal
    npz = bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8))
    assert encode_file(npz, "closeups/x.truth.npz").encoding == "raw"
    store = BlobStore(tmp_path)
    assert store.put(enc) == len(enc.data) and store.put(enc) == 0  # once only
    assert store.find(enc.sha256) == enc.stored_path
    assert store.read(enc.stored_path, enc.encoding) == journal
    with pytest.raises(ArchiveError, match="leaves the store"):
        store.path_of("../../etc/passwd")
    with pytest.raises(ArchiveError, match="missing from the store"):
        store.read_stored("blobs/00/" + "0" * 64)


def test_not_an_image_stays_raw() -> None:
    data = b"\x89PNG\r\n\x1a\n" + b"garbage" * 50
    enc = encode_file(data, "frames/broken.png")
    assert enc.encoding == "raw" and enc.data == data


def test_gc_checks_a_depth_blob_by_its_pixels(tmp_path: Path) -> None:
    """`archive gc --verify` decodes a two-byte depth WebP to its 16-bit pixels: the blob as
    stored is sound, another depth's pixels in its place are damage."""
    from culvert_vision.archive import models as m
    from culvert_vision.archive.gc import blob_problem

    store = BlobStore(tmp_path)
    encs = [encode_file(_png(_depth_mm(60, 80, k)), f"frames/W0{k}.depth.png") for k in (1, 2)]
    rows = []
    for enc in encs:
        assert enc.encoding == "webp-lossless-u16"
        store.put(enc)
        rows.append(
            m.Blob(
                sha256=enc.sha256,
                stored_path=enc.stored_path,
                encoding=enc.encoding,
                pixels_sha256=enc.pixels_sha256,
            )
        )
    assert blob_problem(store, rows[0]) is None and blob_problem(store, rows[1]) is None
    (tmp_path / encs[0].stored_path).write_bytes(encs[1].data)
    problem = blob_problem(store, rows[0])
    assert problem is not None and problem.startswith("damaged")
