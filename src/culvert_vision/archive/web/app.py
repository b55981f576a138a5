"""The archive's web app (FastAPI, server-side Jinja2 templates, no script, no build step).

Pages (:mod:`.routes_pages`): culverts with their latest condition; a culvert with its wall
maps across inspections and the condition trend; an inspection's run report, live
(:mod:`.routes_live`); the review form; the reviewer metrics (RAR, CC, DDS per group); CSV
and JSON downloads. Everything is also JSON under ``/api/`` (:mod:`.routes_api`, described at
``/api/docs``: :mod:`.routes_docs`). The robots' ``archive push`` talks to ``/api/push``
(:mod:`.routes_push`). Admins manage accounts and robot tokens on ``/admin``
(:mod:`.routes_admin`). Each router carries who may call it (:mod:`.deps`).

Who may do what: nobody without a session (pages redirect to sign-in, the API and images
answer 401); robot tokens (``Authorization: Bearer``) only push; reviewers see and change only
their own reviews (403 otherwise); admins and inspectors read everything. Every form and every
state-changing API call with a session cookie carries the session's CSRF token. Responses
carry a content policy that allows no script, no foreign image and forms only to this site.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from fastapi import Request  # the handlers' annotations resolve from this module's names

from culvert_vision.archive.errors import Conflict, DamagedBlob, Forbidden, NotFound
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services.staging import PushError, Staging
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.web import pages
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
        secret = accounts.server_secret(s)
    return WebContext(
        archive=archive,
        cfg=cfg,
        store=BlobStore(archive.store_root),
        staging=Staging(archive.store_root / "incoming"),
        env=env,
        css=Markup(REPORT_CSS + WEB_CSS),  # our own stylesheet, kept as it is
        secret=secret,
        throttle=accounts.SignInThrottle(cfg.sign_in_limit, cfg.sign_in_window_s),
    )


def add_error_handlers(app: FastAPI, ctx: WebContext) -> None:
    """Our own errors as pages (or JSON for the API), by type only: a missing session goes to
    sign-in; :class:`NotFound` 404, :class:`Forbidden` 403, :class:`Conflict` 409,
    :class:`DamagedBlob` 500 (the store's fault, named), a refused push its own status, any
    other refusal (:class:`ArchiveError`, :class:`UserError`) 422. Anything else is a bug and
    a 500 (a mistyped dict key is no "not found"). A database that went away mid-request
    (connection dropped, server restarted, a deadlock's victim) is a 503 to send again."""
    from fastapi.responses import RedirectResponse

    async def http_error(request: Request, exc: Exception) -> Any:
        assert isinstance(exc, HttpError)
        if exc.status == 401 and not wants_json(request):
            return RedirectResponse("/login?next=" + safe_next(request.url.path), 303)
        return ctx.render_error(request, exc.status, exc.message)

    def status_of(exc: Exception) -> int:
        if isinstance(exc, NotFound):
            return 404
        if isinstance(exc, Forbidden):
            return 403
        if isinstance(exc, Conflict):
            return 409
        if isinstance(exc, DamagedBlob):
            return 500  # the server's store is damaged: no fault of the request
        if isinstance(exc, PushError):
            return exc.status
        return 422  # an ArchiveError, or e.g. a stored run the run folder reader refuses

    async def refused(request: Request, exc: Exception) -> Any:
        return ctx.render_error(request, status_of(exc), str(exc))

    async def database_gone(request: Request, exc: Exception) -> Any:
        # The connection dropped, the server restarted, a deadlock chose this transaction:
        # it was rolled back, so nothing of the request was kept and it may be sent again.
        first = str(getattr(exc, "orig", exc)).strip().splitlines()[:1]
        resp = ctx.render_error(
            request,
            503,
            "the archive's database could not finish this request "
            f"({first[0] if first else type(exc).__name__}); nothing of it was kept: "
            "send it again in a moment",
        )
        resp.headers["Retry-After"] = "2"
        return resp

    from sqlalchemy.exc import OperationalError

    app.add_exception_handler(HttpError, http_error)
    app.add_exception_handler(UserError, refused)  # ArchiveError and its kinds are UserErrors
    app.add_exception_handler(OperationalError, database_gone)


class SecurityHeaders:
    """The security headers on every response (a content policy unless the route set one,
    ``no-store`` unless it set its own caching). Plain ASGI: Starlette's ``@app.middleware``
    (BaseHTTPMiddleware) runs every request through an extra task and stream, a cost each
    request paid."""

    FIXED = (
        (b"x-content-type-options", b"nosniff"),
        (b"referrer-policy", b"same-origin"),
        (b"x-frame-options", b"DENY"),
    )
    DEFAULTS = ((b"content-security-policy", CSP.encode()), (b"cache-control", b"no-store"))

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(message: Any) -> None:
            if message["type"] == "http.response.start":
                fixed = {k for k, _ in self.FIXED}
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() not in fixed]
                have = {k.lower() for k, _ in headers}
                headers += [(k, v) for k, v in self.DEFAULTS if k not in have]
                message = {**message, "headers": headers + list(self.FIXED)}
            await send(message)

        await self.app(scope, receive, with_headers)


def add_security_headers(app: FastAPI) -> None:
    app.add_middleware(SecurityHeaders)


def create_app(archive: Archive, config: WebConfig | None = None) -> FastAPI:
    """The app over an open archive (see the module docstring)."""
    try:
        from fastapi import FastAPI
    except ModuleNotFoundError as exc:
        raise MissingExtraError("archive", "the archive's web app", exc.name) from exc
    from culvert_vision.archive.web import (
        routes_admin,
        routes_api,
        routes_docs,
        routes_live,
        routes_pages,
        routes_push,
    )

    app = FastAPI(
        title="culvert-vision archive",
        summary="Culverts, inspections, reviews and pushes of the inspection archive",
        docs_url=None,  # served to signed-in users by routes_docs
        redoc_url=None,
        openapi_url=None,
    )
    app.state.ctx = make_context(archive, config)
    add_error_handlers(app, app.state.ctx)
    add_security_headers(app)
    for router in (
        routes_pages.public_router,
        routes_pages.router,
        routes_live.router,
        routes_api.router,
        routes_docs.router,
        routes_push.router,
        routes_admin.pages_router,
        routes_admin.api_router,
    ):
        app.include_router(router)
    return app


#: How ``serve(workers=N)`` hands its configuration to the worker processes uvicorn starts
#: (each builds its own app and engine: nothing is shared between them but the database and
#: the store, so every guarantee rests on the database's transactions, not on this process).
CONFIG_ENV = "CULVERT_VISION_ARCHIVE_WEB_CONFIG"


def app_from_env() -> FastAPI:
    """The app of one worker process: the archive at ``$CULVERT_VISION_ARCHIVE_DB`` and the
    :class:`WebConfig` fields in ``$CULVERT_VISION_ARCHIVE_WEB_CONFIG`` (JSON)."""
    import json
    import os

    from culvert_vision.archive.db import DB_ENV, open_archive
    from culvert_vision.archive.services.staging import Limits

    doc = json.loads(os.environ.get(CONFIG_ENV, "{}"))
    config = WebConfig(**{**doc, "limits": Limits(**doc.get("limits", {}))})
    return create_app(open_archive(os.environ[DB_ENV]), config)


#: How long an idle keep-alive connection stays open. Longer than the clients' own idle expiry
#: (httpx, which ``archive push`` uses: 5 s; browsers about 10 s and more): with uvicorn's 5 s
#: both ends closed at once, and a request sent on a connection the server was just closing
#: was reset (the load benchmark: 10 reviewers' requests in one run on a loaded machine).
KEEP_ALIVE_S = 20

#: How long ``serve(workers=N)``'s supervisor waits for a busy worker's answer before it
#: replaces the worker (uvicorn's default is 5 s).
WORKER_HEALTHCHECK_S = 60


def serve(
    archive: Archive,
    host: str,
    port: int,
    config: WebConfig | None = None,
    *,
    workers: int = 1,
) -> None:
    """Run the app with uvicorn until interrupted; ``workers`` > 1 runs that many worker
    processes (each opens the archive itself, see :func:`app_from_env`)."""
    import uvicorn

    common: dict[str, Any] = {
        "host": host,
        "port": port,
        "log_level": "info",
        "proxy_headers": False,
        "server_header": False,
        "timeout_keep_alive": KEEP_ALIVE_S,
    }
    if workers <= 1:
        uvicorn.run(create_app(archive, config), **common)
        return
    import dataclasses
    import json
    import os

    from culvert_vision.archive.db import DB_ENV

    os.environ[DB_ENV] = archive.engine.url.render_as_string(hide_password=False)
    os.environ[CONFIG_ENV] = json.dumps(dataclasses.asdict(config or WebConfig()))
    archive.dispose()  # the workers open their own
    import inspect

    if "timeout_worker_healthcheck" in inspect.signature(uvicorn.Config).parameters:
        # uvicorn's supervisor kills a worker that does not answer its ping within 5 s (the
        # default), and a worker busy on a saturated machine (an import's image encoding
        # holding the GIL, a CPU shared with other work) misses it: the load benchmark saw
        # three workers killed in 60 s, every request in flight on them cut. A minute still
        # replaces a worker that is truly hung.
        common["timeout_worker_healthcheck"] = WORKER_HEALTHCHECK_S
    uvicorn.run(
        "culvert_vision.archive.web.app:app_from_env", factory=True, workers=workers, **common
    )


__all__ = ["WebConfig", "app_from_env", "create_app", "make_context", "serve"]
