"""An inspection's run report, live from the archive (``/inspections/ID``, signed-in users):
the report's own stages and templates over the stored run (:mod:`.live`)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse

from culvert_vision.archive.web import pages
from culvert_vision.archive.web.context import CSP, WebContext, Who
from culvert_vision.archive.web.deps import context, current_user
from culvert_vision.archive.web.live import live_report

router = APIRouter(dependencies=[Depends(current_user)], tags=["live"], include_in_schema=False)


@router.get("/inspections/{inspection_id}")
def inspection(
    request: Request,
    inspection_id: int,
    w: Who = Depends(current_user),
    ctx: WebContext = Depends(context),
) -> Any:
    with ctx.reading() as s:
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
