"""The archive's JSON API under ``/api/`` (signed-in users): the same data as the pages, and
reviews to read, create, change and delete (a reviewer only their own). Changes carry the
session's ``X-CSRF-Token``; bodies are the Pydantic models of :mod:`.schemas`."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Query
from sqlalchemy import select
from sqlalchemy.orm import Session

from culvert_vision.archive.errors import Forbidden, NotFound
from culvert_vision.archive.models import Finding as FindingRow
from culvert_vision.archive.models import FindingReview, User
from culvert_vision.archive.models import SceneReview as SceneReviewRow
from culvert_vision.archive.services import reviews as rv
from culvert_vision.archive.web import pages
from culvert_vision.archive.web import schemas as sc
from culvert_vision.archive.web.context import WebContext, Who, user_of
from culvert_vision.archive.web.deps import ApiChange, BoundedJsonRoute, context, current_user

router = APIRouter(
    prefix="/api", tags=["api"], dependencies=[Depends(current_user)], route_class=BoundedJsonRoute
)


@router.get("/me", response_model=sc.Me)
def api_me(w: Who = Depends(current_user)) -> Any:
    user = user_of(w)
    assert w.session is not None
    return {
        "username": user.username,
        "role": user.role,
        "group": user.reviewer_group,
        "csrf_token": w.session.csrf_token,
    }


@router.get("/culverts", response_model=list[sc.CulvertRow])
def api_culverts(
    q: str = "",
    offset: int = Query(0, ge=0),
    limit: int | None = Query(None, ge=1),
    ctx: WebContext = Depends(context),
) -> Any:
    with ctx.reading() as s:
        return pages.culverts_page(s, q=q or None, offset=offset, limit=limit)


@router.get("/culverts/{culvert_id}", response_model=sc.CulvertPage)
def api_culvert(culvert_id: str, ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        return pages.culvert_page(s, culvert_id)


@router.get("/inspections/{inspection_id}", response_model=sc.InspectionPage)
def api_inspection(inspection_id: int, ctx: WebContext = Depends(context)) -> Any:
    with ctx.reading() as s:
        return pages.inspection_page(s, inspection_id)


@router.get("/inspections/{inspection_id}/review", response_model=sc.ReviewPage)
def api_review_page(
    inspection_id: int, w: Who = Depends(current_user), ctx: WebContext = Depends(context)
) -> Any:
    """The review form's content: scenes, findings and the caller's own answers."""
    with ctx.reading() as s:
        scenes = pages.kept_review_scenes(s, inspection_id, ctx.parts)
        data = pages.review_page(s, inspection_id, user_of(w).id, scenes)
    for scene in data["scenes"]:
        fr = scene.get("frame")
        scene["frame"] = fr["href"].rsplit("/", 1)[-1] if fr else None
    return data


@router.get("/metrics", response_model=sc.Metrics)
def api_metrics(
    inspection: int | None = None,
    culvert: str | None = None,
    offset: int = Query(0, ge=0),
    limit: int = Query(rv.SCENE_PAGE, ge=1, le=rv.MAX_SCENE_PAGE),
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    """The summary and one page of scenes (``next_offset`` names the next); every scene:
    /downloads/metrics.json."""
    with ctx.reading() as s:
        return pages.metrics_for(
            s, user_of(w), inspection, culvert, ctx.metrics, offset=offset, limit=limit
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


@router.get("/reviews", response_model=list[sc.Review])
def api_reviews(
    inspection: int | None = None,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    q = select(FindingReview).join(FindingRow, FindingReview.finding_id == FindingRow.id)
    if inspection is not None:
        q = q.where(FindingRow.inspection_id == inspection)
    if (mine := rv.visible_reviewer(user_of(w))) is not None:
        q = q.where(FindingReview.reviewer_id == mine)
    with ctx.reading() as s:
        return [review_json(r) for r in s.scalars(q.order_by(FindingReview.id)).all()]


@router.get("/reviews/{review_id}", response_model=sc.Review)
def api_review(
    review_id: int, w: Who = Depends(current_user), ctx: WebContext = Depends(context)
) -> Any:
    user = user_of(w)
    with ctx.reading() as s:
        r = s.get(FindingReview, review_id)
        if r is None:
            raise NotFound(f"no review with id {review_id}")
        if rv.visible_reviewer(user) is not None and r.reviewer_id != user.id:
            raise Forbidden("this review is another reviewer's")
        return review_json(r)


@router.post("/reviews", response_model=sc.Review)
async def api_review_save(body: sc.ReviewIn, tx: ApiChange = Depends()) -> Any:
    """The caller's review of a finding, made or changed."""

    def work(s: Session, user: User) -> Any:
        return review_json(
            rv.save_finding_review(
                s, user, body.finding_id, body.verdict, body.description_score, body.comment
            )
        )

    return await tx.run(work)


@router.put("/reviews/{review_id}", response_model=sc.Review)
async def api_review_change(
    review_id: int, body: sc.ReviewChange, tx: ApiChange = Depends()
) -> Any:
    """The caller's own review changed: what the body gives, the rest kept."""
    given = body.model_fields_set

    def work(s: Session, user: User) -> Any:
        r = rv.own_review(s, user, review_id)
        r = rv.save_finding_review(
            s,
            user,
            r.finding_id,
            str(body.verdict) if "verdict" in given else r.verdict,
            body.description_score if "description_score" in given else r.description_score,
            body.comment if "comment" in given else r.comment,
            base_updated_at=body.base_updated_at,
        )
        return review_json(r)

    return await tx.run(work)


@router.delete("/reviews/{review_id}", response_model=sc.Deleted)
async def api_review_delete(review_id: int, tx: ApiChange = Depends()) -> Any:
    def work(s: Session, user: User) -> Any:
        s.delete(rv.own_review(s, user, review_id))
        return {"deleted": review_id}

    return await tx.run(work)


@router.get("/scene-reviews", response_model=list[sc.SceneReview])
def api_scene_reviews(
    inspection: int | None = None,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    q = select(SceneReviewRow)
    if inspection is not None:
        q = q.where(SceneReviewRow.inspection_id == inspection)
    if (mine := rv.visible_reviewer(user_of(w))) is not None:
        q = q.where(SceneReviewRow.reviewer_id == mine)
    with ctx.reading() as s:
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
            for r in s.scalars(q.order_by(SceneReviewRow.id)).all()
        ]


@router.post("/scene-reviews", response_model=sc.SceneReviewSaved)
async def api_scene_review(body: sc.SceneReviewIn, tx: ApiChange = Depends()) -> Any:
    """The caller's answer to "significant defects missed?" for a scene."""

    def work(s: Session, user: User) -> Any:
        r = rv.save_scene_review(s, user, body.inspection_id, body.scene, body.missed, body.comment)
        return {
            "id": r.id,
            "inspection_id": r.inspection_id,
            "scene": r.scene,
            "missed": r.missed,
            "comment": r.comment,
        }

    return await tx.run(work)
