"""The admin page (``/admin``) and the same under ``/api/admin/``: accounts, robot tokens and
the audit log (:mod:`.admin`). Admins only: everyone else gets 403, robot tokens too; no
session: the page sends to sign-in, the API answers 401. Forms carry the session's CSRF token,
API calls its ``X-CSRF-Token`` header."""

from __future__ import annotations

from typing import Any
from urllib.parse import urlencode

from fastapi import FastAPI, Request  # routes' annotations resolve from these names
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, RedirectResponse
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import ROLES, User
from culvert_vision.archive.services import accounts, admin
from culvert_vision.archive.services.reviews import MetricsCache
from culvert_vision.archive.web.context import HttpError, WebContext, Who

#: What a redirect after a form says (a fixed text; only the user's name is filled in).
DONE = {
    "created": "User {who} created.",
    "changed": "User {who} saved.",
    "disabled": "User {who} disabled; their sessions ended (their reviews stay).",
    "enabled": "User {who} enabled.",
    "password": "The password of {who} was reset; their other sessions ended.",
    "revoked": "Token {who} revoked.",
}


def add_routes(app: FastAPI, ctx: WebContext) -> None:
    """Register this module's routes on ``app``."""
    add_page_routes(app, ctx)
    add_api_routes(app, ctx)


def admin_of(ctx: WebContext, request: Request, s: Session) -> Who:
    """The signed-in admin (401 without a session, 403 for anyone else)."""
    w = ctx.signed_in(request, s)
    if w.user is None or w.user.role != "admin":
        raise HttpError(403, "only admins manage accounts and tokens")
    return w


def regrouped(ctx: WebContext) -> None:
    """A reviewer's group or role changed: the cached metrics (kept per review state) are
    summed by group, so this app sums them again."""
    ctx.metrics = MetricsCache()


def _actor(w: Who) -> User:
    assert w.user is not None
    return w.user


def _page_data(s: Session, **shown: Any) -> dict[str, Any]:
    """What the admin page shows; ``shown``: a message, an error or a new token."""
    return {
        "message": None,
        "error": None,
        "new_token": None,
        **shown,
        "users": admin.list_users(s),
        "tokens": admin.list_tokens(s),
        "audit": admin.recent_audit(s),
        "roles": ROLES,
        "min_password": accounts.MIN_PASSWORD,
    }


def add_page_routes(app: FastAPI, ctx: WebContext) -> None:
    """The admin page and its forms (each answers with a redirect back to the page)."""

    @app.get("/admin")
    def admin_page(request: Request, done: str = "", who: str = "") -> Any:
        with ctx.reading() as s:
            w = admin_of(ctx, request, s)
            msg = DONE[done].format(who=who) if done in DONE else None
            return ctx.page(
                request, "admin.html.j2", w, title="Admin", **_page_data(s, message=msg)
            )

    def back(done: str, who: str) -> Any:
        return RedirectResponse("/admin?" + urlencode({"done": done, "who": who}), 303)

    async def run_form(request: Request, change: Any) -> Any:
        """Check the admin and the form's CSRF token, then ``change(s, admin, form)``; a
        refused change shows the page again with the reason (422)."""
        form = await ctx.form_of(request)

        def work() -> Any:
            with ctx.archive.session() as s:
                w = admin_of(ctx, request, s)
                ctx.check_csrf(w, form.get("csrf_token"))
                return change(s, w, form)

        try:
            return await run_in_threadpool(work)
        except ArchiveError as exc:
            with ctx.reading() as s:
                w = admin_of(ctx, request, s)
                return ctx.page(
                    request,
                    "admin.html.j2",
                    w,
                    422,
                    title="Admin",
                    **_page_data(s, error=str(exc)),
                )

    @app.post("/admin/users")
    async def create_user(request: Request) -> Any:
        def change(s: Session, w: Who, f: dict[str, str]) -> Any:
            u = admin.add_user(
                s,
                _actor(w),
                f.get("username", ""),
                f.get("password", ""),
                f.get("role", ""),
                group=f.get("group"),
                display_name=f.get("display_name"),
            )
            return back("created", u.username)

        return await run_form(request, change)

    @app.post("/admin/users/{user_id}")
    async def change_user(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, f: dict[str, str]) -> Any:
            kw: dict[str, Any] = {"role": f.get("role") or None}
            if "group" in f:
                kw["group"] = f["group"]
            if "display_name" in f:
                kw["display_name"] = f["display_name"]
            u = admin.change_user(s, _actor(w), user_id, **kw)
            regrouped(ctx)
            return back("changed", u.username)

        return await run_form(request, change)

    @app.post("/admin/users/{user_id}/disable")
    async def disable_user(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, _f: dict[str, str]) -> Any:
            return back("disabled", admin.set_disabled(s, _actor(w), user_id, True).username)

        return await run_form(request, change)

    @app.post("/admin/users/{user_id}/enable")
    async def enable_user(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, _f: dict[str, str]) -> Any:
            return back("enabled", admin.set_disabled(s, _actor(w), user_id, False).username)

        return await run_form(request, change)

    @app.post("/admin/users/{user_id}/password")
    async def reset_password(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, f: dict[str, str]) -> Any:
            keep = w.session.id if w.session else None
            u = admin.reset_password(s, _actor(w), user_id, f.get("password", ""), keep)
            return back("password", u.username)

        return await run_form(request, change)

    @app.post("/admin/tokens")
    async def create_token(request: Request) -> Any:
        def change(s: Session, w: Who, f: dict[str, str]) -> Any:
            row, secret = admin.add_token(s, _actor(w), f.get("name", ""))
            s.flush()
            # shown on this answer only (not a redirect: the secret is in no URL or log)
            return ctx.page(
                request,
                "admin.html.j2",
                w,
                201,
                title="Admin",
                **_page_data(s, new_token={"name": row.name, "secret": secret}),
            )

        return await run_form(request, change)

    @app.post("/admin/tokens/{token_id}/revoke")
    async def revoke_token(request: Request, token_id: int) -> Any:
        def change(s: Session, w: Who, _f: dict[str, str]) -> Any:
            row = admin.revoke(s, _actor(w), token_id)
            return back("revoked", f"{row.id} ({row.name})")

        return await run_form(request, change)


def add_api_routes(app: FastAPI, ctx: WebContext) -> None:
    """``/api/admin/``: the same actions as JSON (``X-CSRF-Token`` on every change)."""

    def read(request: Request, what: Any) -> Any:
        with ctx.reading() as s:
            admin_of(ctx, request, s)
            return what(s)

    @app.get("/api/admin/users")
    def api_users(request: Request) -> Any:
        return read(request, admin.list_users)

    @app.get("/api/admin/tokens")
    def api_tokens(request: Request) -> Any:
        return read(request, admin.list_tokens)

    @app.get("/api/admin/audit")
    def api_audit(request: Request) -> Any:
        return read(request, admin.recent_audit)

    async def run_json(request: Request, change: Any, *, body: bool = True) -> Any:
        doc = await ctx.json_of(request) if body else {}
        if not isinstance(doc, dict):
            raise HttpError(400, "send a JSON object")

        def work() -> Any:
            with ctx.archive.session() as s:
                w = admin_of(ctx, request, s)
                ctx.check_csrf(w, request.headers.get("x-csrf-token"))
                return change(s, w, doc)

        return await run_in_threadpool(work)

    def text(doc: dict[str, Any], key: str) -> str:
        v = doc.get(key, "")
        if not isinstance(v, str):
            raise ArchiveError(f"{key} must be text")
        return v

    @app.post("/api/admin/users")
    async def api_create_user(request: Request) -> Any:
        def change(s: Session, w: Who, d: dict[str, Any]) -> Any:
            u = admin.add_user(
                s,
                _actor(w),
                text(d, "username"),
                text(d, "password"),
                text(d, "role"),
                group=d.get("group"),
                display_name=d.get("display_name"),
            )
            s.flush()
            return JSONResponse(admin.user_json(u), status_code=201)

        return await run_json(request, change)

    @app.patch("/api/admin/users/{user_id}")
    async def api_change_user(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, d: dict[str, Any]) -> Any:
            unknown = set(d) - {"role", "group", "display_name", "disabled"}
            if unknown:
                raise ArchiveError(
                    f"unknown field(s) {', '.join(sorted(unknown))}: change role, group, "
                    "display_name or disabled (passwords: POST .../password)"
                )
            kw = {k: d[k] for k in ("role", "group", "display_name") if k in d}
            u = admin.change_user(s, _actor(w), user_id, **kw)
            regrouped(ctx)
            if "disabled" in d:
                if not isinstance(d["disabled"], bool):
                    raise ArchiveError("disabled must be true or false")
                u = admin.set_disabled(s, _actor(w), user_id, d["disabled"])
            return admin.user_json(u)

        return await run_json(request, change)

    @app.post("/api/admin/users/{user_id}/password")
    async def api_password(request: Request, user_id: int) -> Any:
        def change(s: Session, w: Who, d: dict[str, Any]) -> Any:
            keep = w.session.id if w.session else None
            u = admin.reset_password(s, _actor(w), user_id, text(d, "password"), keep)
            return {"id": u.id, "username": u.username, "password_reset": True}

        return await run_json(request, change)

    @app.post("/api/admin/tokens")
    async def api_create_token(request: Request) -> Any:
        def change(s: Session, w: Who, d: dict[str, Any]) -> Any:
            row, secret = admin.add_token(s, _actor(w), text(d, "name"))
            s.flush()
            return JSONResponse({**admin.token_json(row), "token": secret}, status_code=201)

        return await run_json(request, change)

    @app.delete("/api/admin/tokens/{token_id}")
    async def api_revoke_token(request: Request, token_id: int) -> Any:
        def change(s: Session, w: Who, _d: dict[str, Any]) -> Any:
            return admin.token_json(admin.revoke(s, _actor(w), token_id))

        return await run_json(request, change, body=False)
