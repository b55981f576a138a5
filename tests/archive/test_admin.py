"""The admin page and ``/api/admin/``: an admin lists, creates and changes accounts, disables
and enables them (a disabled user's session ends at once, their reviews stay), resets
passwords, creates and revokes robot tokens (shown once, kept hashed, last use noted), every
change in the audit log. Everyone else gets 403 on every admin route (robot tokens too; no
session: sign-in / 401), forms without their CSRF token are refused, an admin cannot lock
themselves out and the last admin stays, markup in names stays text."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select
from web_helpers import PASSWORDS, ROLES, client_for, csrf_of, hostile_run, sign_in

from culvert_vision.archive import models as m
from culvert_vision.archive.culverts import add_culvert, parse_spec
from culvert_vision.archive.db import Archive, init_archive
from culvert_vision.archive.importer import import_run
from culvert_vision.archive.services import admin
from culvert_vision.archive.services.accounts import create_token, hash_password, sha256_hex
from culvert_vision.archive.web.app import create_app

MARKUP = '<script>alert("pwned")</script><img src=x onerror=alert(1)>'
NEW_PASSWORD = "a-brand-new-password"

PAGE_POSTS = [
    "/admin/users",
    "/admin/users/1",
    "/admin/users/1/disable",
    "/admin/users/1/enable",
    "/admin/users/1/password",
    "/admin/tokens",
    "/admin/tokens/1/revoke",
]
API_GETS = ["/api/admin/users", "/api/admin/tokens", "/api/admin/audit"]
API_CHANGES = [
    ("POST", "/api/admin/users", {"username": "x1", "password": NEW_PASSWORD, "role": "admin"}),
    ("PATCH", "/api/admin/users/1", {"role": "reviewer"}),
    ("POST", "/api/admin/users/1/password", {"password": NEW_PASSWORD}),
    ("POST", "/api/admin/tokens", {"name": "evil-bot"}),
    ("DELETE", "/api/admin/tokens/1", None),
]


@pytest.fixture(scope="module")
def hashes() -> dict[str, str]:
    """The accounts' argon2 hashes, made once (each costs a tenth of a second on purpose)."""
    return {name: hash_password(pw) for name, pw in PASSWORDS.items()}


@pytest.fixture
def arch(db_url: str, tmp_path: Path, hashes: dict[str, str]) -> Iterator[Archive]:
    """An archive with a culvert, every account of ROLES and one robot token (on SQLite and
    on PostgreSQL)."""
    a = init_archive(db_url, tmp_path / "store")
    with a.session() as s:
        add_culvert(
            s,
            parse_spec(
                {"id": "synthetic", "name": "Synthetic", "length_m": 12.0, "diameter_m": 1.2}
            ),
        )
        for name, (role, group) in ROLES.items():
            s.add(
                m.User(username=name, password_hash=hashes[name], role=role, reviewer_group=group)
            )
        create_token(s, "spot-01")
    yield a
    a.dispose()


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return hostile_run(tmp_path_factory.mktemp("admin-runs"))


def _uid(a: Archive, name: str) -> int:
    with a.session() as s:
        uid = s.scalar(select(m.User.id).where(m.User.username == name))
        assert uid is not None
        return int(uid)


def _audit(a: Archive) -> list[tuple[str, str, str]]:
    with a.session() as s:
        rows = s.scalars(select(m.AuditEntry).order_by(m.AuditEntry.id)).all()
        return [(r.actor_name, r.action, r.target) for r in rows]


def _page_token(c: Any) -> str:
    return csrf_of(c.get("/admin").text)


def _api_token(c: Any) -> str:
    return str(c.get("/api/me").json()["csrf_token"])


def _call(c: Any, method: str, url: str, body: Any, **kw: Any) -> Any:
    return (
        c.request(method, url, json=body, **kw)
        if body is not None
        else c.request(method, url, **kw)
    )


def test_admin_creates_changes_and_lists_users_and_every_change_is_audited(
    arch: Archive,
) -> None:
    app = create_app(arch)
    c = client_for(app, "admin")
    page = c.get("/admin")
    assert page.status_code == 200 and 'id="users"' in page.text
    for name in ROLES:
        assert f'id="user-{name}"' in page.text
    r = c.post(
        "/admin/users",
        data={
            "username": "Rev3",
            "password": "reviewer-three-pw",
            "role": "reviewer",
            "group": "SME",
            "display_name": "Reviewer Three",
            "csrf_token": csrf_of(page.text),
        },
        follow_redirects=False,
    )
    assert r.status_code == 303 and r.headers["location"].startswith("/admin?done=created")
    assert "User rev3 created." in c.get(r.headers["location"]).text
    rev3 = client_for(app)
    sign_in(rev3, "rev3", "reviewer-three-pw")
    assert rev3.get("/api/me").json() == {
        "username": "rev3",
        "role": "reviewer",
        "group": "SME",
        "csrf_token": rev3.get("/api/me").json()["csrf_token"],
    }
    uid = _uid(arch, "rev3")
    r = c.post(
        f"/admin/users/{uid}",
        data={"role": "inspector", "group": "", "csrf_token": _page_token(c)},
        follow_redirects=False,
    )
    assert r.status_code == 303
    me = rev3.get("/api/me").json()  # the session goes on with the new role
    assert me["role"] == "inspector" and me["group"] is None
    users = {u["username"]: u for u in c.get("/api/admin/users").json()}
    assert (
        users["rev3"]["role"] == "inspector" and users["rev3"]["display_name"] == "Reviewer Three"
    )
    assert "password_hash" not in users["rev3"]
    # a taken name, an unknown role, a short password: the page again with the reason, no row
    for bad, why in (
        ({"username": "rev1", "role": "reviewer", "password": "long-enough-pw"}, "exists"),
        ({"username": "newbie", "role": "superuser", "password": "long-enough-pw"}, "role"),
        ({"username": "newbie", "role": "reviewer", "password": "short"}, "too short"),
    ):
        r = c.post("/admin/users", data={**bad, "csrf_token": _page_token(c)})
        assert r.status_code == 422 and why in r.text and 'id="admin-error"' in r.text, bad
    assert _uid(arch, "rev1") and "newbie" not in {u["username"] for u in admin_users(arch)}
    log = _audit(arch)
    assert ("admin", "user.create", "user:rev3") in log and (
        "admin",
        "user.change",
        "user:rev3",
    ) in log
    aid = _uid(arch, "admin")
    with arch.session() as s:
        change = s.scalar(select(m.AuditEntry).where(m.AuditEntry.action == "user.change"))
        assert change is not None and change.detail == {
            "role": ["reviewer", "inspector"],
            "group": ["SME", None],
        }
        assert change.actor_id == aid and change.at is not None
    assert "user.create" in c.get("/admin").text  # the audit log on the page
    assert [e["action"] for e in c.get("/api/admin/audit").json()][:2] == [
        "user.change",
        "user.create",
    ]


def admin_users(a: Archive) -> list[dict[str, Any]]:
    with a.session() as s:
        return admin.list_users(s)


def test_the_json_api_does_what_the_page_does(arch: Archive) -> None:
    c = client_for(create_app(arch), "admin")
    h = {"X-CSRF-Token": _api_token(c)}
    r = c.post(
        "/api/admin/users",
        json={"username": "api-user", "password": NEW_PASSWORD, "role": "reviewer", "group": "NAE"},
        headers=h,
    )
    assert r.status_code == 201 and r.json()["group"] == "NAE"
    uid = r.json()["id"]
    r = c.patch(f"/api/admin/users/{uid}", json={"role": "inspector", "disabled": True}, headers=h)
    assert r.status_code == 200 and r.json()["role"] == "inspector" and r.json()["disabled"]
    assert c.patch(f"/api/admin/users/{uid}", json={"password": "x"}, headers=h).status_code == 422
    assert c.patch("/api/admin/users/9999", json={"role": "admin"}, headers=h).status_code == 404
    r = c.patch(f"/api/admin/users/{uid}", json={"disabled": False}, headers=h)
    assert not r.json()["disabled"]
    r = c.post(f"/api/admin/users/{uid}/password", json={"password": "another-new-pw"}, headers=h)
    assert r.status_code == 200
    sign_in(client_for(create_app(arch)), "api-user", "another-new-pw")
    r = c.post("/api/admin/tokens", json={"name": "spot-02"}, headers=h)
    assert r.status_code == 201 and r.json()["token"].startswith("cvr_")
    tid = r.json()["id"]
    assert "token" not in next(t for t in c.get("/api/admin/tokens").json() if t["id"] == tid)
    r = c.delete(f"/api/admin/tokens/{tid}", headers=h)
    assert r.status_code == 200 and r.json()["revoked_at"]
    actions = [a for _, a, _ in _audit(arch)]
    assert actions == [
        "user.create",
        "user.change",
        "user.disable",
        "user.enable",
        "user.password",
        "token.create",
        "token.revoke",
    ]


def test_only_admins_reach_any_admin_route(arch: Archive) -> None:
    app = create_app(arch)
    n_audit, n_users = len(_audit(arch)), len(admin_users(arch))
    with arch.session() as s:
        _, robot = create_token(s, "spot-03")
    for who in ("insp", "rev1", "sme1"):
        c = client_for(app, who)
        tok = _api_token(c)
        assert c.get("/admin").status_code == 403, who
        for p in PAGE_POSTS:
            r = c.post(p, data={"csrf_token": tok, "role": "admin", "name": "x"})
            assert r.status_code == 403, (who, p)
        for p in API_GETS:
            assert c.get(p).status_code == 403, (who, p)
        for method, p, body in API_CHANGES:
            assert _call(c, method, p, body, headers={"X-CSRF-Token": tok}).status_code == 403
        assert 'href="/admin"' not in c.get("/").text  # no link to it either
    bearer = {"Authorization": f"Bearer {robot}"}
    anon = client_for(app)
    assert anon.get("/admin", headers=bearer).status_code == 403
    for p in API_GETS:
        assert anon.get(p, headers=bearer).status_code == 403
    for method, p, body in API_CHANGES:
        assert _call(anon, method, p, body, headers=bearer).status_code == 403
    for p in PAGE_POSTS:
        assert anon.post(p, data={}, headers=bearer).status_code == 403
    # no session: the page sends to sign-in, the API answers 401, no form is taken
    r = anon.get("/admin", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/login?next=/admin"
    for p in API_GETS:
        assert anon.get(p).status_code == 401
    for method, p, body in API_CHANGES:
        assert _call(anon, method, p, body).status_code == 401
    for p in PAGE_POSTS:
        r = anon.post(p, data={"role": "admin"}, follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"].startswith("/login")
    assert len(_audit(arch)) == n_audit + 0 and len(admin_users(arch)) == n_users
    with arch.session() as s:
        assert s.get(m.User, 1) is not None and s.get(m.User, 1).role == "admin"  # type: ignore[union-attr]
        assert s.get(m.ApiToken, 1).revoked_at is None  # type: ignore[union-attr]


def test_admin_forms_and_calls_without_their_csrf_token_are_refused(arch: Archive) -> None:
    app = create_app(arch)
    c = client_for(app, "admin")
    other = client_for(app, "admin")  # another session's token does not fit
    rid = _uid(arch, "rev1")
    for token in (None, "wrong", _page_token(other)):
        extra = {"csrf_token": token} if token else {}
        for p in (f"/admin/users/{rid}/disable", f"/admin/users/{rid}/password", "/admin/tokens"):
            r = c.post(p, data={"password": NEW_PASSWORD, "name": "x", **extra})
            assert r.status_code == 403 and "CSRF" in r.text, (p, token)
        r = c.patch(
            f"/api/admin/users/{rid}",
            json={"disabled": True},
            headers={**({"X-CSRF-Token": token} if token else {})},
        )
        assert r.status_code == 403
    assert _audit(arch) == []
    with arch.session() as s:
        u = s.get(m.User, rid)
        assert u is not None and not u.disabled
        assert s.scalar(select(func.count()).select_from(m.ApiToken)) == 1


def test_disabled_users_session_ends_and_their_reviews_stay(arch: Archive, small_run: Path) -> None:
    with arch.session() as s:
        import_run(s, arch.store_root, small_run, "synthetic")
    app = create_app(arch)
    c = client_for(app, "admin")
    rev = client_for(app, "rev1")
    tok = _api_token(rev)
    iid = 1
    fid = rev.get(f"/api/inspections/{iid}").json()["findings"][0]["id"]
    r = rev.post(
        "/api/reviews",
        json={"finding_id": fid, "verdict": "Confirmed", "description_score": 3},
        headers={"X-CSRF-Token": tok},
    )
    assert r.status_code == 200
    rid = _uid(arch, "rev1")
    r = c.post(
        f"/admin/users/{rid}/disable", data={"csrf_token": _page_token(c)}, follow_redirects=False
    )
    assert r.status_code == 303
    assert rev.get("/api/me").status_code == 401  # the open session is gone
    with arch.session() as s:
        assert (
            s.scalar(
                select(func.count()).select_from(m.AuthSession).where(m.AuthSession.user_id == rid)
            )
            == 0
        )
        assert (
            s.scalar(
                select(func.count())
                .select_from(m.FindingReview)
                .where(m.FindingReview.reviewer_id == rid)
            )
            == 1
        )
    fresh = client_for(app)
    page = fresh.get("/login")
    r = fresh.post(
        "/login",
        data={"username": "rev1", "password": PASSWORDS["rev1"], "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    assert r.status_code == 401
    assert "disabled" in c.get("/admin").text
    c.post(f"/admin/users/{rid}/enable", data={"csrf_token": _page_token(c)})
    again = client_for(app, "rev1")
    assert again.get("/api/reviews").json()[0]["finding_id"] == fid
    assert [a for _, a, t in _audit(arch) if t == "user:rev1"] == ["user.disable", "user.enable"]


def test_password_reset_signs_the_old_sessions_out(arch: Archive) -> None:
    app = create_app(arch)
    c = client_for(app, "admin")
    rev = client_for(app, "rev2")
    rid = _uid(arch, "rev2")
    r = c.post(
        f"/admin/users/{rid}/password",
        data={"password": NEW_PASSWORD, "csrf_token": _page_token(c)},
        follow_redirects=False,
    )
    assert r.status_code == 303
    assert rev.get("/api/me").status_code == 401
    fresh = client_for(app)
    page = fresh.get("/login")
    r = fresh.post(
        "/login",
        data={"username": "rev2", "password": PASSWORDS["rev2"], "csrf_token": csrf_of(page.text)},
        follow_redirects=False,
    )
    assert r.status_code == 401
    sign_in(client_for(app), "rev2", NEW_PASSWORD)
    # an admin resetting their own password keeps this session, not the others
    other = client_for(app, "admin")
    aid = _uid(arch, "admin")
    r = c.post(
        f"/admin/users/{aid}/password",
        data={"password": NEW_PASSWORD, "csrf_token": _page_token(c)},
        follow_redirects=False,
    )
    assert r.status_code == 303 and c.get("/admin").status_code == 200
    assert other.get("/api/me").status_code == 401
    with arch.session() as s:
        entry = s.scalar(select(m.AuditEntry).where(m.AuditEntry.target == "user:rev2"))
        assert entry is not None and NEW_PASSWORD not in str(entry.detail)


def test_an_admin_cannot_lock_themselves_out_and_the_last_admin_stays(arch: Archive) -> None:
    app = create_app(arch)
    c = client_for(app, "admin")
    aid = _uid(arch, "admin")
    r = c.post(f"/admin/users/{aid}", data={"role": "reviewer", "csrf_token": _page_token(c)})
    assert r.status_code == 422 and "own admin role" in r.text
    r = c.post(f"/admin/users/{aid}/disable", data={"csrf_token": _page_token(c)})
    assert r.status_code == 422 and "disable your own" in r.text
    h = {"X-CSRF-Token": _api_token(c)}
    assert c.patch(f"/api/admin/users/{aid}", json={"disabled": True}, headers=h).status_code == 422
    assert c.get("/api/me").json()["role"] == "admin"
    # a second admin may take the first one's role; then the second is the last admin
    c.post(
        "/api/admin/users",
        json={"username": "admin2", "password": NEW_PASSWORD, "role": "admin"},
        headers=h,
    )
    a2 = client_for(app)
    sign_in(a2, "admin2", NEW_PASSWORD)
    r = a2.patch(
        f"/api/admin/users/{aid}",
        json={"role": "inspector"},
        headers={"X-CSRF-Token": _api_token(a2)},
    )
    assert r.status_code == 200 and r.json()["role"] == "inspector"
    assert c.get("/admin").status_code == 403  # the first is no admin any more
    a2id = _uid(arch, "admin2")
    with arch.session() as s:
        with pytest.raises(admin.AdminRefused, match="last enabled admin"):
            admin.set_disabled(s, None, a2id, True)  # from the CLI
        with pytest.raises(admin.AdminRefused, match="own admin role"):
            a2 = s.get(m.User, a2id)
            assert a2 is not None
            admin.change_user(s, a2, a2id, role="reviewer")


def test_tokens_are_shown_once_kept_hashed_and_revoked(arch: Archive) -> None:
    app = create_app(arch)
    c = client_for(app, "admin")
    r = c.post("/admin/tokens", data={"name": "spot-07", "csrf_token": _page_token(c)})
    assert r.status_code == 201
    got = re.search(r'<code id="new-token">(cvr_[^<]+)</code>', r.text)
    assert got
    secret = got.group(1)
    with arch.session() as s:
        row = s.scalar(select(m.ApiToken).where(m.ApiToken.name == "spot-07"))
        assert row is not None and row.token_hash == sha256_hex(secret) and row.last_used_at is None
        tid = row.id
        assert secret not in str([(a.detail, a.target) for a in s.scalars(select(m.AuditEntry))])
    assert secret not in c.get("/admin").text  # never shown again
    bearer = {"Authorization": f"Bearer {secret}"}
    robot = client_for(app)
    assert (
        robot.post("/api/push", json={}, headers=bearer).status_code == 422
    )  # taken, bad manifest
    tokens = {t["id"]: t for t in c.get("/api/admin/tokens").json()}
    assert tokens[tid]["last_used_at"] is not None and tokens[tid]["prefix"] == secret[:12]
    r = c.post(
        f"/admin/tokens/{tid}/revoke", data={"csrf_token": _page_token(c)}, follow_redirects=False
    )
    assert r.status_code == 303
    assert robot.post("/api/push", json={}, headers=bearer).status_code == 401
    assert "revoked" in c.get("/admin").text
    assert [a for _, a, t in _audit(arch) if t == f"token:{tid}"] == [
        "token.create",
        "token.revoke",
    ]


def test_markup_in_names_and_groups_stays_text(arch: Archive) -> None:
    c = client_for(create_app(arch), "admin")
    r = c.post(
        "/admin/users",
        data={
            "username": "plain",
            "display_name": MARKUP,
            "group": "<b>SME</b>",
            "role": "reviewer",
            "password": NEW_PASSWORD,
            "csrf_token": _page_token(c),
        },
    )
    assert r.status_code == 200
    page = c.get("/admin").text
    assert "<script>alert" not in page and "<b>SME</b>" not in page and "<img src=x" not in page
    assert "&lt;script&gt;alert(&quot;pwned&quot;)&lt;/script&gt;" in page
    assert "&lt;b&gt;SME&lt;/b&gt;" in page
    # a user name with markup is refused, and the refusal shows it as text
    r = c.post(
        "/admin/users",
        data={
            "username": MARKUP,
            "role": "reviewer",
            "password": NEW_PASSWORD,
            "csrf_token": _page_token(c),
        },
    )
    assert r.status_code == 422 and "<script>alert" not in r.text and "&lt;script&gt;" in r.text
    # the message after a redirect fills in the name as text too
    assert "<script>" not in c.get("/admin", params={"done": "created", "who": MARKUP}).text


def test_a_changed_reviewer_group_shows_in_the_metrics(arch: Archive, small_run: Path) -> None:
    with arch.session() as s:
        import_run(s, arch.store_root, small_run, "synthetic")
    app = create_app(arch)
    rev = client_for(app, "rev1")
    fid = rev.get("/api/inspections/1").json()["findings"][0]["id"]
    r = rev.post(
        "/api/reviews",
        json={"finding_id": fid, "verdict": "Confirmed", "description_score": 3},
        headers={"X-CSRF-Token": _api_token(rev)},
    )
    assert r.status_code == 200
    c = client_for(app, "admin")
    assert set(c.get("/api/metrics").json()["per_group"]) == {"NAE"}
    r = c.patch(
        f"/api/admin/users/{_uid(arch, 'rev1')}",
        json={"group": "SME"},
        headers={"X-CSRF-Token": _api_token(c)},
    )
    assert r.status_code == 200
    assert set(c.get("/api/metrics").json()["per_group"]) == {"SME"}
