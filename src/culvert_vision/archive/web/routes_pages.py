"""The archive's pages: signing in and out, culverts, a culvert, the review form, the reviewer
metrics, CSV/JSON downloads and the signed-in image route. ``public_router`` holds the only
routes anyone may call (the sign-in form); everything on ``router`` needs a signed-in user
(:func:`.deps.current_user`, on the router)."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import secrets
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response
from markupsafe import Markup
from sqlalchemy.orm import Session

from culvert_vision.archive.models import VERDICTS, Blob
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.web import pages
from culvert_vision.archive.web.context import (
    LOGIN_COOKIE,
    PER_PAGE,
    HttpError,
    WebContext,
    Who,
    client_host,
    csv_cell,
    download,
    download_stream,
    num,
    safe_next,
    set_cookie,
    user_of,
)
from culvert_vision.archive.web.deps import PUBLIC, context, csrf_form, current_user

public_router = APIRouter(tags=[PUBLIC], include_in_schema=False)
router = APIRouter(dependencies=[Depends(current_user)], tags=["pages"], include_in_schema=False)


# -- signing in and out ----------------------------------------------------------------------
def _login_page(
    ctx: WebContext, request: Request, nxt: str, error: str | None, status: int = 200
) -> Any:
    """The sign-in form with a fresh CSRF token of its own (a cookie and a field)."""
    token = secrets.token_urlsafe(24)
    resp = ctx.page(
        request,
        "login.html.j2",
        None,
        status,
        title="Sign in",
        login_csrf=token,
        next=nxt,
        error=error,
    )
    set_cookie(resp, LOGIN_COOKIE, token, ctx.cfg, max_age=1800)
    return resp


@public_router.get("/login")
def login_form(request: Request, next: str = "/", ctx: WebContext = Depends(context)) -> Any:
    return _login_page(ctx, request, safe_next(next), None)


def _too_many(ctx: WebContext, request: Request, wait: float) -> Any:
    resp = ctx.page(
        request,
        "error.html.j2",
        None,
        429,
        title="Too many tries",
        message=f"Too many failed sign-ins: try again in {wait / 60:.0f} min.",
    )
    resp.headers["Retry-After"] = str(int(wait) + 1)
    return resp


def _check_password(ctx: WebContext, form: dict[str, str]) -> accounts.NewSession | None:
    with ctx.archive.session() as s:
        user = accounts.authenticate(s, form.get("username", ""), form.get("password", ""))
        if user is None:
            return None
        return accounts.start_session(s, user, ctx.secret, hours=ctx.cfg.session_hours)


@public_router.post("/login")
async def login(request: Request, ctx: WebContext = Depends(context)) -> Any:
    """Sign in (throttled per user name and client); the session cookie on success."""
    form = await ctx.form_of(request)
    expected = request.cookies.get(LOGIN_COOKIE) or ""
    if not expected or not accounts.csrf_ok(expected, form.get("csrf_token")):
        raise HttpError(403, "the sign-in form's CSRF token is missing or wrong: reload it")
    nxt = safe_next(form.get("next") or "/")
    key = (form.get("username", "").strip().lower()[:100], client_host(request))
    wait = ctx.throttle.wait_s(key, time.monotonic())
    if wait > 0:
        return _too_many(ctx, request, wait)
    new = await run_in_threadpool(_check_password, ctx, form)
    if new is None:
        ctx.throttle.failed(key, time.monotonic())
        return _login_page(ctx, request, nxt, "Unknown user or wrong password.", 401)
    ctx.throttle.succeeded(key)
    resp = RedirectResponse(nxt, 303)
    max_age = int(ctx.cfg.session_hours * 3600)
    set_cookie(resp, ctx.cfg.cookie_name, new.cookie, ctx.cfg, max_age=max_age)
    resp.delete_cookie(LOGIN_COOKIE, path="/")
    return resp


def _end_session(ctx: WebContext, cookie: str | None) -> None:
    with ctx.archive.session() as s:
        accounts.end_session(s, cookie)


@router.post("/logout", dependencies=[Depends(csrf_form)])
async def logout(request: Request, ctx: WebContext = Depends(context)) -> Any:
    await run_in_threadpool(_end_session, ctx, request.cookies.get(ctx.cfg.cookie_name))
    resp = RedirectResponse("/login", 303)
    resp.delete_cookie(ctx.cfg.cookie_name, path="/", secure=ctx.cfg.secure_cookies, httponly=True)
    return resp


# -- pages -----------------------------------------------------------------------------------
@router.get("/")
def culverts(
    request: Request,
    q: str = "",
    page_no: int = Query(1, alias="page", ge=1),
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    with ctx.reading() as s:
        total = pages.count_culverts(s, q or None)
        rows = pages.culverts_page(s, q=q or None, offset=(page_no - 1) * PER_PAGE, limit=PER_PAGE)
        return ctx.page(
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


def culvert_body(ctx: WebContext, s: Session, culvert_id: str) -> tuple[str, Markup]:
    """A culvert page's title and content: the same for every user, so rendered once per
    state of the culvert (:func:`.pages.culvert_state`) and kept by this process (a 404 for
    an unknown culvert)."""
    from markupsafe import Markup

    c = pages.get_culvert(s, culvert_id)

    def make() -> tuple[str, Markup]:
        data = pages.culvert_page(s, c.id)
        cells = pages.track_cells(data)
        body = ctx.env.get_template("culvert_body.html.j2").render(
            c=data,
            maps=pages.wall_maps(data, cells),
            trend=pages.condition_trend(data),
            cells=cells,
            plots=pages.track_plots(data),
        )
        return data["culvert"]["name"], Markup(body)  # our template's output, escaped there

    got: tuple[str, Markup] = ctx.parts.get(("culvert", c.id), pages.culvert_state(s, c), make)
    return got


@router.get("/culverts/{culvert_id}")
def culvert(
    request: Request,
    culvert_id: str,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    with ctx.reading() as s:
        title, body = culvert_body(ctx, s, culvert_id)
    return ctx.page(request, "culvert.html.j2", w, title=title, body=body)


@router.get("/inspections/{inspection_id}/review")
def review_form(
    request: Request,
    inspection_id: int,
    saved: int = 0,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    user = user_of(w)
    with ctx.reading() as s:
        data = pages.review_page(
            s, inspection_id, user.id, pages.kept_review_scenes(s, inspection_id, ctx.parts)
        )
        return ctx.page(
            request,
            "review.html.j2",
            w,
            title="Review",
            r=data,
            can_review=rv.can_review(user),
            saved=saved,
            verdicts=VERDICTS,
        )


def _save_review_form(ctx: WebContext, w: Who, inspection_id: int, form: dict[str, str]) -> int:
    """The review form's answers saved (those given); how many."""
    user = user_of(w)
    with ctx.archive.session() as s:
        data = pages.kept_review_scenes(s, inspection_id, ctx.parts)
        n = 0
        for sc in data["scenes"]:
            for f in sc["findings"]:
                verdict = form.get(f"verdict-{f['id']}", "")
                if not verdict:
                    continue
                rv.save_finding_review(
                    s,
                    user,
                    f["id"],
                    verdict,
                    form.get(f"score-{f['id']}"),
                    form.get(f"comment-{f['id']}", ""),
                    # the version this form showed: a review changed since (another tab, another
                    # session) is a 409, not overwritten
                    base_updated_at=form.get(f"base-{f['id']}") or None,
                )
                n += 1
            missed = form.get(f"missed-{sc['scene']}", "")
            if missed in ("yes", "no"):
                comment = form.get(f"scomment-{sc['scene']}", "")
                rv.save_scene_review(s, user, inspection_id, sc["scene"], missed == "yes", comment)
                n += 1
        return n


@router.post("/inspections/{inspection_id}/review")
async def review_save(
    inspection_id: int,
    w: Who = Depends(current_user),
    form: dict[str, str] = Depends(csrf_form),
    ctx: WebContext = Depends(context),
) -> Any:
    n = await run_in_threadpool(_save_review_form, ctx, w, inspection_id, form)
    return RedirectResponse(f"/inspections/{inspection_id}/review?saved={n}", 303)


@router.get("/metrics")
def metrics_page(
    request: Request,
    inspection: int | None = None,
    culvert: str | None = None,
    offset: int = Query(0, ge=0),
    limit: int = Query(rv.SCENE_PAGE, ge=1, le=rv.MAX_SCENE_PAGE),
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    with ctx.reading() as s:
        data = pages.metrics_for(
            s, user_of(w), inspection, culvert, ctx.metrics, offset=offset, limit=limit
        )
        return ctx.page(request, "metrics.html.j2", w, title="Reviewer metrics", mt=data)


# -- downloads -------------------------------------------------------------------------------
@contextlib.contextmanager
def snapshot(ctx: WebContext) -> Iterator[Session]:
    """A session of its own for a download that streams, open while the response goes out;
    on PostgreSQL one snapshot for all its queries."""
    opts: dict[str, Any] = {"sqlite_begin": "DEFERRED"}
    if ctx.archive.engine.dialect.name == "postgresql":
        opts["isolation_level"] = "REPEATABLE READ"
    with (
        ctx.archive.engine.connect().execution_options(**opts) as conn,
        Session(bind=conn) as s,
    ):
        yield s


@router.get("/downloads/reviews.csv")
def reviews_csv(
    inspection: int | None = None,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    reviewer = rv.visible_reviewer(user_of(w))  # who may download what: before the first byte
    ids = [inspection] if inspection is not None else None

    def sheet() -> Iterator[str]:
        with snapshot(ctx) as s:  # finding reviews, then scene answers
            answers = rv.iter_stored_answers(s, inspection_ids=ids, reviewer_id=reviewer)
            yield from rv.sheet_csv_chunks(answers)

    return download_stream(sheet(), "reviews.csv", "text/csv")


def metrics_download(
    inspection: int | None = None,
    culvert: str | None = None,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Iterator[dict[str, Any]]:
    """The metrics downloads' content (a dependency): the checks (the scope exists) answered
    before the first byte; then, in a snapshot of its own, the summary (cached) first and
    every scene after it."""
    user = user_of(w)
    with ctx.reading() as s:
        ids = pages.metrics_scope(s, inspection, culvert)

    def items() -> Iterator[dict[str, Any]]:
        with snapshot(ctx) as s:
            summary = ctx.metrics.get(s, (inspection, culvert), ids)
            if rv.visible_reviewer(user) is not None:  # a reviewer: only their own row
                mine = {k: v for k, v in summary["per_reviewer"].items() if k == user.username}
                summary["per_reviewer"] = mine
            summary["scope"] = {"inspection": inspection, "culvert": culvert}
            yield summary
            yield from rv.iter_scene_scores(s, inspection_ids=ids)

    return items()


def _metrics_csv_rows(items: Iterator[dict[str, Any]]) -> Iterator[str]:
    data = next(items)
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(["level", "group", "scene", "rar", "cc", "dds", "inspection"])
    for g, v in data["per_group"].items():
        wr.writerow(["group", csv_cell(g), "", num(v["rar"]), num(v["cc"]), num(v["dds"])])
    for n, sc in enumerate(items, 1):
        wr.writerow(
            [
                "scene",
                csv_cell(sc["group"]),
                csv_cell(sc["scene"]),
                num(sc["rar"]),
                num(sc["cc"]),
                num(sc["dds"]),
                sc["inspection"],
            ]
        )
        if n % rv.STREAM_ROWS == 0:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    o = data["overall"]
    wr.writerow(["overall", "", "", num(o["rar"]), num(o["cc"]), num(o["dds"])])
    yield buf.getvalue()


@router.get("/downloads/metrics.csv")
def metrics_csv(items: Iterator[dict[str, Any]] = Depends(metrics_download)) -> Any:
    return download_stream(_metrics_csv_rows(items), "metrics.csv", "text/csv")


def _metrics_json_parts(items: Iterator[dict[str, Any]]) -> Iterator[str]:
    # The summary, then every scene (with its inspection id) as it is read.
    head = json.dumps(next(items), indent=2)
    yield head[: -len("\n}")] + ',\n  "per_scene": ['
    chunk: list[str] = []
    for n, sc in enumerate(items):
        chunk.append(("," if n else "") + "\n    " + json.dumps(sc))
        if len(chunk) == rv.STREAM_ROWS:
            yield "".join(chunk)
            chunk.clear()
    yield "".join(chunk) + "\n  ]\n}\n"


@router.get("/downloads/metrics.json")
def metrics_json(items: Iterator[dict[str, Any]] = Depends(metrics_download)) -> Any:
    return download_stream(_metrics_json_parts(items), "metrics.json", "application/json")


CULVERT_COLUMNS = (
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
)


@router.get("/downloads/culverts.csv")
def culverts_csv(ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        rows = pages.culverts_page(s)
    buf = io.StringIO()
    wr = csv.writer(buf)
    wr.writerow(CULVERT_COLUMNS)
    for c in rows:
        li = c["latest"] or {}
        lab, tc = li.get("labels", {}), li.get("track_counts", {})
        wr.writerow(
            [
                csv_cell(c["id"]),
                csv_cell(c["name"]),
                csv_cell(c["asset_id"] or ""),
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
    return download(buf.getvalue(), "culverts.csv", "text/csv")


@router.get("/inspections/{inspection_id}/findings.csv")
def findings_csv(inspection_id: int, ctx: WebContext = Depends(context)) -> Any:
    import tempfile

    from culvert_vision.report.findings import Finding, write_findings_csv

    with ctx.reading() as s:
        insp = pages.get_inspection(s, inspection_id)
        fl = [Finding.model_validate(f.data) for f in insp.findings]
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "findings.csv"
        write_findings_csv(sorted(fl, key=lambda f: f.sort_key), p)
        text = p.read_text(encoding="utf-8")
    return download(text, f"findings-{inspection_id}.csv", "text/csv")


# -- images ----------------------------------------------------------------------------------
@router.get("/images/{sha256}")
def image(sha256: str, ctx: WebContext = Depends(context)) -> Any:
    """An image of an inspection's files (only those: no other blob)."""
    with ctx.reading() as s:
        if len(sha256) != 64 or not pages.image_allowed(s, sha256):
            raise HttpError(404, "no such image")
        blob = s.get(Blob, sha256)
        if blob is None or not blob.media_type.startswith("image/"):
            raise HttpError(404, "no such image")
        if blob.encoding == "webp-lossless":  # the same pixels, no re-encoding per view
            data, media = ctx.store.read_checked(blob, as_stored=True), "image/webp"
        else:
            data, media = ctx.store.read_checked(blob), blob.media_type
    return Response(
        data, media_type=media, headers={"Cache-Control": "private, max-age=86400, immutable"}
    )
