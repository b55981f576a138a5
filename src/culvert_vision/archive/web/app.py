"""The archive's web app (FastAPI, server-side Jinja2 templates, no script, no build step).

Pages: culverts with their latest condition; a culvert with its wall maps across inspections
and the condition trend; an inspection's run report, live; the review form; the reviewer
metrics (RAR, CC, DDS per group); CSV and JSON downloads. Everything is also JSON under
``/api/``. The robots' ``archive push`` talks to ``/api/push``.

Who may do what: nobody without a session (pages redirect to sign-in, the API and images
answer 401); robot tokens (``Authorization: Bearer``) only push; reviewers see and change only
their own reviews (403 otherwise); admins and inspectors read everything. Every form and every
state-changing API call with a session cookie carries the session's CSRF token. Responses
carry a content policy that allows no script, no foreign image and forms only to this site.
"""

from __future__ import annotations

import csv
import io
import json
import secrets
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import Query, Request  # routes' annotations are resolved from this module's names
from sqlalchemy import select
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import (
    VERDICTS,
    ApiToken,
    AuthSession,
    Blob,
    FindingReview,
    User,
)
from culvert_vision.archive.store import BlobStore
from culvert_vision.archive.web import auth, pages
from culvert_vision.archive.web import reviews as rv
from culvert_vision.archive.web.pushserver import Limits, PushError, Receiver, Staging
from culvert_vision.errors import UserError
from culvert_vision.report.templating import make_environment

if TYPE_CHECKING:
    from fastapi import FastAPI, Response

    from culvert_vision.archive.db import Archive

WEB_TEMPLATES = ("culvert_vision.archive.web", "templates")
CSP = (
    "default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; "
    "form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
)
LOGIN_COOKIE = "cv_login"
MAX_FORM_BYTES = 2 * 1024 * 1024
PER_PAGE = 100  # culverts a list page shows (an owner may have thousands)

_WEB_CSS = """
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
    session_hours: float = auth.SESSION_HOURS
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


def _wants_json(request: Request) -> bool:
    return request.url.path.startswith("/api/") or request.url.path.startswith("/images/")


def create_app(archive: Archive, config: WebConfig | None = None) -> FastAPI:
    """The app over an open archive (see the module docstring)."""
    try:
        from fastapi import FastAPI
        from fastapi.concurrency import run_in_threadpool
        from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
    except ModuleNotFoundError as exc:
        raise ArchiveError(
            "the archive's web app needs the [archive] extra: pip install 'culvert-vision[archive]'"
        ) from exc
    from culvert_vision.report.render import CSS as REPORT_CSS

    cfg = config or WebConfig()
    store = BlobStore(archive.store_root)
    staging = Staging(archive.store_root / "incoming")
    from markupsafe import Markup

    env = make_environment([WEB_TEMPLATES])
    env.globals["status_hex"] = pages.STATUS_HEX
    css = Markup(REPORT_CSS + _WEB_CSS)  # our own stylesheet, kept as it is
    with archive.session() as s0:
        secret = auth.server_secret(s0)
    throttle = auth.SignInThrottle(cfg.sign_in_limit, cfg.sign_in_window_s)
    app = FastAPI(title="culvert-vision archive", docs_url=None, redoc_url=None, openapi_url=None)

    # -- plumbing ------------------------------------------------------------------------
    @contextmanager
    def reading() -> Iterator[Session]:
        """A read-only session for GET requests: on SQLite a deferred transaction, which
        never waits for an import's write lock (WAL lets it read meanwhile)."""
        with (
            archive.engine.connect().execution_options(sqlite_begin="DEFERRED") as conn,
            Session(bind=conn) as s,
        ):
            yield s

    def who_of(request: Request, s: Session) -> Who:
        header = request.headers.get("authorization")
        if header:
            scheme, _, cred = header.partition(" ")
            if scheme.lower() != "bearer":
                raise HttpError(401, "use 'Authorization: Bearer <token>'")
            tok = auth.token_of_secret(s, cred.strip())
            if tok is None:
                raise HttpError(401, "unknown or revoked token")
            return Who(token=tok)
        got = auth.session_of_cookie(s, request.cookies.get(cfg.cookie_name), secret)
        return Who() if got is None else Who(user=got[0], session=got[1])

    def signed_in(request: Request, s: Session) -> Who:
        w = who_of(request, s)
        if w.token is not None:
            raise HttpError(403, "robot tokens may only push run folders (/api/push)")
        if w.user is None:
            raise HttpError(401, "sign in first")
        return w

    def check_csrf(w: Who, given: str | None) -> None:
        if w.session is None or not auth.csrf_ok(w.session.csrf_token, given):
            raise HttpError(403, "the form's CSRF token is missing or wrong: reload the page")

    def page(request: Request, name: str, w: Who | None, status: int = 200, **ctx: Any) -> Any:
        html = env.get_template(name).render(
            css=css,
            csp=CSP,
            me=w.user if w else None,
            csrf=w.session.csrf_token if w and w.session else "",
            path=request.url.path,
            **ctx,
        )
        return HTMLResponse(html, status_code=status)

    def render_error(request: Request, status: int, message: str) -> Any:
        if _wants_json(request) or status not in (403, 404, 422, 400, 413, 415):
            return JSONResponse({"detail": message}, status_code=status)
        return page(request, "error.html.j2", None, status, title="Error", message=message)

    @app.exception_handler(HttpError)
    async def _http_error(request: Request, exc: HttpError) -> Any:
        if exc.status == 401 and not _wants_json(request):
            return RedirectResponse("/login?next=" + _safe_next(request.url.path), 303)
        return render_error(request, exc.status, exc.message)

    @app.exception_handler(rv.Forbidden)
    async def _forbidden(request: Request, exc: rv.Forbidden) -> Any:
        return render_error(request, 403, str(exc))

    @app.exception_handler(PushError)
    async def _push_error(request: Request, exc: PushError) -> Any:
        return render_error(request, exc.status, str(exc))

    @app.exception_handler(ArchiveError)
    async def _archive_error(request: Request, exc: ArchiveError) -> Any:
        return render_error(request, 422, str(exc))

    @app.exception_handler(UserError)
    async def _user_error(request: Request, exc: UserError) -> Any:
        # e.g. a stored run folder that the run folder reader refuses (RunFolderError)
        return render_error(request, 422, str(exc))

    @app.exception_handler(LookupError)
    async def _not_found(request: Request, exc: LookupError) -> Any:
        return render_error(request, 404, str(exc.args[0]) if exc.args else "not found")

    @app.middleware("http")
    async def _headers(request: Request, call_next: Any) -> Any:
        response = await call_next(request)
        response.headers.setdefault("Content-Security-Policy", CSP)
        response.headers["X-Content-Type-Options"] = "nosniff"
        response.headers["Referrer-Policy"] = "same-origin"
        response.headers["X-Frame-Options"] = "DENY"
        response.headers.setdefault("Cache-Control", "no-store")
        return response

    async def form_of(request: Request) -> dict[str, str]:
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

    async def json_of(request: Request) -> Any:
        if not request.headers.get("content-type", "").startswith("application/json"):
            raise HttpError(415, "send JSON (Content-Type: application/json)")
        body = await request.body()
        if len(body) > 16 * 1024 * 1024:
            raise HttpError(413, "the JSON body is over 16 MiB")
        try:
            return json.loads(body)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise HttpError(400, f"the body is not JSON ({exc})") from None

    # -- signing in ------------------------------------------------------------------------
    @app.get("/login")
    def login_form(request: Request, next: str = "/") -> Any:
        token = secrets.token_urlsafe(24)
        resp = page(
            request,
            "login.html.j2",
            None,
            title="Sign in",
            login_csrf=token,
            next=_safe_next(next),
            error=None,
        )
        _set_cookie(resp, LOGIN_COOKIE, token, cfg, max_age=1800)
        return resp

    @app.post("/login")
    async def login(request: Request) -> Any:
        form = await form_of(request)
        expected = request.cookies.get(LOGIN_COOKIE) or ""
        if not expected or not auth.csrf_ok(expected, form.get("csrf_token")):
            raise HttpError(403, "the sign-in form's CSRF token is missing or wrong: reload it")
        nxt = _safe_next(form.get("next") or "/")
        key = (form.get("username", "").strip().lower()[:100], _client(request))
        wait = throttle.wait_s(key, time.monotonic())
        if wait > 0:
            resp = page(
                request,
                "error.html.j2",
                None,
                429,
                title="Too many tries",
                message=f"Too many failed sign-ins: try again in {wait / 60:.0f} min.",
            )
            resp.headers["Retry-After"] = str(int(wait) + 1)
            return resp

        def check() -> auth.NewSession | None:
            with archive.session() as s:
                user = auth.authenticate(s, form.get("username", ""), form.get("password", ""))
                if user is None:
                    return None
                return auth.start_session(s, user, secret, hours=cfg.session_hours)

        new = await run_in_threadpool(check)
        if new is None:
            throttle.failed(key, time.monotonic())
            token = secrets.token_urlsafe(24)
            resp = page(
                request,
                "login.html.j2",
                None,
                401,
                title="Sign in",
                login_csrf=token,
                next=nxt,
                error="Unknown user or wrong password.",
            )
            _set_cookie(resp, LOGIN_COOKIE, token, cfg, max_age=1800)
            return resp
        throttle.succeeded(key)
        resp = RedirectResponse(nxt, 303)
        _set_cookie(resp, cfg.cookie_name, new.cookie, cfg, max_age=int(cfg.session_hours * 3600))
        resp.delete_cookie(LOGIN_COOKIE, path="/")
        return resp

    @app.post("/logout")
    async def logout(request: Request) -> Any:
        form = await form_of(request)

        def end() -> None:
            with archive.session() as s:
                check_csrf(signed_in(request, s), form.get("csrf_token"))
                auth.end_session(s, request.cookies.get(cfg.cookie_name))

        await run_in_threadpool(end)
        resp = RedirectResponse("/login", 303)
        resp.delete_cookie(cfg.cookie_name, path="/", secure=cfg.secure_cookies, httponly=True)
        return resp

    # -- pages -----------------------------------------------------------------------------
    @app.get("/")
    def culverts(request: Request, q: str = "", page_no: int = Query(1, alias="page", ge=1)) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            total = pages.count_culverts(s, q or None)
            rows = pages.culverts_page(
                s, q=q or None, offset=(page_no - 1) * PER_PAGE, limit=PER_PAGE
            )
            return page(
                request,
                "culverts.html.j2",
                w,
                title="Culverts",
                culverts=rows,
                q=q,
                page_no=page_no,
                pages=max(1, -(-total // PER_PAGE)),
                total=total,
            )

    @app.get("/culverts/{culvert_id}")
    def culvert(request: Request, culvert_id: str) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            data = pages.culvert_page(s, culvert_id)
            maps = pages.wall_maps(data)
            return page(
                request,
                "culvert.html.j2",
                w,
                title=data["culvert"]["name"],
                c=data,
                maps=maps,
                trend=pages.condition_trend(data),
            )

    @app.get("/inspections/{inspection_id}")
    def inspection(request: Request, inspection_id: int) -> Any:
        from culvert_vision.archive.web.live import live_report

        with reading() as s:
            w = signed_in(request, s)
            insp = pages.get_inspection(s, inspection_id)
            html = live_report(
                insp,
                store,
                env,
                "inspection.html.j2",
                csp=CSP,
                me=w.user,
                csrf=w.session.csrf_token if w.session else "",
                path=request.url.path,
                insp=insp,
            )
            return HTMLResponse(html)

    @app.get("/inspections/{inspection_id}/review")
    def review_form(request: Request, inspection_id: int, saved: int = 0) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            data = pages.review_page(s, inspection_id, w.user.id)
            return page(
                request,
                "review.html.j2",
                w,
                title="Review",
                r=data,
                can_review=rv.can_review(w.user),
                saved=saved,
                verdicts=VERDICTS,
            )

    @app.post("/inspections/{inspection_id}/review")
    async def review_save(request: Request, inspection_id: int) -> Any:
        form = await form_of(request)

        def save() -> int:
            with archive.session() as s:
                w = signed_in(request, s)
                check_csrf(w, form.get("csrf_token"))
                assert w.user is not None
                data = pages.review_page(s, inspection_id, w.user.id)
                n = 0
                for sc in data["scenes"]:
                    for f in sc["findings"]:
                        verdict = form.get(f"verdict-{f['id']}", "")
                        if not verdict:
                            continue
                        rv.save_finding_review(
                            s,
                            w.user,
                            f["id"],
                            verdict,
                            form.get(f"score-{f['id']}"),
                            form.get(f"comment-{f['id']}", ""),
                        )
                        n += 1
                    missed = form.get(f"missed-{sc['scene']}", "")
                    if missed in ("yes", "no"):
                        rv.save_scene_review(
                            s,
                            w.user,
                            inspection_id,
                            sc["scene"],
                            missed == "yes",
                            form.get(f"scomment-{sc['scene']}", ""),
                        )
                        n += 1
                return n

        n = await run_in_threadpool(save)
        return RedirectResponse(f"/inspections/{inspection_id}/review?saved={n}", 303)

    def metrics_data(s: Session, w: Who, inspection: int | None, culvert: str | None) -> Any:
        ids = None
        if inspection is not None:
            ids = [pages.get_inspection(s, inspection).id]
        elif culvert is not None:
            ids = [i["id"] for i in pages.culvert_page(s, culvert)["inspections"]]
        answers = rv.stored_answers(s, inspection_ids=ids)
        out = rv.metrics(answers)
        assert w.user is not None
        if rv.visible_reviewer(w.user) is not None:  # a reviewer sees only their own row
            out["per_reviewer"] = {
                k: v for k, v in out["per_reviewer"].items() if k == w.user.username
            }
        out["scope"] = {"inspection": inspection, "culvert": culvert}
        return out

    @app.get("/metrics")
    def metrics_page(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            data = metrics_data(s, w, inspection, culvert)
            return page(request, "metrics.html.j2", w, title="Reviewer metrics", mt=data)

    # -- downloads -------------------------------------------------------------------------
    @app.get("/downloads/reviews.csv")
    def reviews_csv(request: Request, inspection: int | None = None) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            answers = rv.stored_answers(
                s,
                inspection_ids=[inspection] if inspection is not None else None,
                reviewer_id=rv.visible_reviewer(w.user),
            )
            return _download(rv.sheet_csv(answers), "reviews.csv", "text/csv")

    @app.get("/downloads/metrics.csv")
    def metrics_csv(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        with reading() as s:
            data = metrics_data(s, signed_in(request, s), inspection, culvert)
        buf = io.StringIO()
        wr = csv.writer(buf)
        wr.writerow(["level", "group", "scene", "rar", "cc", "dds"])
        for g, v in data["per_group"].items():
            wr.writerow(["group", g, "", _num(v["rar"]), _num(v["cc"]), _num(v["dds"])])
        for sc in data["per_scene"]:
            wr.writerow(
                [
                    "scene",
                    sc["group"],
                    sc["scene"],
                    _num(sc["rar"]),
                    _num(sc["cc"]),
                    _num(sc["dds"]),
                ]
            )
        o = data["overall"]
        wr.writerow(["overall", "", "", _num(o["rar"]), _num(o["cc"]), _num(o["dds"])])
        return _download(buf.getvalue(), "metrics.csv", "text/csv")

    @app.get("/downloads/metrics.json")
    def metrics_json(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        with reading() as s:
            data = metrics_data(s, signed_in(request, s), inspection, culvert)
        return _download(json.dumps(data, indent=2), "metrics.json", "application/json")

    @app.get("/downloads/culverts.csv")
    def culverts_csv(request: Request) -> Any:
        with reading() as s:
            signed_in(request, s)
            rows = pages.culverts_page(s)
        buf = io.StringIO()
        wr = csv.writer(buf)
        wr.writerow(
            [
                "id",
                "name",
                "asset_id",
                "length_m",
                "diameter_m",
                "inspections",
                "latest_started_at",
                "latest_findings",
                "latest_confirmed",
                "latest_new",
                "latest_grown",
            ]
        )
        for c in rows:
            li = c["latest"] or {}
            lab, tc = li.get("labels", {}), li.get("track_counts", {})
            wr.writerow(
                [
                    _cell(c["id"]),
                    _cell(c["name"]),
                    _cell(c["asset_id"] or ""),
                    c["length_m"],
                    c["diameter_m"],
                    c["inspections"],
                    li.get("started_at") or "",
                    li.get("n_findings", ""),
                    lab.get("Confirmed", ""),
                    tc.get("new", ""),
                    tc.get("grown", ""),
                ]
            )
        return _download(buf.getvalue(), "culverts.csv", "text/csv")

    @app.get("/inspections/{inspection_id}/findings.csv")
    def findings_csv(request: Request, inspection_id: int) -> Any:
        from culvert_vision.report.findings import Finding, write_findings_csv

        with reading() as s:
            signed_in(request, s)
            insp = pages.get_inspection(s, inspection_id)
            fl = [Finding.model_validate(f.data) for f in insp.findings]
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "findings.csv"
            write_findings_csv(sorted(fl, key=lambda f: f.sort_key), p)
            text = p.read_text(encoding="utf-8")
        return _download(text, f"findings-{inspection_id}.csv", "text/csv")

    # -- images: only to signed-in users, only files of inspections ------------------------
    @app.get("/images/{sha256}")
    def image(request: Request, sha256: str) -> Any:
        with reading() as s:
            signed_in(request, s)
            if len(sha256) != 64 or not pages.image_allowed(s, sha256):
                raise HttpError(404, "no such image")
            blob = s.get(Blob, sha256)
            if blob is None or not blob.media_type.startswith("image/"):
                raise HttpError(404, "no such image")
            if blob.encoding == "webp-lossless":  # the same pixels, no re-encoding per view
                data, media = store.read_stored(blob.stored_path), "image/webp"
            else:
                data, media = store.read(blob.stored_path, blob.encoding), blob.media_type
        return Response(
            data, media_type=media, headers={"Cache-Control": "private, max-age=86400, immutable"}
        )

    # -- JSON API --------------------------------------------------------------------------
    @app.get("/api/me")
    def api_me(request: Request) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None and w.session is not None
            return {
                "username": w.user.username,
                "role": w.user.role,
                "group": w.user.reviewer_group,
                "csrf_token": w.session.csrf_token,
            }

    @app.get("/api/culverts")
    def api_culverts(
        request: Request,
        q: str = "",
        offset: int = Query(0, ge=0),
        limit: int | None = Query(None, ge=1),
    ) -> Any:
        with reading() as s:
            signed_in(request, s)
            return pages.culverts_page(s, q=q or None, offset=offset, limit=limit)

    @app.get("/api/culverts/{culvert_id}")
    def api_culvert(request: Request, culvert_id: str) -> Any:
        with reading() as s:
            signed_in(request, s)
            return pages.culvert_page(s, culvert_id)

    @app.get("/api/inspections/{inspection_id}")
    def api_inspection(request: Request, inspection_id: int) -> Any:
        with reading() as s:
            signed_in(request, s)
            return pages.inspection_page(s, inspection_id)

    @app.get("/api/metrics")
    def api_metrics(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        with reading() as s:
            return metrics_data(s, signed_in(request, s), inspection, culvert)

    def review_json(r: FindingReview) -> dict[str, Any]:
        return {
            "id": r.id,
            "finding_id": r.finding_id,
            "reviewer_id": r.reviewer_id,
            "verdict": r.verdict,
            "description_score": r.description_score,
            "comment": r.comment,
            "updated_at": r.updated_at.isoformat(),
        }

    @app.get("/api/reviews")
    def api_reviews(request: Request, inspection: int | None = None) -> Any:
        from culvert_vision.archive.models import Finding as FindingRow

        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            q = select(FindingReview).join(FindingRow, FindingReview.finding_id == FindingRow.id)
            if inspection is not None:
                q = q.where(FindingRow.inspection_id == inspection)
            mine = rv.visible_reviewer(w.user)
            if mine is not None:
                q = q.where(FindingReview.reviewer_id == mine)
            return [review_json(r) for r in s.scalars(q.order_by(FindingReview.id)).all()]

    @app.get("/api/reviews/{review_id}")
    def api_review(request: Request, review_id: int) -> Any:
        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            r = s.get(FindingReview, review_id)
            if r is None:
                raise LookupError(f"no review with id {review_id}")
            if rv.visible_reviewer(w.user) is not None and r.reviewer_id != w.user.id:
                raise rv.Forbidden("this review is another reviewer's")
            return review_json(r)

    @app.post("/api/reviews")
    async def api_review_save(request: Request) -> Any:
        doc = await json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: finding_id, verdict, description_score, comment")

        def save() -> dict[str, Any]:
            with archive.session() as s:
                w = signed_in(request, s)
                check_csrf(w, request.headers.get("x-csrf-token"))
                assert w.user is not None
                fid = doc.get("finding_id")
                if not isinstance(fid, int):
                    raise ArchiveError(
                        "finding_id must be the finding's number (see /api/inspections/ID)"
                    )
                r = rv.save_finding_review(
                    s,
                    w.user,
                    fid,
                    str(doc.get("verdict", "")),
                    doc.get("description_score"),
                    doc.get("comment", ""),
                )
                return review_json(r)

        return await run_in_threadpool(save)

    @app.put("/api/reviews/{review_id}")
    async def api_review_change(request: Request, review_id: int) -> Any:
        doc = await json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: verdict, description_score, comment")

        def change() -> dict[str, Any]:
            with archive.session() as s:
                w = signed_in(request, s)
                check_csrf(w, request.headers.get("x-csrf-token"))
                assert w.user is not None
                r = rv.own_review(s, w.user, review_id)
                r = rv.save_finding_review(
                    s,
                    w.user,
                    r.finding_id,
                    str(doc.get("verdict", r.verdict)),
                    doc.get("description_score", r.description_score),
                    doc.get("comment", r.comment),
                )
                return review_json(r)

        return await run_in_threadpool(change)

    @app.delete("/api/reviews/{review_id}")
    def api_review_delete(request: Request, review_id: int) -> Any:
        with archive.session() as s:
            w = signed_in(request, s)
            check_csrf(w, request.headers.get("x-csrf-token"))
            assert w.user is not None
            s.delete(rv.own_review(s, w.user, review_id))
            return {"deleted": review_id}

    @app.get("/api/scene-reviews")
    def api_scene_reviews(request: Request, inspection: int | None = None) -> Any:
        from culvert_vision.archive.models import SceneReview

        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            q = select(SceneReview)
            if inspection is not None:
                q = q.where(SceneReview.inspection_id == inspection)
            mine = rv.visible_reviewer(w.user)
            if mine is not None:
                q = q.where(SceneReview.reviewer_id == mine)
            return [
                {
                    "id": r.id,
                    "inspection_id": r.inspection_id,
                    "scene": r.scene,
                    "reviewer_id": r.reviewer_id,
                    "missed": r.missed,
                    "comment": r.comment,
                    "updated_at": r.updated_at.isoformat(),
                }
                for r in s.scalars(q.order_by(SceneReview.id)).all()
            ]

    @app.get("/api/inspections/{inspection_id}/review")
    def api_review_page(request: Request, inspection_id: int) -> Any:
        """The review form's content: scenes, findings and the caller's own answers."""
        with reading() as s:
            w = signed_in(request, s)
            assert w.user is not None
            data = pages.review_page(s, inspection_id, w.user.id)
            for sc in data["scenes"]:
                fr = sc.get("frame")
                sc["frame"] = fr["href"].rsplit("/", 1)[-1] if fr else None
            return data

    @app.post("/api/scene-reviews")
    async def api_scene_review(request: Request) -> Any:
        doc = await json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: inspection_id, scene, missed, comment")

        def save() -> dict[str, Any]:
            with archive.session() as s:
                w = signed_in(request, s)
                check_csrf(w, request.headers.get("x-csrf-token"))
                assert w.user is not None
                iid, missed = doc.get("inspection_id"), doc.get("missed")
                if not isinstance(iid, int) or not isinstance(missed, bool):
                    raise ArchiveError("inspection_id must be a number and missed true or false")
                r = rv.save_scene_review(
                    s, w.user, iid, str(doc.get("scene", "")), missed, doc.get("comment", "")
                )
                return {
                    "id": r.id,
                    "inspection_id": r.inspection_id,
                    "scene": r.scene,
                    "missed": r.missed,
                    "comment": r.comment,
                }

        return await run_in_threadpool(save)

    # -- push (robot tokens) ---------------------------------------------------------------
    def robot(request: Request) -> ApiToken:
        with archive.session() as s:
            w = who_of(request, s)
            if w.token is None:
                raise HttpError(401, "push needs a robot token: Authorization: Bearer <token>")
            return w.token

    @app.post("/api/push")
    async def push_manifest(request: Request) -> Any:
        from culvert_vision.archive.models import Culvert, Inspection
        from culvert_vision.archive.web.pushserver import parse_manifest

        await run_in_threadpool(robot, request)
        doc = await json_of(request)
        m = parse_manifest(doc, cfg.limits)

        def answer() -> dict[str, Any]:
            with archive.session() as s:
                if s.get(Culvert, m.culvert_id) is None:
                    raise PushError(
                        f"the archive has no culvert {m.culvert_id!r}: an admin "
                        "adds it with `culvert-vision archive culvert add`",
                        404,
                    )
                done = s.execute(
                    select(Inspection.id, Inspection.mission_id).where(
                        Inspection.manifest_sha256 == m.push_id
                    )
                ).first()
            if done is not None:
                return {
                    "push_id": m.push_id,
                    "inspection_id": done[0],
                    "mission_id": done[1],
                    "missing": [],
                    "present": [f.path for f in m.files],
                    "imported": True,
                }
            staging.open(m)
            present = staging.present(m)
            return {
                "push_id": m.push_id,
                "inspection_id": None,
                "imported": False,
                "missing": [f.path for f in m.files if f.path not in present],
                "present": sorted(present),
            }

        return await run_in_threadpool(answer)

    @app.put("/api/push/{push_id}/files/{path:path}")
    async def push_file(request: Request, push_id: str, path: str) -> Any:
        await run_in_threadpool(robot, request)
        m = staging.manifest(push_id, cfg.limits)
        declared = request.headers.get("content-length")
        entry = m.by_path().get(path)
        if entry is None:
            raise PushError(f"{path} is not in this push's manifest", 404)
        if declared is not None and declared.isdigit() and int(declared) != entry.size:
            raise PushError(
                f"{path}: Content-Length {declared} differs from the manifest's {entry.size} bytes",
                413 if int(declared) > entry.size else 422,
            )
        rec = Receiver(staging, m, path)
        try:
            async for chunk in request.stream():
                rec.write(chunk)
            rec.finish()
        except BaseException:
            rec.abort()
            raise
        return {"path": path, "sha256": entry.sha256, "verified": True}

    @app.post("/api/push/{push_id}/commit")
    async def push_commit(request: Request, push_id: str) -> Any:
        from culvert_vision.archive.importer import import_run

        await run_in_threadpool(robot, request)
        m = staging.manifest(push_id, cfg.limits)

        def commit() -> dict[str, Any]:
            present = staging.present(m)
            missing = [f.path for f in m.files if f.path not in present]
            if missing:
                raise PushError(
                    f"{len(missing)} file(s) have not arrived: " + ", ".join(missing[:5]), 409
                )
            with archive.session() as s:
                res = import_run(s, store, staging.run_dir(m), m.culvert_id)
                if res.inspection.manifest_sha256 != m.push_id:  # staged files are verified
                    raise PushError("the staged run differs from its manifest", 409)
                out = {
                    "inspection_id": res.inspection.id,
                    "created": res.created,
                    "notes": res.notes,
                    "culvert_id": m.culvert_id,
                    "mission_id": res.inspection.mission_id,
                }
            staging.discard(m.push_id)
            return out

        return await run_in_threadpool(commit)

    return app


def _client(request: Request) -> str:
    return request.client.host if request.client else ""


def _safe_next(nxt: str) -> str:
    """A same-site path to return to after signing in (never another host)."""
    if not nxt.startswith("/") or nxt.startswith("//") or "\\" in nxt or nxt.startswith("/login"):
        return "/"
    return nxt


def _set_cookie(resp: Response, name: str, value: str, cfg: WebConfig, *, max_age: int) -> None:
    resp.set_cookie(
        name,
        value,
        max_age=max_age,
        path="/",
        secure=cfg.secure_cookies,
        httponly=True,
        samesite="strict",
    )


def _download(text: str, filename: str, media: str) -> Any:
    from fastapi.responses import Response

    return Response(
        text,
        media_type=media + ("; charset=utf-8" if media.startswith("text/") else ""),
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.4f}"


def _cell(v: str) -> str:
    from culvert_vision.report.findings import _csv_safe

    return str(_csv_safe(v))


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


__all__ = ["WebConfig", "create_app", "serve"]
