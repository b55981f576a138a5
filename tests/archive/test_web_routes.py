"""Every route of the archive's web app, enumerated from ``app.routes`` (no hand list, so a
route added tomorrow is checked too): each is refused without a session except the ones
marked public; each admin route refuses a reviewer; each push route refuses a session (and
every other route a robot token); a JSON body that lacks a field is a 422 naming it; the
OpenAPI page renders for a signed-in user; an error of ours maps to its status and a bug in
a handler (a mistyped dict key) is a 500, never a 404."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.routing import APIRoute, iter_route_contexts
from web_helpers import PASSWORDS, ROLES, client_for

from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.services.accounts import create_token, create_user
from culvert_vision.archive.web.app import create_app
from culvert_vision.archive.web.deps import PUBLIC

#: A value for each path parameter (what it names need not exist: the caller is refused first).
PARAMS = {
    "culvert_id": "culvert-110",
    "inspection_id": "1",
    "review_id": "1",
    "user_id": "1",
    "token_id": "1",
    "sha256": "0" * 64,
    "push_id": "0" * 64,
    "path": "findings.json",
    "name": "swagger-ui.css",
}
CHANGES = {"POST", "PUT", "PATCH", "DELETE"}


@pytest.fixture(scope="module")
def arch(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Archive, str]]:
    """An archive with no runs: accounts of every role and one robot token."""
    tmp: Path = tmp_path_factory.mktemp("routes")
    a = init_archive(f"sqlite:///{tmp / 'archive.db'}", tmp / "store")
    with a.session() as s:
        for name in ("admin", "rev1", "insp"):
            role, group = ROLES[name]
            create_user(s, name, PASSWORDS[name], role, group=group)
        _, token = create_token(s, "spot-01")
    yield a, token
    a.dispose()


@pytest.fixture(scope="module")
def app(arch: tuple[Archive, str]) -> Any:
    return create_app(arch[0])


def endpoints(app: Any) -> list[tuple[str, str, APIRoute]]:
    """(method, a concrete path, route) for every method of every route of the app (its
    routers' routes, as FastAPI resolves ``app.routes``)."""
    out = []
    for rc in iter_route_contexts(app.routes):
        r = rc.original_route
        assert isinstance(r, APIRoute), f"{rc.path}: not an APIRoute: check who may call it"
        path = re.sub(r"\{(\w+)(:\w+)?\}", lambda m: PARAMS[m.group(1)], rc.path or "")
        out += [(method, path, r) for method in sorted(rc.methods or ())]
    return out


def call(client: Any, method: str, path: str, **kw: Any) -> Any:
    if method in CHANGES and "json" not in kw and "content" not in kw:
        kw["json"] = {}  # a body of the right type: what is checked is who calls
    return client.request(method, path, follow_redirects=False, **kw)


def is_public(r: APIRoute) -> bool:
    return PUBLIC in r.tags


def is_push(path: str) -> bool:
    return path == "/api/push" or path.startswith("/api/push/")


def test_the_routes_are_enumerated_and_only_signing_in_is_public(app: Any) -> None:
    eps = endpoints(app)
    assert len(eps) > 40  # pages, live, API, docs, push, admin
    assert {(m, p) for m, p, r in eps if is_public(r)} == {("GET", "/login"), ("POST", "/login")}


def test_every_route_but_the_public_ones_refuses_a_caller_without_a_session(app: Any) -> None:
    c = client_for(app)
    for method, path, r in endpoints(app):
        if is_public(r):
            continue
        got = call(c, method, path)
        if path.startswith(("/api/", "/images/")):
            assert got.status_code == 401, (method, path, got.status_code, got.text[:200])
        else:  # a page sends to sign-in, and back here after it
            assert got.status_code == 303, (method, path, got.status_code)
            assert got.headers["location"].startswith("/login?next="), (method, path)


def test_every_admin_route_refuses_a_reviewer_and_an_inspector(app: Any) -> None:
    admin_routes = [(m, p) for m, p, _ in endpoints(app) if p.startswith(("/admin", "/api/admin/"))]
    assert len(admin_routes) >= 14
    for who in ("rev1", "insp"):
        c = client_for(app, who)
        for method, path in admin_routes:
            got = call(c, method, path)
            assert got.status_code == 403, (who, method, path, got.status_code)


def test_every_push_route_refuses_a_session_and_every_other_a_robot_token(
    app: Any, arch: tuple[Archive, str]
) -> None:
    admin = client_for(app, "admin")
    robot = client_for(app)
    bearer = {"Authorization": f"Bearer {arch[1]}"}
    pushes = 0
    for method, path, r in endpoints(app):
        if is_public(r):
            continue
        if is_push(path):
            pushes += 1
            got = call(admin, method, path)
            assert got.status_code == 401, (method, path, got.status_code)
            assert "robot token" in got.text or method == "HEAD"
        else:
            got = call(robot, method, path, headers=bearer)
            assert got.status_code == 403, (method, path, got.status_code)
    assert pushes >= 5  # manifest, file status (GET, HEAD), file upload, commit


def _required(r: APIRoute) -> list[str]:
    assert r.body_field is not None
    model = r.body_field.field_info.annotation
    return [n for n, f in model.model_fields.items() if f.is_required()]  # type: ignore[union-attr]


def test_a_json_body_without_its_fields_is_a_422_that_names_them(
    app: Any, arch: tuple[Archive, str]
) -> None:
    admin = client_for(app, "admin")
    csrf = {"X-CSRF-Token": admin.get("/api/me").json()["csrf_token"]}
    bearer = {"Authorization": f"Bearer {arch[1]}"}
    checked = 0
    for method, path, r in endpoints(app):
        if r.body_field is None or not _required(r):
            continue
        got = call(admin, method, path, json={}, headers=bearer if is_push(path) else csrf)
        assert got.status_code == 422, (method, path, got.status_code, got.text[:200])
        missing = {tuple(e["loc"]) for e in got.json()["detail"] if e["type"] == "missing"}
        assert missing == {("body", f) for f in _required(r)}, (method, path, got.json())
        checked += 1
    assert checked >= 6  # reviews, scene reviews, users, passwords, tokens, the manifest
    # a field of the wrong type is named too, and a field no model has (PATCH of a user)
    got = admin.post("/api/reviews", json={"finding_id": "one", "verdict": "x"}, headers=csrf)
    assert got.status_code == 422 and got.json()["detail"][0]["loc"] == ["body", "finding_id"]
    got = admin.patch("/api/admin/users/1", json={"password": "x" * 12}, headers=csrf)
    assert got.status_code == 422 and got.json()["detail"][0]["loc"] == ["body", "password"]
    # what is not JSON, or not an object, is refused before it is read into a model
    r = admin.post(
        "/api/reviews", content=b"{", headers={**csrf, "content-type": "application/json"}
    )
    assert r.status_code == 400 and "not JSON" in r.json()["detail"]
    r = admin.post("/api/reviews", content=b"finding_id=1", headers=csrf)
    assert r.status_code == 415


def test_the_api_docs_render_for_a_signed_in_user_only(app: Any) -> None:
    assert client_for(app).get("/api/docs").status_code == 401
    assert client_for(app).get("/api/openapi.json").status_code == 401
    c = client_for(app, "rev1")
    page = c.get("/api/docs")
    assert page.status_code == 200 and "SwaggerUIBundle" in page.text
    assert "/api/openapi.json" in page.text
    policy = page.headers["Content-Security-Policy"]
    assert "'sha256-" in policy and "unsafe-inline" not in policy.split("style-src")[0]
    # offline: the page, its policy and what it loads name no other host; the archive serves
    # Swagger UI's files itself, to signed-in users
    assert not re.search(r"(https?:)?//[\w.-]+\.\w", page.text + policy), page.text
    loaded = re.findall(r'(?:src|href)="([^"]+)"', page.text)
    assert {"/api/docs/assets/swagger-ui-bundle.js", "/api/docs/assets/swagger-ui.css"} <= set(
        loaded
    )
    for url in loaded:
        if url.startswith("data:"):
            continue
        got = c.get(url)
        assert got.status_code == 200 and len(got.content) > 10_000, url
        assert "http" not in got.headers["content-type"]
    assert "SwaggerUIBundle" in c.get("/api/docs/assets/swagger-ui-bundle.js").text
    assert client_for(app).get("/api/docs/assets/swagger-ui.css").status_code == 401
    assert c.get("/api/docs/assets/index.html").status_code == 404
    assert c.get("/api/docs/assets/..%2Fcore.py").status_code == 404
    spec = c.get("/api/openapi.json").json()
    assert spec["info"]["title"] == "culvert-vision archive"
    assert {"/api/reviews", "/api/admin/users", "/api/push"} <= set(spec["paths"])
    review_in = spec["components"]["schemas"]["ReviewIn"]
    assert set(review_in["required"]) == {"finding_id", "verdict"}
    # the pages stay out of the description; their content policy still allows no script
    assert "/login" not in spec["paths"]
    assert "script-src" not in c.get("/").headers["Content-Security-Policy"]


def test_our_errors_map_by_type_and_a_bug_is_a_500(app: Any) -> None:
    from fastapi.testclient import TestClient

    c = client_for(app, "admin")
    assert c.get("/api/inspections/999").status_code == 404  # NotFound
    assert c.get("/api/culverts/no-such-culvert").status_code == 404
    assert client_for(app, "rev1").get("/api/reviews/999").status_code == 404

    def mistyped() -> Any:
        return {}["no such key"]

    app.add_api_route("/api/test-mistyped-key", mistyped)
    try:
        raw = TestClient(app, base_url="https://testserver", raise_server_exceptions=False)
        raw.cookies = c.cookies
        assert raw.get("/api/test-mistyped-key").status_code == 500
    finally:
        app.router.routes.pop()


def test_every_response_carries_the_security_headers_and_keeps_its_own_policy(app: Any) -> None:
    """The headers middleware (plain ASGI): fixed ones on every response, pages and errors
    included; a route's own content policy (the API docs) kept."""
    c = client_for(app, "rev1")
    docs, page, missing = c.get("/api/docs"), c.get("/"), c.get("/culverts/nonesuch")
    for r in (docs, page, missing, client_for(app).get("/login")):
        assert r.headers["X-Content-Type-Options"] == "nosniff"
        assert r.headers["X-Frame-Options"] == "DENY"
        assert r.headers["Referrer-Policy"] == "same-origin"
        assert len(r.headers.get_list("Content-Security-Policy")) == 1
    assert page.headers["Cache-Control"] == "no-store" and missing.status_code == 404
    assert "'sha256-" in docs.headers["Content-Security-Policy"]  # the docs' own, not ours
