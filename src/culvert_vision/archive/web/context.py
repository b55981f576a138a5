"""What every route of the archive's web app shares: its configuration, the caller of a
request (a signed-in user, or a robot token), read-only sessions, CSRF checks, rendering a page
and reading a form or a JSON body with their limits."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from fastapi import Request
from sqlalchemy.orm import Session

from culvert_vision.archive.cache import StateCache
from culvert_vision.archive.models import ApiToken, AuthSession, User
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services.reviews import MetricsCache
from culvert_vision.archive.services.staging import Limits, Staging
from culvert_vision.archive.store import BlobStore

if TYPE_CHECKING:
    import jinja2
    from fastapi import Response
    from markupsafe import Markup

    from culvert_vision.archive.db import Archive

WEB_TEMPLATES = ("culvert_vision.archive.web", "templates")
CSP = (
    "default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; "
    "form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
)
LOGIN_COOKIE = "cv_login"
MAX_FORM_BYTES = 2 * 1024 * 1024
MAX_JSON_BYTES = 16 * 1024 * 1024
PER_PAGE = 100  # culverts a list page shows (an owner may have thousands)

WEB_CSS = """
nav.top{display:flex;gap:16px;align-items:center;background:#173a5a;color:#fff;padding:8px 28px;
font-size:14px}
nav.top a{color:#fff;text-decoration:none}nav.top a:hover{text-decoration:underline}
nav.top .me{margin-left:auto;opacity:.9}
nav.top form{display:inline;margin:0}
button,.btn{font:inherit;padding:5px 14px;border-radius:6px;border:1px solid var(--accent);
background:var(--accent);color:#fff;cursor:pointer}
button.link{background:none;border:none;color:#fff;padding:0;text-decoration:underline}
input[type=text],input[type=password],textarea,select{font:inherit;padding:4px 6px;
border:1px solid var(--line);border-radius:4px}
textarea{width:100%;min-height:2.4em}
.err{background:#fde8e8;border:1px solid #e0a0a0;color:#7a1c1c;padding:8px 12px;border-radius:6px}
.ok{background:#e7f5ea;border:1px solid #9fd0aa;color:#1d5a2b;padding:8px 12px;border-radius:6px}
.scene{background:var(--card);border:1px solid var(--line);border-radius:10px;margin:16px 0;
padding:12px 16px}
.scene img.frame{max-width:480px;width:100%;border-radius:6px;border:1px solid var(--line)}
.rv{display:grid;grid-template-columns:minmax(0,2fr) minmax(0,3fr);gap:12px;
border-top:1px solid var(--line);padding:10px 0}
.rv img.thumb{width:200px;border-radius:4px;border:1px solid var(--line)}
fieldset{border:1px solid var(--line);border-radius:6px;margin:4px 0}
.st{display:inline-block;padding:1px 8px;border-radius:11px;font-size:12px;font-weight:600;
color:#fff;white-space:nowrap}
svg.trend{width:100%;max-width:700px;height:auto;background:#fff;border:1px solid var(--line);
border-radius:6px}
svg.trend .c{fill:none;stroke:#c82828;stroke-width:2}svg.trend .g{fill:none;stroke:#7b2cbf;
stroke-width:2;stroke-dasharray:5 3}svg.trend text{font-size:11px;fill:#5b6676}
"""


@dataclass(frozen=True)
class WebConfig:
    """``secure_cookies``: mark the session cookie Secure (browsers keep sending it over
    http://127.0.0.1 and localhost; for plain http elsewhere, put TLS in front or turn it
    off knowingly)."""

    secure_cookies: bool = True
    session_hours: float = accounts.SESSION_HOURS
    limits: Limits = field(default_factory=Limits)
    #: failed sign-ins a (user name, client) pair gets within the window before it waits
    sign_in_limit: int = 5
    sign_in_window_s: float = 900.0

    @property
    def cookie_name(self) -> str:
        # __Host-: only this origin, path /, Secure: a sibling site cannot plant one
        return "__Host-cv_session" if self.secure_cookies else "cv_session"


@dataclass
class Who:
    """The caller of one request: a signed-in user (with the session), or a robot token."""

    user: User | None = None
    session: AuthSession | None = None
    token: ApiToken | None = None


class HttpError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def user_of(w: Who) -> User:
    """The user of a signed-in caller (:func:`.deps.current_user`)."""
    if w.user is None:
        raise HttpError(401, "sign in first")
    return w.user


def wants_json(request: Request) -> bool:
    """API and image requests get JSON errors (and 401, not a redirect to sign in)."""
    return request.url.path.startswith(("/api/", "/images/"))


@dataclass
class WebContext:
    """One app's shared parts; the routes take it instead of globals."""

    archive: Archive
    cfg: WebConfig
    store: BlobStore
    staging: Staging
    env: jinja2.Environment
    css: Markup
    secret: bytes
    throttle: accounts.SignInThrottle
    metrics: MetricsCache = field(default_factory=MetricsCache)
    #: page parts the same for every user, by the state they were made from (the culvert page)
    parts: StateCache[Any] = field(default_factory=StateCache)

    @contextmanager
    def reading(self) -> Iterator[Session]:
        """A read-only session for GET requests: on SQLite a deferred transaction, which
        never waits for an import's write lock (WAL lets it read meanwhile)."""
        with (
            self.archive.engine.connect().execution_options(sqlite_begin="DEFERRED") as conn,
            Session(bind=conn) as s,
        ):
            yield s

    def who_of(self, request: Request, s: Session) -> Who:
        header = request.headers.get("authorization")
        if header:
            scheme, _, cred = header.partition(" ")
            if scheme.lower() != "bearer":
                raise HttpError(401, "use 'Authorization: Bearer <token>'")
            tok = accounts.token_of_secret(s, cred.strip())
            if tok is None:
                raise HttpError(401, "unknown or revoked token")
            return Who(token=tok)
        got = accounts.session_of_cookie(s, request.cookies.get(self.cfg.cookie_name), self.secret)
        return Who() if got is None else Who(user=got[0], session=got[1])

    def check_csrf(self, w: Who, given: str | None) -> None:
        if w.session is None or not accounts.csrf_ok(w.session.csrf_token, given):
            raise HttpError(403, "the form's CSRF token is missing or wrong: reload the page")

    def page(
        self, request: Request, name: str, w: Who | None, status: int = 200, **ctx: Any
    ) -> Any:
        from fastapi.responses import HTMLResponse

        html = self.env.get_template(name).render(
            css=self.css,
            csp=CSP,
            me=w.user if w else None,
            csrf=w.session.csrf_token if w and w.session else "",
            path=request.url.path,
            **ctx,
        )
        return HTMLResponse(html, status_code=status)

    def render_error(self, request: Request, status: int, message: str) -> Any:
        from fastapi.responses import JSONResponse

        if wants_json(request) or status not in (400, 403, 404, 413, 415, 422, 429):
            return JSONResponse({"detail": message}, status_code=status)
        return self.page(request, "error.html.j2", None, status, title="Error", message=message)

    async def form_of(self, request: Request) -> dict[str, str]:
        """A posted form's text fields (no files), its size bounded."""
        ctype = request.headers.get("content-type", "")
        if not ctype and request.headers.get("content-length", "0") == "0":
            return {}  # an empty form (it will lack its CSRF token)
        if not ctype.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
            raise HttpError(415, "send the form as application/x-www-form-urlencoded")
        length = request.headers.get("content-length", "")
        if not length.isdigit() or int(length) > MAX_FORM_BYTES:
            raise HttpError(413, f"a form is at most {MAX_FORM_BYTES // 1024} KiB, with its length")
        form = await request.form(max_files=0, max_fields=5000)
        return {k: v for k, v in form.items() if isinstance(v, str)}


def client_host(request: Request) -> str:
    return request.client.host if request.client else ""


def safe_next(nxt: str) -> str:
    """A same-site path to return to after signing in (never another host)."""
    if not nxt.startswith("/") or nxt.startswith("//") or "\\" in nxt or nxt.startswith("/login"):
        return "/"
    return nxt


def set_cookie(resp: Response, name: str, value: str, cfg: WebConfig, *, max_age: int) -> None:
    resp.set_cookie(
        name,
        value,
        max_age=max_age,
        path="/",
        secure=cfg.secure_cookies,
        httponly=True,
        samesite="strict",
    )


def download(text: str, filename: str, media: str) -> Any:
    from fastapi.responses import Response

    return Response(
        text,
        media_type=media + ("; charset=utf-8" if media.startswith("text/") else ""),
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


def download_stream(chunks: Iterator[str], filename: str, media: str) -> Any:
    """A download sent as it is made (chunked): the first rows go out before the last are read,
    and memory does not grow with the file."""
    from fastapi.responses import StreamingResponse

    return StreamingResponse(
        chunks,
        media_type=media + ("; charset=utf-8" if media.startswith("text/") else ""),
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


def num(v: float | None) -> str:
    return "" if v is None else f"{v:.4f}"


def csv_cell(v: str) -> str:
    from culvert_vision.report.findings import _csv_safe

    return str(_csv_safe(v))
