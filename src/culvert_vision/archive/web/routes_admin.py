"""The admin page (``/admin``) and the same under ``/api/admin/``: accounts, robot tokens and
the audit log (:mod:`..services.admin`). Admins only (:data:`.deps.admin_user`, on the
router): everyone else gets 403, robot tokens too; no session: the page sends to sign-in, the
API answers 401. Forms carry the session's CSRF token, API calls its ``X-CSRF-Token`` header."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError, NotFound
from culvert_vision.archive.models import ROLES, User
from culvert_vision.archive.services import accounts, admin
from culvert_vision.archive.services.reviews import MetricsCache
from culvert_vision.archive.web import schemas as sc
from culvert_vision.archive.web.context import WebContext, Who, user_of
from culvert_vision.archive.web.deps import (
    ApiChange,
    BoundedJsonRoute,
    admin_user,
    context,
    csrf_form,
)

#: What a redirect after a form says (a fixed text; only the user's name is filled in).
DONE = {
    "created": "User {who} created.",
    "changed": "User {who} saved.",
    "disabled": "User {who} disabled; their sessions ended (their reviews stay).",
    "enabled": "User {who} enabled.",
    "password": "The password of {who} was reset; their other sessions ended.",
    "revoked": "Token {who} revoked.",
}

pages_router = APIRouter(prefix="/admin", dependencies=[Depends(admin_user)], tags=["admin"])
api_router = APIRouter(
    prefix="/api/admin",
    dependencies=[Depends(admin_user)],
    tags=["admin"],
    route_class=BoundedJsonRoute,
)


def regrouped(ctx: WebContext) -> None:
    """A reviewer's group or role changed: the cached metrics (kept per review state) are
    summed by group, so this app sums them again."""
    ctx.metrics = MetricsCache()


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


@pages_router.get("")
def admin_page(
    request: Request,
    done: str = "",
    who: str = "",
    w: Who = Depends(admin_user),
    ctx: WebContext = Depends(context),
) -> Any:
    msg = DONE[done].format(who=who) if done in DONE else None
    with ctx.reading() as s:
        return ctx.page(request, "admin.html.j2", w, title="Admin", **_page_data(s, message=msg))


def back(done: str, who: str) -> Any:
    return RedirectResponse("/admin?" + urlencode({"done": done, "who": who}), 303)


#: A form's change: (session, the admin, the form's fields) -> the answer.
Change = Callable[[Session, Who, dict[str, str]], Any]


async def run_form(
    request: Request, ctx: WebContext, w: Who, form: dict[str, str], change: Change
) -> Any:
    """``change(s, admin, form)`` in a transaction; a refused change shows the page again
    with the reason (422); an unknown user or token is a 404."""

    def work() -> Any:
        with ctx.archive.session() as s:
            return change(s, w, form)

    try:
        return await run_in_threadpool(work)
    except NotFound:
        raise
    except ArchiveError as exc:
        with ctx.reading() as s:
            return ctx.page(
                request, "admin.html.j2", w, 422, title="Admin", **_page_data(s, error=str(exc))
            )


class Form:
    """What every admin form route takes: the request, the app, the admin, the checked form."""

    def __init__(
        self,
        request: Request,
        w: Who = Depends(admin_user),
        form: dict[str, str] = Depends(csrf_form),
        ctx: WebContext = Depends(context),
    ) -> None:
        self.request, self.w, self.form, self.ctx = request, w, form, ctx

    async def run(self, change: Change) -> Any:
        return await run_form(self.request, self.ctx, self.w, self.form, change)


@pages_router.post("/users")
async def create_user(f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, form: dict[str, str]) -> Any:
        u = admin.add_user(
            s,
            user_of(w),
            form.get("username", ""),
            form.get("password", ""),
            form.get("role", ""),
            group=form.get("group"),
            display_name=form.get("display_name"),
        )
        return back("created", u.username)

    return await f.run(change)


@pages_router.post("/users/{user_id}")
async def change_user(user_id: int, f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, form: dict[str, str]) -> Any:
        kw: dict[str, Any] = {"role": form.get("role") or None}
        if "group" in form:
            kw["group"] = form["group"]
        if "display_name" in form:
            kw["display_name"] = form["display_name"]
        u = admin.change_user(s, user_of(w), user_id, **kw)
        regrouped(f.ctx)
        return back("changed", u.username)

    return await f.run(change)


@pages_router.post("/users/{user_id}/disable")
async def disable_user(user_id: int, f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, _form: dict[str, str]) -> Any:
        return back("disabled", admin.set_disabled(s, user_of(w), user_id, True).username)

    return await f.run(change)


@pages_router.post("/users/{user_id}/enable")
async def enable_user(user_id: int, f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, _form: dict[str, str]) -> Any:
        return back("enabled", admin.set_disabled(s, user_of(w), user_id, False).username)

    return await f.run(change)


@pages_router.post("/users/{user_id}/password")
async def reset_password(user_id: int, f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, form: dict[str, str]) -> Any:
        keep = w.session.id if w.session else None
        u = admin.reset_password(s, user_of(w), user_id, form.get("password", ""), keep)
        return back("password", u.username)

    return await f.run(change)


@pages_router.post("/tokens")
async def create_token(f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, form: dict[str, str]) -> Any:
        row, secret = admin.add_token(s, user_of(w), form.get("name", ""))
        s.flush()
        # shown on this answer only (not a redirect: the secret is in no URL or log)
        return f.ctx.page(
            f.request,
            "admin.html.j2",
            w,
            201,
            title="Admin",
            **_page_data(s, new_token={"name": row.name, "secret": secret}),
        )

    return await f.run(change)


@pages_router.post("/tokens/{token_id}/revoke")
async def revoke_token(token_id: int, f: Form = Depends()) -> Any:
    def change(s: Session, w: Who, _form: dict[str, str]) -> Any:
        row = admin.revoke(s, user_of(w), token_id)
        return back("revoked", f"{row.id} ({row.name})")

    return await f.run(change)


# -- /api/admin/ -------------------------------------------------------------------------------
@api_router.get("/users", response_model=list[sc.UserOut])
def api_users(ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        return admin.list_users(s)


@api_router.get("/tokens", response_model=list[sc.TokenOut])
def api_tokens(ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        return admin.list_tokens(s)


@api_router.get("/audit", response_model=list[sc.AuditRow])
def api_audit(ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        return admin.recent_audit(s)


@api_router.post("/users", response_model=sc.UserOut, status_code=201)
async def api_create_user(body: sc.UserIn, tx: ApiChange = Depends()) -> Any:
    def work(s: Session, actor: User) -> Any:
        u = admin.add_user(
            s,
            actor,
            body.username,
            body.password,
            body.role,
            group=body.group,
            display_name=body.display_name,
        )
        s.flush()
        return admin.user_json(u)

    return await tx.run(work)


@api_router.patch("/users/{user_id}", response_model=sc.UserOut)
async def api_change_user(user_id: int, body: sc.UserChange, tx: ApiChange = Depends()) -> Any:
    """What the body gives changes (and nothing else)."""
    given = body.model_fields_set

    def work(s: Session, actor: User) -> Any:
        kw = {k: getattr(body, k) for k in ("role", "group", "display_name") if k in given}
        u = admin.change_user(s, actor, user_id, **kw)
        regrouped(tx.ctx)
        if body.disabled is not None:
            u = admin.set_disabled(s, actor, user_id, body.disabled)
        return admin.user_json(u)

    return await tx.run(work)


@api_router.post("/users/{user_id}/password", response_model=sc.PasswordReset)
async def api_password(user_id: int, body: sc.PasswordIn, tx: ApiChange = Depends()) -> Any:
    """A new password; the user's other sessions end (the caller's own stays)."""
    keep = tx.w.session.id if tx.w.session else None

    def work(s: Session, actor: User) -> Any:
        u = admin.reset_password(s, actor, user_id, body.password, keep)
        return {"id": u.id, "username": u.username, "password_reset": True}

    return await tx.run(work)


@api_router.post("/tokens", response_model=sc.NewToken, status_code=201)
async def api_create_token(body: sc.TokenIn, tx: ApiChange = Depends()) -> Any:
    """A robot token; its secret is in this answer only."""

    def work(s: Session, actor: User) -> Any:
        row, secret = admin.add_token(s, actor, body.name)
        s.flush()
        return {**admin.token_json(row), "token": secret}

    return await tx.run(work)


@api_router.delete("/tokens/{token_id}", response_model=sc.TokenOut)
async def api_revoke_token(token_id: int, tx: ApiChange = Depends()) -> Any:
    return await tx.run(lambda s, actor: admin.token_json(admin.revoke(s, actor, token_id)))
