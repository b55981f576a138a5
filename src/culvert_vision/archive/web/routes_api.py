"""The archive's JSON API under ``/api/``: the same data as the pages, and reviews to read,
create, change and delete (a reviewer only their own)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Query, Request  # routes' annotations resolve from these names
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.models import FindingReview
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.web import pages
from culvert_vision.archive.web.context import HttpError, WebContext, user_of


def add_routes(app: FastAPI, ctx: WebContext) -> None:
    """Register this module's routes on ``app``."""

    @app.get("/api/me")
    def api_me(request: Request) -> Any:
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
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
        with ctx.reading() as s:
            ctx.signed_in(request, s)
            return pages.culverts_page(s, q=q or None, offset=offset, limit=limit)

    @app.get("/api/culverts/{culvert_id}")
    def api_culvert(request: Request, culvert_id: str) -> Any:
        with ctx.reading() as s:
            ctx.signed_in(request, s)
            return pages.culvert_page(s, culvert_id)

    @app.get("/api/inspections/{inspection_id}")
    def api_inspection(request: Request, inspection_id: int) -> Any:
        with ctx.reading() as s:
            ctx.signed_in(request, s)
            return pages.inspection_page(s, inspection_id)

    @app.get("/api/metrics")
    def api_metrics(
        request: Request,
        inspection: int | None = None,
        culvert: str | None = None,
        offset: int = Query(0, ge=0),
        limit: int = Query(rv.SCENE_PAGE, ge=1, le=rv.MAX_SCENE_PAGE),
    ) -> Any:
        """The summary and one page of scenes (``next_offset`` names the next); every scene:
        /downloads/metrics.json."""
        with ctx.reading() as s:
            return pages.metrics_for(
                s,
                user_of(ctx.signed_in(request, s)),
                inspection,
                culvert,
                ctx.metrics,
                offset=offset,
                limit=limit,
            )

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

        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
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
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            assert w.user is not None
            r = s.get(FindingReview, review_id)
            if r is None:
                raise LookupError(f"no review with id {review_id}")
            if rv.visible_reviewer(w.user) is not None and r.reviewer_id != w.user.id:
                raise rv.Forbidden("this review is another reviewer's")
            return review_json(r)

    @app.post("/api/reviews")
    async def api_review_save(request: Request) -> Any:
        doc = await ctx.json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: finding_id, verdict, description_score, comment")

        def save() -> dict[str, Any]:
            with ctx.archive.session() as s:
                w = ctx.signed_in(request, s)
                ctx.check_csrf(w, request.headers.get("x-csrf-token"))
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
        doc = await ctx.json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: verdict, description_score, comment")

        def change() -> dict[str, Any]:
            with ctx.archive.session() as s:
                w = ctx.signed_in(request, s)
                ctx.check_csrf(w, request.headers.get("x-csrf-token"))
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
        with ctx.archive.session() as s:
            w = ctx.signed_in(request, s)
            ctx.check_csrf(w, request.headers.get("x-csrf-token"))
            assert w.user is not None
            s.delete(rv.own_review(s, w.user, review_id))
            return {"deleted": review_id}

    @app.get("/api/scene-reviews")
    def api_scene_reviews(request: Request, inspection: int | None = None) -> Any:
        from culvert_vision.archive.models import SceneReview

        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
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
        with ctx.reading() as s:
            w = ctx.signed_in(request, s)
            assert w.user is not None
            data = pages.review_page(s, inspection_id, w.user.id)
            for sc in data["scenes"]:
                fr = sc.get("frame")
                sc["frame"] = fr["href"].rsplit("/", 1)[-1] if fr else None
            return data

    @app.post("/api/scene-reviews")
    async def api_scene_review(request: Request) -> Any:
        doc = await ctx.json_of(request)
        if not isinstance(doc, dict):
            raise HttpError(400, "send an object: inspection_id, scene, missed, comment")

        def save() -> dict[str, Any]:
            with ctx.archive.session() as s:
                w = ctx.signed_in(request, s)
                ctx.check_csrf(w, request.headers.get("x-csrf-token"))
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
