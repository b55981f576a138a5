"""The culvert page's content is rendered once per state of the culvert and kept by each worker
process (``WebContext.parts``): a second view is served from it, and whatever another process
commits (an import into the culvert, the culvert's record changed)
shows on the next view, on SQLite and PostgreSQL."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from web_helpers import client_for, csrf_of, sign_in

from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import init_archive
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.services.accounts import create_user
from culvert_vision.archive.web.app import create_app
from synthetic_runs import write_synthetic_run

SPEC = {"id": "synthetic", "name": "Synthetic", "length_m": 10.0, "diameter_m": 1.2}


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    root = tmp_path_factory.mktemp("page-cache")
    return [
        write_synthetic_run(
            root / f"run-{seed}",
            seed=seed,
            n_defects=2,
            length_m=10.0,
            frame_size=(160, 90),
            closeup_size=(153, 128),
        )
        for seed in (41, 42)
    ]


def maps_of(html: str) -> list[int]:
    """The inspections whose wall maps the page shows, newest first."""
    return [int(i) for i in re.findall(r'<div class="mapwrap" id="map-(\d+)">', html)]


def test_the_culvert_page_is_kept_until_the_culvert_changes_in_another_process(
    db_url: str, two_runs: list[Path], tmp_path: Path
) -> None:
    first, second = two_runs
    a = init_archive(db_url, tmp_path / "store")
    try:
        with a.session() as s:
            add_culvert(s, parse_spec(SPEC))
            create_user(s, "insp", "inspector-password", "inspector")
            i_first = import_run(s, a.store_root, first, "synthetic").inspection.id
        app = create_app(a)
        parts = app.state.ctx.parts
        c = client_for(app, "insp")
        page = c.get("/culverts/synthetic").text
        assert maps_of(page) == [i_first]
        hits = parts.hits
        assert c.get("/culverts/synthetic").text == page  # the same content, not made again
        assert parts.hits == hits + 1

        # Another process (here: the importer on its own session) imports a second run.
        with a.session() as s:
            i_second = import_run(s, a.store_root, second, "synthetic").inspection.id
        page = c.get("/culverts/synthetic").text
        assert maps_of(page) == [i_second, i_first]
        api = c.get("/api/culverts/synthetic").json()  # the page agrees with the API
        assert [t["key"] for t in api["tracks"]] == re.findall(r'<tr id="trk-([^"]+)">', page)

        with a.session() as s:  # the culvert's record changed
            add_culvert(s, parse_spec({**SPEC, "name": "Renamed culvert"}), update=True)
        page = c.get("/culverts/synthetic").text
        assert "<h2>Renamed culvert" in page and "<h2>Synthetic" not in page
        assert c.get("/culverts/nonesuch").status_code == 404
    finally:
        a.dispose()


def test_the_review_form_is_kept_per_inspection_with_each_reviewers_answers_fresh(
    tmp_path: Path, two_runs: list[Path]
) -> None:
    """The scenes, frames and findings are made once per inspection; every view adds the
    viewer's own answers as they are now (a save shows at once, nobody sees another's)."""
    a = init_archive(f"sqlite:///{tmp_path / 'archive.db'}", tmp_path / "store")
    try:
        with a.session() as s:
            add_culvert(s, parse_spec(SPEC))
            for name in ("rev1", "rev2"):
                create_user(s, name, f"{name}-password", "reviewer", group="NAE")
            iid = import_run(s, a.store_root, two_runs[0], "synthetic").inspection.id
        app = create_app(a)
        one = client_for(app)
        two = client_for(app)
        sign_in(one, "rev1", "rev1-password")
        sign_in(two, "rev2", "rev2-password")
        form = one.get(f"/inspections/{iid}/review").text
        fid = int(re.findall(r'name="verdict-(\d+)"', form)[0])
        misses = app.state.ctx.parts.misses
        r = one.post(
            f"/inspections/{iid}/review",
            data={
                "csrf_token": csrf_of(form),
                f"verdict-{fid}": "Not Confirmed",
                f"comment-{fid}": "kept per inspection, answers fresh",
            },
            follow_redirects=False,
        )
        assert r.status_code == 303
        mine = one.get(f"/inspections/{iid}/review").text
        assert "kept per inspection, answers fresh" in mine
        assert f'name="verdict-{fid}" value="Not Confirmed" checked' in mine
        theirs = two.get(f"/inspections/{iid}/review").text
        assert "kept per inspection, answers fresh" not in theirs and " checked" not in theirs
        assert app.state.ctx.parts.misses == misses  # the save and both views: one made form
        api = one.get(f"/api/inspections/{iid}/review").json()
        answered = [f for sc in api["scenes"] for f in sc["findings"] if f["review"]]
        assert [f["review"]["verdict"] for f in answered] == ["Not Confirmed"]
    finally:
        a.dispose()
