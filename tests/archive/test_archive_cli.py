"""`culvert-vision archive init | culvert add | culvert list | import`: a user's session, and
their mistakes as one-line messages with exit code 2."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from archive_runs import culvert_110_series
from typer.testing import CliRunner

from culvert_vision.archive.culverts import scene_file
from culvert_vision.cli.main import build_app

RUNNER = CliRunner()


def _run(*args: str) -> tuple[int, str]:
    r = RUNNER.invoke(build_app(), list(args))
    out = r.output if "--json" in args else " ".join(r.output.split())  # rich wraps lines
    return r.exit_code, out


def test_archive_session(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'a' / 'archive.db'}"
    code, out = _run("archive", "import", str(tmp_path), "--culvert", "x", "--db", db)
    assert code == 2 and "archive init" in out
    code, out = _run("archive", "init", "--db", db)
    assert code == 0 and "schema 0006" in out and str(tmp_path / "a" / "store") in out

    # Culverts from a scene file and from options (portals, azimuth, sections).
    code, out = _run(
        "archive", "culvert", "add", "--from-yaml", str(scene_file("culvert-110")), "--db", db
    )
    assert code == 0 and "culvert-110: added" in out
    code, out = _run(
        "archive", "culvert", "add", "c-2041", "--name", "Culvert 2041", "--length", "38",
        "--diameter", "1.5", "--section", "0:20:concrete", "--section", "20:38:stone_masonry",
        "--inlet", "43.19,-78.57", "--azimuth", "20.5", "--asset-id", "2041", "--db", db,
    )  # fmt: skip
    assert code == 0 and "c-2041: added" in out
    code, out = _run("archive", "culvert", "add", "c-2041", "--name", "Other", "--length", "38",
                     "--diameter", "1.5", "--db", db)  # fmt: skip
    assert code == 2 and "--update" in out
    code, out = _run("archive", "culvert", "list", "--json", "--db", db)
    listed = {c["id"]: c for c in json.loads(out)}
    assert listed["culvert-110"]["length_m"] == 66.0
    assert [s["material"] for s in listed["culvert-110"]["sections"]] == [
        "corrugated_metal", "concrete", "stone_masonry",
    ]  # fmt: skip
    assert listed["c-2041"]["asset_id"] == "2041"

    runs, _ = culvert_110_series(tmp_path / "runs", n=2)
    code, out = _run(
        "archive", "import", str(runs[0]), "--culvert", "culvert-110", "--db", db, "--json"
    )
    first = json.loads(out)
    assert code == 0 and first["created"] and first["tracks"]["baseline"] == 8
    code, out = _run("archive", "import", str(runs[1]), "--culvert", "culvert-110", "--db", db)
    assert code == 0 and "grown 1" in out and "new 1" in out and "resolved 1" in out
    code, out = _run(
        "archive", "import", str(runs[0]), "--culvert", "culvert-110", "--db", db, "--json"
    )
    assert code == 0 and json.loads(out)["created"] is False
    assert json.loads(out)["inspection"] == first["inspection"]

    # A changed run, a wrong culvert, a bad section: one message each, exit 2, no traceback.
    changed = shutil.copytree(runs[0], tmp_path / "changed" / runs[0].name)
    (changed / "journal.jsonl").write_text((changed / "journal.jsonl").read_text() + "\n")
    code, out = _run("archive", "import", str(changed), "--culvert", "culvert-110", "--db", db)
    assert code == 2 and "changed: journal.jsonl" in out and "Traceback" not in out
    code, out = _run("archive", "import", str(runs[0]), "--culvert", "c-2041", "--db", db)
    assert code == 2 and "already inspection" in out
    code, out = _run("archive", "culvert", "add", "c-9", "--length", "5", "--diameter", "1",
                     "--section", "0-5-concrete", "--db", db)  # fmt: skip
    assert code == 2 and "joined by colons" in out
