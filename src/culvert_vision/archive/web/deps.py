"""Who may call a route, as FastAPI dependencies applied to whole routers (so a route is
private unless its router is the public one): :func:`current_user` (a signed-in user; robot
tokens 403), :func:`require_role` (one of some roles), :func:`robot_token` (a robot's bearer
token, never a session), :func:`csrf_header` / :func:`csrf_form` (the session's CSRF token on
a change), and :class:`BoundedJsonRoute`, the route class that bounds a JSON body's size and
type before FastAPI parses it into the route's Pydantic model."""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Depends, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.routing import APIRoute
from sqlalchemy.orm import Session

from culvert_vision.archive.models import ApiToken, User
from culvert_vision.archive.web.context import MAX_JSON_BYTES, HttpError, WebContext, Who, user_of

#: The tag of the routes anyone may call (signing in); every other route needs a caller.
PUBLIC = "public"


def context(request: Request) -> WebContext:
    """The app's shared parts (made once by :func:`~.app.create_app`)."""
    ctx: WebContext = request.app.state.ctx
    return ctx


def _caller(request: Request, ctx: WebContext) -> Who:
    with ctx.reading() as s:
        return ctx.who_of(request, s)


async def current_user(request: Request, ctx: WebContext = Depends(context)) -> Who:
    """The signed-in caller (401 without a session; robot tokens 403: they only push). Its
    user and session rows are detached: read their columns, query by their ids."""
    w = await run_in_threadpool(_caller, request, ctx)
    if w.token is not None:
        raise HttpError(403, "robot tokens may only push run folders (/api/push)")
    if w.user is None:
        raise HttpError(401, "sign in first")
    return w


def require_role(*roles: str, why: str) -> Callable[..., Coroutine[Any, Any, Who]]:
    """A dependency: the signed-in caller when their role is one of ``roles``, else 403
    saying ``why``. Make it once per rule (FastAPI runs one callable once per request)."""

    async def role_of(w: Who = Depends(current_user)) -> Who:
        if w.user is None or w.user.role not in roles:
            raise HttpError(403, why)
        return w

    return role_of


#: The admin pages and ``/api/admin/``.
admin_user = require_role("admin", why="only admins manage accounts and tokens")


def _robot(request: Request, ctx: WebContext) -> ApiToken:
    with ctx.archive.session() as s:  # a write: the token's last use is noted
        w = ctx.who_of(request, s)
        if w.token is None:
            raise HttpError(401, "push needs a robot token: Authorization: Bearer <token>")
        return w.token


async def robot_token(request: Request, ctx: WebContext = Depends(context)) -> ApiToken:
    """A robot's live token from ``Authorization: Bearer`` (401 otherwise, a session too)."""
    return await run_in_threadpool(_robot, request, ctx)


def csrf_header(
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
    x_csrf_token: str | None = Header(None, include_in_schema=False),
) -> Who:
    """The caller of an API change, which carries its session's ``X-CSRF-Token``."""
    ctx.check_csrf(w, x_csrf_token)
    return w


class ApiChange:
    """What an API change takes: its caller (with the CSRF header checked) and the app;
    :meth:`run` does ``work(session, user)`` in one transaction, off the event loop."""

    def __init__(self, w: Who = Depends(csrf_header), ctx: WebContext = Depends(context)) -> None:
        self.w, self.ctx = w, ctx

    async def run(self, work: Callable[[Session, User], Any]) -> Any:
        def in_session() -> Any:
            with self.ctx.archive.session() as s:
                return work(s, user_of(self.w))

        return await run_in_threadpool(in_session)


async def csrf_form(
    request: Request, w: Who = Depends(current_user), ctx: WebContext = Depends(context)
) -> dict[str, str]:
    """A posted form's fields, once its ``csrf_token`` field matches the caller's session."""
    form = await ctx.form_of(request)
    ctx.check_csrf(w, form.get("csrf_token"))
    return form


async def bounded_json(request: Request) -> None:
    """Refuse a body that is not JSON (415), over :data:`MAX_JSON_BYTES` (413) or not parsable
    (400), reading no more than the limit; the parsed body is left on the request, where
    FastAPI finds it."""
    if not request.headers.get("content-type", "").startswith("application/json"):
        raise HttpError(415, "send JSON (Content-Type: application/json)")
    too_big = HttpError(413, f"the JSON body is over {MAX_JSON_BYTES // 2**20} MiB")
    length = request.headers.get("content-length", "")
    if length.isdigit() and int(length) > MAX_JSON_BYTES:
        raise too_big
    body = bytearray()
    async for chunk in request.stream():
        body += chunk
        if len(body) > MAX_JSON_BYTES:
            raise too_big
    try:
        parsed = json.loads(bytes(body))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise HttpError(400, f"the body is not JSON ({exc})") from None
    request._body = bytes(body)  # starlette's caches: FastAPI reads the body from them
    request._json = parsed


class BoundedJsonRoute(APIRoute):
    """A route whose JSON body (its Pydantic model) passes :func:`bounded_json` first."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Any]]:
        handler = super().get_route_handler()
        if self.body_field is None:
            return handler

        async def bounded(request: Request) -> Any:
            await bounded_json(request)
            return await handler(request)

        return bounded
