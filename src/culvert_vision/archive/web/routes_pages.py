"""The archive's pages: signing in and out, culverts, a culvert, an inspection's live report, the
review form, the reviewer metrics, CSV/JSON downloads and the signed-in image route."""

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

from fastapi import FastAPI, Query, Request  # routes' annotations resolve from these names
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from sqlalchemy.orm import Session

from culvert_vision.archive.models import VERDICTS, Blob
from culvert_vision.archive.services import accounts
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.web import pages
from culvert_vision.archive.web.context import (
    CSP,
    LOGIN_COOKIE,
    PER_PAGE,
    HttpError,
    WebContext,
    client_host,
    csv_cell,
    download,
    download_stream,
    num,
    safe_next,
    set_cookie,
    user_of,
)


def add_routes(app: FastAPI, ctx: WebContext) -> None:
    """Register this module's routes on ``app``."""
    add_sign_in_routes(app, ctx)
    add_page_routes(app, ctx)
    add_download_routes(app, ctx)
    add_image_route(app, ctx)


def add_sign_in_routes(app: FastAPI, ctx: WebContext) -> None:
    """The sign-in form (its own CSRF cookie and field, throttled failures) and signing out."""

    @app.get("/login")
    def login_form(request: Request, next: str = "/") -> Any:
        token = secrets.token_urlsafe(24)
        resp = ctx.page(
            request,
            "login.html.j2",
            None,
            title="Sign in",
            login_csrf=token,
            next=safe_next(next),
            error=None,
        )
        set_cookie(resp, LOGIN_COOKIE, token, ctx.cfg, max_age=1800)
        return resp

    @app.post("/login")
    async def login(request: Request) -> Any:
        form = await ctx.form_of(request)
        expected = request.cookies.get(LOGIN_COOKIE) or ""
        if not expected or not accounts.csrf_ok(expected, form.get("csrf_token")):
            raise HttpError(403, "the sign-in form's CSRF token is missing or wrong: reload it")
        nxt = safe_next(form.get("next") or "/")
        key = (form.get("username", "").strip().lower()[:100], client_host(request))
        wait = ctx.throttle.wait_s(key, time.monotonic())
        if wait > 0:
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

        def check() -> accounts.NewSession | None:
            with ctx.archive.session() as s:
                user = accounts.authenticate(s, form.get("username", ""), form.get("password", ""))
                if user is None:
                    return None
                return accounts.start_session(s, user, ctx.secret, hours=ctx.cfg.session_hours)

        new = await run_in_threadpool(check)
        if new is None:
            ctx.throttle.failed(key, time.monotonic())
            token = secrets.token_urlsafe(24)
            resp = ctx.page(
                request,
                "login.html.j2",
                None,
                401,
                title="Sign in",
                login_csrf=token,
                next=nxt,
                error="Unknown user or wrong password.",
            )
            set_cookie(resp, LOGIN_COOKIE, token, ctx.cfg, max_age=1800)
            return resp
        ctx.throttle.succeeded(key)
        resp = RedirectResponse(nxt, 303)
        set_cookie(
            resp,
            ctx.cfg.cookie_name,
            new.cookie,
            ctx.cfg,
            max_age=int(ctx.cfg.session_hours * 3600),
        )
        resp.delete_cookie(LOGIN_COOKIE, path="/")
        return resp

    @app.post("/logout")
    async def logout(request: Request) -> Any:
        form = await ctx.form_of(request)

        def end() -> None:
            with ctx.archive.session() as s:
                ctx.check_csrf(ctx.signed_in(request, s), form.get("csrf_token"))
                accounts.end_session(s, request.cookies.get(ctx.cfg.cookie_name))

        await run_in_threadpool(end)
        resp = RedirectResponse("/login", 303)
        resp.delete_cookie(
            ctx.cfg.cookie_name, path="/", secure=ctx.cfg.secure_cookies, httponly=True
        )
        return resp


def add_page_routes(app: FastAPI, ctx: WebContext) -> None:
    """Culverts, a culvert, an inspection's live report, the review form, the metrics."""

    @app.get("/")
    def culverts(request: Request, q: str = "", page_no: int = Query(1, alias="page", ge=1)) -> Any:
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            total = pages.count_culverts(s, q or None)
            rows = pages.culverts_page(
                s, q=q or None, offset=(page_no - 1) * PER_PAGE, limit=PER_PAGE
            )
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

    @app.get("/culverts/{culvert_id}")
    def culvert(request: Request, culvert_id: str) -> Any:
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            data = pages.culvert_page(s, culvert_id)
            maps = pages.wall_maps(data)
            return ctx.page(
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

        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            insp = pages.get_inspection(s, inspection_id)
            html = live_report(
                insp,
                ctx.store,
                ctx.env,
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
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            assert w.user is not None
            data = pages.review_page(s, inspection_id, w.user.id)
            return ctx.page(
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
        form = await ctx.form_of(request)

        def save() -> int:
            with ctx.archive.session() as s:
                w = ctx.signed_in(request, s)
                ctx.check_csrf(w, form.get("csrf_token"))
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

    @app.get("/metrics")
    def metrics_page(
        request: Request,
        inspection: int | None = None,
        culvert: str | None = None,
        offset: int = Query(0, ge=0),
        limit: int = Query(rv.SCENE_PAGE, ge=1, le=rv.MAX_SCENE_PAGE),
    ) -> Any:
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            data = pages.metrics_for(
                s, user_of(w), inspection, culvert, ctx.metrics, offset=offset, limit=limit
            )
            return ctx.page(request, "metrics.html.j2", w, title="Reviewer metrics", mt=data)


def add_download_routes(app: FastAPI, ctx: WebContext) -> None:
    """CSV and JSON files: review sheets, metrics, culverts, an inspection's findings."""

    @contextlib.contextmanager
    def snapshot() -> Iterator[Session]:
        """A session of its own for a download that streams, open while the response goes
        out; on PostgreSQL one snapshot for all its queries."""
        opts: dict[str, Any] = {"sqlite_begin": "DEFERRED"}
        if ctx.archive.engine.dialect.name == "postgresql":
            opts["isolation_level"] = "REPEATABLE READ"
        with (
            ctx.archive.engine.connect().execution_options(**opts) as conn,
            Session(bind=conn) as s,
        ):
            yield s

    @app.get("/downloads/reviews.csv")
    def reviews_csv(request: Request, inspection: int | None = None) -> Any:
        with ctx.reading() as s:  # who may download what, answered before the first byte
            w = ctx.signed_in(request, s)
            assert w.user is not None
            reviewer = rv.visible_reviewer(w.user)
        ids = [inspection] if inspection is not None else None

        def sheet() -> Iterator[str]:
            with snapshot() as s:  # finding reviews, then scene answers
                answers = rv.iter_stored_answers(s, inspection_ids=ids, reviewer_id=reviewer)
                yield from rv.sheet_csv_chunks(answers)

        return download_stream(sheet(), "reviews.csv", "text/csv")

    def metrics_download(
        request: Request, inspection: int | None, culvert: str | None
    ) -> Iterator[dict[str, Any]]:
        """The checks (signed in, the scope exists) answered before the first byte; then, in
        a snapshot of its own, the summary (cached) first and every scene after it."""
        with ctx.reading() as s:
            user = user_of(ctx.signed_in(request, s))
            ids = pages.metrics_scope(s, inspection, culvert)

        def items() -> Iterator[dict[str, Any]]:
            with snapshot() as s:
                summary = ctx.metrics.get(s, (inspection, culvert), ids)
                if rv.visible_reviewer(user) is not None:  # a reviewer: only their own row
                    mine = {k: v for k, v in summary["per_reviewer"].items() if k == user.username}
                    summary["per_reviewer"] = mine
                summary["scope"] = {"inspection": inspection, "culvert": culvert}
                yield summary
                yield from rv.iter_scene_scores(s, inspection_ids=ids)

        return items()

    @app.get("/downloads/metrics.csv")
    def metrics_csv(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        items = metrics_download(request, inspection, culvert)

        def rows() -> Iterator[str]:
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

        return download_stream(rows(), "metrics.csv", "text/csv")

    @app.get("/downloads/metrics.json")
    def metrics_json(
        request: Request, inspection: int | None = None, culvert: str | None = None
    ) -> Any:
        items = metrics_download(request, inspection, culvert)

        def parts() -> Iterator[str]:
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

        return download_stream(parts(), "metrics.json", "application/json")

    @app.get("/downloads/culverts.csv")
    def culverts_csv(request: Request) -> Any:
        with ctx.reading() as s:
            ctx.signed_in(request, s)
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

    @app.get("/inspections/{inspection_id}/findings.csv")
    def findings_csv(request: Request, inspection_id: int) -> Any:
        from culvert_vision.report.findings import Finding, write_findings_csv

        with ctx.reading() as s:
            ctx.signed_in(request, s)
            insp = pages.get_inspection(s, inspection_id)
            fl = [Finding.model_validate(f.data) for f in insp.findings]
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "findings.csv"
            write_findings_csv(sorted(fl, key=lambda f: f.sort_key), p)
            text = p.read_text(encoding="utf-8")
        return download(text, f"findings-{inspection_id}.csv", "text/csv")


def add_image_route(app: FastAPI, ctx: WebContext) -> None:
    """Images only to signed-in users, and only files of inspections."""

    @app.get("/images/{sha256}")
    def image(request: Request, sha256: str) -> Any:
        with ctx.reading() as s:
            ctx.signed_in(request, s)
            if len(sha256) != 64 or not pages.image_allowed(s, sha256):
                raise HttpError(404, "no such image")
            blob = s.get(Blob, sha256)
            if blob is None or not blob.media_type.startswith("image/"):
                raise HttpError(404, "no such image")
            if blob.encoding == "webp-lossless":  # the same pixels, no re-encoding per view
                data, media = ctx.store.read_stored(blob.stored_path), "image/webp"
            else:
                data, media = ctx.store.read(blob.stored_path, blob.encoding), blob.media_type
        return Response(
            data, media_type=media, headers={"Cache-Control": "private, max-age=86400, immutable"}
        )
