"""The archive's web app (FastAPI, server-side Jinja2 templates, no script, no build step).

Pages (:mod:`.routes_pages`): culverts with their latest condition; a culvert with its wall
maps across inspections and the condition trend; an inspection's run report, live; the review
form; the reviewer metrics (RAR, CC, DDS per group); CSV and JSON downloads. Everything is
also JSON under ``/api/`` (:mod:`.routes_api`). The robots' ``archive push`` talks to
``/api/push`` (:mod:`.routes_push`). Admins manage accounts and robot tokens on ``/admin``
(:mod:`.routes_admin`).

Who may do what: nobody without a session (pages redirect to sign-in, the API and images
answer 401); robot tokens (``Authorization: Bearer``) only push; reviewers see and change only
their own reviews (403 otherwise); admins and inspectors read everything. Every form and every
state-changing API call with a session cookie carries the session's CSRF token. Responses
carry a content policy that allows no script, no foreign image and forms only to this site.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from fastapi import Request  # the handlers' annotations resolve from this module's names

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.web import auth, pages
from culvert_vision.archive.web import reviews as rv
from culvert_vision.archive.web.context import (
    CSP,
    WEB_CSS,
    WEB_TEMPLATES,
    HttpError,
    WebConfig,
    WebContext,
    safe_next,
    wants_json,
)
from culvert_vision.archive.web.pushserver import PushError, Staging
from culvert_vision.errors import MissingExtraError, UserError
from culvert_vision.report.templating import make_environment

if TYPE_CHECKING:
    from fastapi import FastAPI

    from culvert_vision.archive.db import Archive


def make_context(archive: Archive, config: WebConfig | None = None) -> WebContext:
    """The shared parts of one app: the store, push staging, templates, the cookie secret."""
    from markupsafe import Markup

    from culvert_vision.report.render import CSS as REPORT_CSS

    cfg = config or WebConfig()
    env = make_environment([WEB_TEMPLATES])
    env.globals["status_hex"] = pages.STATUS_HEX
    with archive.session() as s:
        secret = auth.server_secret(s)
    return WebContext(
        archive=archive,
        cfg=cfg,
        store=BlobStore(archive.store_root),
        staging=Staging(archive.store_root / "incoming"),
        env=env,
        css=Markup(REPORT_CSS + WEB_CSS),  # our own stylesheet, kept as it is
        secret=secret,
        throttle=auth.SignInThrottle(cfg.sign_in_limit, cfg.sign_in_window_s),
    )


def add_error_handlers(app: FastAPI, ctx: WebContext) -> None:
    """Errors as pages (or JSON for the API): a missing session goes to sign-in."""
    from fastapi.responses import RedirectResponse

    @app.exception_handler(HttpError)
    async def _http_error(request: Request, exc: HttpError) -> Any:
        if exc.status == 401 and not wants_json(request):
            return RedirectResponse("/login?next=" + safe_next(request.url.path), 303)
        return ctx.render_error(request, exc.status, exc.message)

    @app.exception_handler(rv.Forbidden)
    async def _forbidden(request: Request, exc: rv.Forbidden) -> Any:
        return ctx.render_error(request, 403, str(exc))

    @app.exception_handler(PushError)
    async def _push_error(request: Request, exc: PushError) -> Any:
        return ctx.render_error(request, exc.status, str(exc))

    @app.exception_handler(ArchiveError)
    async def _archive_error(request: Request, exc: ArchiveError) -> Any:
        return ctx.render_error(request, 422, str(exc))

    @app.exception_handler(UserError)
    async def _user_error(request: Request, exc: UserError) -> Any:
        # e.g. a stored run folder that the run folder reader refuses (RunFolderError)
        return ctx.render_error(request, 422, str(exc))

    @app.exception_handler(LookupError)
    async def _not_found(request: Request, exc: LookupError) -> Any:
        return ctx.render_error(request, 404, str(exc.args[0]) if exc.args else "not found")


def add_security_headers(app: FastAPI) -> None:
    @app.middleware("http")
    async def _headers(request: Request, call_next: Any) -> Any:
        response = await call_next(request)
        response.headers.setdefault("Content-Security-Policy", CSP)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "same-origin"
        response.headers["X-Frame-Options"] = "DENY"
        response.headers.setdefault("Cache-Control", "no-store")
        return response


def create_app(archive: Archive, config: WebConfig | None = None) -> FastAPI:
    """The app over an open archive (see the module docstring)."""
    try:
        from fastapi import FastAPI
    except ModuleNotFoundError as exc:
        raise MissingExtraError("archive", "the archive's web app", exc.name) from exc
    from culvert_vision.archive.web import routes_admin, routes_api, routes_pages, routes_push

    ctx = make_context(archive, config)
    app = FastAPI(title="culvert-vision archive", docs_url=None, redoc_url=None, openapi_url=None)
    add_error_handlers(app, ctx)
    add_security_headers(app)
    routes_pages.add_routes(app, ctx)
    routes_api.add_routes(app, ctx)
    routes_push.add_routes(app, ctx)
    routes_admin.add_routes(app, ctx)
    return app


def serve(archive: Archive, host: str, port: int, config: WebConfig | None = None) -> None:
    """Run the app with uvicorn until interrupted."""
    import uvicorn

    uvicorn.run(
        create_app(archive, config),
        host=host,
        port=port,
        log_level="info",
        proxy_headers=False,
        server_header=False,
    )


__all__ = ["WebConfig", "create_app", "make_context", "serve"]
