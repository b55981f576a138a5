"""The API's OpenAPI description and its Swagger UI page, to signed-in users only:
``/api/openapi.json`` and ``/api/docs``. The page loads Swagger UI from its CDN
(cdn.jsdelivr.net), so its content policy allows that site's script and style and, by its
sha256, the one inline script that starts it; every other page allows no script at all."""

from __future__ import annotations

import base64
import hashlib
import re
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import JSONResponse

from culvert_vision.archive.web.deps import current_user

OPENAPI_URL = "/api/openapi.json"
CDN = "https://cdn.jsdelivr.net"
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.S)

router = APIRouter(
    prefix="/api", tags=["docs"], dependencies=[Depends(current_user)], include_in_schema=False
)


@router.get("/openapi.json")
def openapi(request: Request) -> Any:
    return JSONResponse(request.app.openapi())


def docs_policy(html: str) -> str:
    """The docs page's content policy: the CDN's files and the page's own inline scripts
    (each by its sha256), nothing else."""
    hashes = " ".join(
        "'sha256-" + base64.b64encode(hashlib.sha256(s.encode()).digest()).decode() + "'"
        for s in _INLINE_SCRIPT.findall(html)
    )
    return (
        f"default-src 'none'; script-src {CDN} {hashes}; style-src {CDN} 'unsafe-inline'; "
        f"img-src 'self' data: {CDN}; connect-src 'self'; form-action 'self'; "
        "frame-ancestors 'none'; base-uri 'none'"
    )


@router.get("/docs")
def docs(request: Request) -> Any:
    page = get_swagger_ui_html(
        openapi_url=OPENAPI_URL,
        title=request.app.title + " API",
        swagger_favicon_url="data:,",
    )
    page.headers["Content-Security-Policy"] = docs_policy(bytes(page.body).decode())
    return page
