"""A full disk during a push: the archive's store on a small filesystem the test mounts (a
size-limited tmpfs; root only, else skipped). The push ends in a 507 naming the full disk,
nothing half-written is kept (no partial upload, no stray blob), and once space is freed (the
filesystem remounted larger) the same push completes and ``archive check`` passes."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from web_helpers import real_server

from culvert_vision.archive.check import check_archive
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import init_archive
from culvert_vision.archive.push import PushFailed, build_manifest, push_run
from culvert_vision.archive.services.accounts import create_token
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.web.app import create_app
from synthetic_runs import write_synthetic_run


def _mount(path: Path, size_kb: int, *, remount: bool = False) -> bool:
    opts = f"{'remount,' if remount else ''}size={size_kb}k"
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True, check=False
    )
    return res.returncode == 0


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if not _mount(mnt, 1024):
        pytest.skip("cannot mount a size-limited tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_is_a_507_keeps_nothing_half_written_and_the_push_completes_later(
    small_disk: Path, tmp_path: Path
) -> None:
    run = write_synthetic_run(
        tmp_path / "spot-run-9",
        seed=9,
        n_defects=4,
        length_m=15.0,
        frame_size=(640, 360),
        closeup_size=(612, 512),
    )
    run_bytes = sum(f["size"] for f in build_manifest(run, "synthetic")["files"])
    a = init_archive(f"sqlite:///{tmp_path / 'archive.db'}", small_disk / "store")
    with a.session() as s:
        add_culvert(
            s, parse_spec({"id": "synthetic", "name": "S", "length_m": 15.0, "diameter_m": 1.2})
        )
        _, token = create_token(s, "spot-09")
    # room for a third of the run: the push runs out of space on the way
    assert _mount(small_disk, max(64, run_bytes // 3 // 1024), remount=True)
    try:
        with real_server(create_app(a)) as url:
            with pytest.raises(PushFailed, match=r"507.*disk is full") as err:
                push_run(run, url, token, culvert="synthetic", attempts=1)
            assert "free space" in str(err.value) and "while receiving" in str(err.value)
            incoming = a.store_root / "incoming"
            partials = [p for p in incoming.rglob("partial/*") if p.is_file()]
            assert partials == []  # the file it was receiving is not kept half-written
            assert not list(BlobStore(a.store_root).files())  # nothing was imported
            assert _mount(small_disk, 64 * 1024, remount=True)  # space freed
            res = push_run(run, url, token, culvert="synthetic")
        assert res.created and res.inspection_id is not None
        rep = check_archive(a)
        assert rep.ok, rep.problems
    finally:
        a.dispose()
