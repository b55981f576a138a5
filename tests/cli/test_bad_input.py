"""Every ``culvert-vision`` command, given the mistakes a user makes: each case ends in exit
code 2 with one line that names the input, no traceback, and no file written or changed.

The commands are enumerated from the Typer app, so a command added without its cases fails
:func:`test_every_command_has_bad_input_cases`. To add a command's cases, add one entry to
:data:`CASES` (its path as typed, e.g. ``"sim age"``): ``Case(kind, argv, names)``, where
``kind`` is one of :data:`KINDS`, ``argv`` the arguments after the command (placeholders in
braces name the files of :func:`world`) and ``names`` text the error line must contain (the
flag or the file). A command that takes no input of its own goes in :data:`NO_INPUT`, with why.

All in-process (Typer's CliRunner), no subprocesses: the file runs in a few seconds.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer.main
from PIL import Image
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from synthetic_runs import write_synthetic_run

#: The classes of mistakes (the issue's list).
KINDS = ("missing", "empty", "wrong type", "truncated", "binary", "out of range", "typo")


@dataclass(frozen=True)
class Case:
    kind: str
    argv: tuple[str, ...]
    names: str  # what the one error line must name (the flag or the file)

    def __post_init__(self) -> None:
        assert self.kind in KINDS, self.kind


def C(kind: str, argv: str, names: str) -> Case:
    return Case(kind, tuple(argv.split()), names)


#: command -> its bad-input cases. {run} an intact run folder, {cut} its copy with the journal
#: cut mid-line, {noanswers} a run with launch options and no recorded proposals, {bin} random
#: bytes, {empty} an empty file, {dir} an empty folder, {txtnpy} text named .npy, {bomb} a PNG
#: claiming 100000 x 100000 pixels, {trunc} a JPEG cut in half, {db} an archive, {nodb} none,
#: {tmp} a scratch folder (must stay as it is).
CASES: dict[str, list[Case]] = {
    # -- mission --
    "inspect": [
        C("out of range", "--sim smoke --length 30 --out {tmp}/o", "--length"),
        C("out of range", "--length -5 --out {tmp}/o", "--length"),
        C("out of range", "--length 0 --out {tmp}/o", "--length"),
        C("wrong type", "--length nan --out {tmp}/o", "--length"),
        C("out of range", "--waypoint-spacing 0 --out {tmp}/o", "--waypoint-spacing"),
        C("typo", "--next-frame peak --out {tmp}/o", "did you mean 'peek'"),
        C("wrong type", "--box-format qwen2.5 --out {tmp}/o", "--box-format"),
        C("wrong type", "--vlm sim-oracle --prompt proposal-paper --out {tmp}/o", "--prompt"),
        C("typo", "--vlm ofline --out {tmp}/o", "did you mean 'offline'"),
        C("typo", "--sim smok --out {tmp}/o", "smok"),
        C("wrong type", "--out {bin}", "--out"),
        C("binary", "--rig {bin} --out {tmp}/o", "binary file"),
        C("missing", "--vlm openai --out {tmp}/o", "OPENAI_API_KEY"),
        C("empty", "--replay {noanswers} --out {tmp}/o", "no recorded proposals"),
        C("wrong type", "--replay {run} --out {tmp}/o", "no launch options"),
        C("wrong type", "--resume {dir}", "mission.json"),
    ],
    "demo": [
        C("wrong type", "--out {bin}", "--out"),
        C("typo", "--vlm ofline --out {tmp}/o", "ofline"),
    ],
    # -- perception and the VLM --
    "propose": [
        C("out of range", "{bomb}", "bomb.png"),
        C("truncated", "{trunc}", "trunc.jpg"),
        C("wrong type", "{dir}", "is a folder"),
        C("binary", "{bin}", "not an image"),
        C("missing", "{tmp}/nope.png", "no such file"),
        C("missing", "{img} --vlm sim-oracle", "--scene"),
        C("typo", "{img} -o foo=1", "unknown option 'foo'"),
        C("wrong type", "{img} -o nokeyvalue", "KEY=VALUE"),
        C("wrong type", "{img} --box-format qwen2.5", "--box-format"),
        C("binary", "{img} --depth {txtnpy}", "--depth"),
        C("out of range", "{img} --vlm openai --timeout -3", "--timeout"),
    ],
    "assess": [
        C("binary", "{bin} --hypothesis crack", "not an image"),
        C("truncated", "{trunc} --hypothesis crack", "trunc.jpg"),
        C("out of range", "{img} --hypothesis crack --box 0.5,0.5,0.2,0.9", "--box"),
    ],
    # -- geometry and planning --
    "rig show": [
        C("binary", "--rig {bin}", "binary file"),
        C("wrong type", "--rig {dir}", "is a folder"),
        C("missing", "--rig {tmp}/nope.yaml", "no such file"),
    ],
    "fit-culvert": [
        C("binary", "{txtnpy}", "not a NumPy"),
        C("out of range", "{txtnpy} --tol -1", "--tol"),
        C("empty", "{emptycsv}", "is empty"),
        C("wrong type", "{bin}", "unknown points format"),
    ],
    "plan": [
        C("binary", "{bin}", "binary file"),
        C("empty", "{emptyjson}", "not valid JSON"),
        C("missing", "{tmp}/nope.json", "no such file"),
    ],
    # -- the simulator --
    "sim render": [
        C("out of range", "--x 999 --out {tmp}/r", "--x"),
        C("typo", "--camera camera3 --out {tmp}/r", "--camera"),
        C("typo", "--scene smok --out {tmp}/r", "smok"),
    ],
    "sim defects": [C("typo", "--scene smok", "smok")],
    # -- reports --
    "report": [
        C("binary", "{run} --culvert {bin}", "binary file"),
        C("missing", "{dir}", "findings.json"),
        C("typo", "{run} --condition-config aashto-mbie", "aashto-mbie"),
    ],
    "evaluate": [C("missing", "{dir}", "findings.json")],
    "history": [
        C("missing", "{run}", "two or more"),
        C("missing", "{run} {dir}", "findings.json"),
    ],
    "review-sheet": [C("missing", "{dir}", "findings.json")],
    "review-score": [
        C("binary", "{bin}", "bin"),
        C("missing", "{tmp}/nope.csv", "nope.csv"),
    ],
    "findings validate": [C("missing", "{dir}", "findings.json")],
    "findings csv": [C("missing", "{dir}", "findings.json")],
    "findings schema": [C("wrong type", "--out {dir}", "{dir}")],
    "export mcap": [
        C("missing", "{run} --out {tmp}/missing/dir/x.mcap", "--out"),
        C("wrong type", "{dir}", "journal.jsonl"),
    ],
    # -- the archive --
    "archive init": [C("wrong type", "--db sqlite:///{bin}/archive.db", "--db")],
    "archive upgrade": [C("missing", "--db {nodb}", "archive init")],
    "archive culvert add": [
        C("out of range", "c1 --name X --length -5 --diameter 1.2 --db {db}", "length_m"),
        C("binary", "--from-yaml {bin} --db {db}", "binary file"),
        C("wrong type", "c1 --name X --length 9 --diameter 1 --section 0-9 --db {db}", "--section"),
    ],
    "archive culvert list": [C("typo", "--db sqlte:///x.db", "--db")],
    "archive import": [
        C("truncated", "{cut} --culvert synthetic --db {db}", "ends mid-line"),
        C("missing", "{tmp}/nope --culvert synthetic --db {db}", "not a folder"),
        C("typo", "{run} --culvert nope --db {db}", "no culvert 'nope'"),
    ],
    "archive push": [
        C("wrong type", "{run} --server 127.0.0.1:8000", "with its scheme"),
        C("empty", "{dir} --server http://127.0.0.1:9", "not a run folder"),
        C("truncated", "{cut} --server http://127.0.0.1:9", "ends mid-line"),
    ],
    "archive gc": [C("out of range", "--grace-hours -1 --db {db}", "--grace-hours")],
    "archive backup": [C("missing", "--db {nodb} --out {tmp}/backup", "archive init")],
    "sim age": [
        C("typo", "smok --months 12 --out {tmp}/aged.yaml", "smok"),
        C("out of range", "smoke --months -3 --out {tmp}/aged.yaml", "months"),
        C("binary", "{bin} --months 12 --out {tmp}/aged.yaml", "binary file"),
    ],
    "evaluate-images": [
        C("missing", "{tmp}/nope --masks {dir}", "does not exist"),
        C("binary", "{dir} --masks {dir} --crack-model {bin}", "not a readable ONNX"),
    ],
    "train crack-model": [
        C("missing", "--images {tmp}/nope --masks {dir} --out {tmp}/m.onnx", "does not exist"),
    ],
    "rig study": [
        C("binary", "{bin} --out {tmp}/study", "binary file"),
        C("missing", "{tmp}/nope.yaml --out {tmp}/study", "no such file"),
    ],
    "archive restore": [
        C("missing", "{tmp}/nothing --db {nodb}", "not an archive backup"),
        C("wrong type", "{dir} --db {nodb}", "not an archive backup"),
        C("binary", "{run} --db {nodb}", "not an archive backup"),
    ],
    "archive check": [C("missing", "--db {nodb}", "archive init")],
    "archive serve": [
        C("out of range", "--port 70000 --db {db}", "--port"),
        C("missing", "--db {nodb}", "archive init"),
    ],
    "archive user add": [C("typo", "bob --role admn --db {db}", "did you mean 'admin'")],
    "archive user disable": [C("typo", "nobody --db {db}", "nobody")],
    "archive user list": [C("missing", "--db {nodb}", "archive init")],
    "archive token add": [C("missing", "robot1 --db {nodb}", "archive init")],
    "archive token list": [C("missing", "--db {nodb}", "archive init")],
    "archive token revoke": [
        C("out of range", "999 --db {db}", "999"),
        C("wrong type", "abc --db {db}", "token_id"),
    ],
    # -- ROS 2 and Spot (each refused before a node, a socket or a robot is touched) --
    "ros2 bridge": [C("out of range", "--rate -1", "--rate")],
    "ros2 goal": [
        C("out of range", "--waypoint -2", "--waypoint"),
        C("out of range", "--cancel-after -1", "--cancel-after"),
    ],
    "ros2 inspect": [C("out of range", "--length -5", "--length")],
    "ros2 sim-mission": [C("typo", "--scene smok --out {tmp}/o", "smok")],
    "spot check": [
        C("missing", "", "--host"),
        C("out of range", "--host 127.0.0.1 --port 0", "port"),
    ],
    "spot walk": [C("wrong type", "--distance nan", "--distance")],
    "spot stand-in": [
        C("out of range", "--port -1", "--port"),
        C("wrong type", "--cert-dir {bin}", "--cert-dir"),
    ],
}

#: Commands without input of their own to get wrong (and why).
NO_INPUT = {
    "sim scenes": "lists the shipped scenes; takes only --json",
    "ros2 build-interfaces": "builds the shipped interface package; takes only --force",
}


def all_commands() -> list[str]:
    """Every leaf command of the app, as typed (``archive culvert add``)."""

    def walk(cmd: Any, prefix: tuple[str, ...]) -> Iterator[str]:
        subs = getattr(cmd, "commands", None)
        if subs is None:
            yield " ".join(prefix)
            return
        for name, sub in sorted(subs.items()):
            yield from walk(sub, (*prefix, name))

    return list(walk(typer.main.get_command(build_app()), ()))


def test_every_command_has_bad_input_cases() -> None:
    commands = set(all_commands())
    assert len(commands) >= 40
    lacking = sorted(commands - set(CASES) - set(NO_INPUT))
    assert not lacking, f"add bad-input cases to tests/cli/test_bad_input.py CASES for {lacking}"
    stale = sorted((set(CASES) | set(NO_INPUT)) - commands)
    assert not stale, f"CASES name commands that no longer exist: {stale}"


# -- the files the cases use ----------------------------------------------------------------------
def _png_bomb() -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    ihdr = struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("bad-input")
    rng = np.random.default_rng(27)
    run = write_synthetic_run(
        root / "run", seed=4, n_defects=3, length_m=10.0,
        frame_size=(160, 90), closeup_size=(153, 128),
    )  # fmt: skip
    cut = Path(shutil.copytree(run, root / "cut" / "run"))
    data = (cut / "journal.jsonl").read_bytes()
    (cut / "journal.jsonl").write_bytes(data[: len(data) // 2 + 3])
    noanswers = _run_without_answers(run, root / "noanswers")
    (root / "bin.bin").write_bytes(rng.bytes(4096))
    (root / "empty.csv").write_bytes(b"")
    (root / "empty.json").write_bytes(b"")
    (root / "text.npy").write_text("1 2 3\n4 5 6\n")
    (root / "bomb.png").write_bytes(_png_bomb())
    rgb = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(root / "img.png")
    buf = BytesIO()
    Image.fromarray(rgb).save(buf, "JPEG")
    (root / "trunc.jpg").write_bytes(buf.getvalue()[: len(buf.getvalue()) // 2])
    (root / "dir").mkdir()
    (root / "tmp").mkdir()
    db = f"sqlite:///{root / 'a' / 'archive.db'}"
    res = CliRunner().invoke(build_app(), ["archive", "init", "--db", db])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(
        build_app(),
        ["archive", "culvert", "add", "synthetic", "--name", "S", "--length", "10",
         "--diameter", "1.2", "--db", db],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return {
        "root": str(root),
        "run": str(run),
        "cut": str(cut),
        "noanswers": str(noanswers),
        "bin": str(root / "bin.bin"),
        "emptycsv": str(root / "empty.csv"),
        "emptyjson": str(root / "empty.json"),
        "txtnpy": str(root / "text.npy"),
        "bomb": str(root / "bomb.png"),
        "trunc": str(root / "trunc.jpg"),
        "img": str(root / "img.png"),
        "dir": str(root / "dir"),
        "tmp": str(root / "tmp"),
        "db": db,
        "nodb": f"sqlite:///{root / 'none' / 'archive.db'}",
    }


def _run_without_answers(run: Path, dest: Path) -> Path:
    """A copy of ``run`` as ``inspect`` starts one (launch options in mission.json) whose
    journal lost every proposal: nothing to replay."""
    out = Path(shutil.copytree(run, dest / run.name))
    mission = json.loads((out / "mission.json").read_text())
    mission["launch"] = {"sim": "smoke", "vlm": "offline", "camera_scale": 0.25}
    (out / "mission.json").write_text(json.dumps(mission))
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    # (the synthetic run's frame records are not inspect's: they go too)
    kept = [ln for ln in lines if json.loads(ln).get("type") not in ("proposal", "observation")]
    (out / "journal.jsonl").write_text("".join(kept))
    return out


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Size and modification time of every file under ``root``; the archive's database is
    left out (SQLite touches its -wal/-shm companions on merely opening it)."""
    out = {}
    for d, dirs, files in os.walk(root):
        if Path(d) == root:
            dirs.remove("a")
        for n in dirs + files:
            p = Path(d) / n
            st = p.stat()
            out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns if p.is_file() else 0)
    return out


CASE_IDS = [(cmd, i, c) for cmd, cs in CASES.items() for i, c in enumerate(cs)]


@pytest.mark.parametrize(
    ("command", "case"),
    [(cmd, c) for cmd, _, c in CASE_IDS],
    ids=[f"{cmd}-{i}-{c.kind}" for cmd, i, c in CASE_IDS],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    command: str,
    case: Case,
    world: dict[str, str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)  # nothing may land in the working folder either
    for var in ("OPENAI_API_KEY", "CULVERT_VISION_ARCHIVE_TOKEN", "CULVERT_VISION_ARCHIVE_URL"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("CULVERT_VISION_ARCHIVE_PASSWORD", "a long enough password 27")
    argv = [*command.split(), *(a.format(**world) for a in case.argv)]
    root = Path(world["root"])
    before = _snapshot(root)
    res = CliRunner(env={"COLUMNS": "400"}).invoke(build_app(), argv)
    out = res.output
    assert res.exit_code == 2, f"{argv}: exit {res.exit_code}\n{out[-1500:]}"
    assert "Traceback" not in out and (
        res.exception is None or isinstance(res.exception, SystemExit)
    )
    errors = [ln for ln in out.splitlines() if ln.startswith("error:")]
    if errors:  # ours: one line that names the input
        assert len(errors) == 1, out
        assert case.names.format(**world) in errors[0], out
    else:  # Typer's own usage error (a value of the wrong type or outside the option's range)
        assert "Invalid value" in out or "Usage:" in out, out
        assert case.names.format(**world) in out, out
    assert _snapshot(root) == before, f"{argv} wrote or changed files"
    assert list(tmp_path.iterdir()) == [], f"{argv} wrote into the working folder"


def test_the_cases_cover_every_kind_of_mistake() -> None:
    kinds = {c.kind for cs in CASES.values() for c in cs}
    assert kinds == set(KINDS)


def test_16_bit_and_cmyk_images_propose_as_their_8_bit_rgb_copy(tmp_path: Path) -> None:
    """A 16-bit grey PNG is scaled to 8 bits, not clipped to white (which finds nothing);
    a CMYK JPEG is converted."""
    rng = np.random.default_rng(3)
    g8 = np.clip(140 + rng.normal(0, 4, (180, 320)), 0, 255).astype(np.uint8)
    g8[60:110, 150:230] = 60  # a dark patch the offline proposer flags
    Image.fromarray(g8).save(tmp_path / "g8.png")
    Image.fromarray(g8.astype(np.uint16) * 257).save(tmp_path / "g16.png")
    rgb = np.repeat(g8[..., None], 3, axis=2)
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=100)
    Image.fromarray(rgb).save(tmp_path / "rgb.jpg", quality=100)

    def boxes(name: str) -> list[list[float]]:
        res = CliRunner().invoke(build_app(), ["propose", str(tmp_path / name), "--json"])
        assert res.exit_code == 0, res.output
        return [r["box"] for r in json.loads(res.output)["rois"]]

    assert Image.open(tmp_path / "g16.png").mode.startswith("I;16")
    ref = boxes("g8.png")
    assert ref and boxes("g16.png") == ref
    cmyk, jpg = boxes("cmyk.jpg"), boxes("rgb.jpg")
    assert jpg and len(cmyk) == len(jpg)
    assert np.allclose(cmyk, jpg, atol=0.02)
