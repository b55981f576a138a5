"""The API's OpenAPI description and its Swagger UI page, to signed-in users only:
``/api/openapi.json`` and ``/api/docs``. The archive serves Swagger UI's files itself
(``/api/docs/assets/``, from the ``fastapi-offline`` package's copy), so the page works on a
network with no way out; its content policy allows the archive's own script and style and, by
its sha256, the one inline script that starts it; every other page allows no script at all."""

from __future__ import annotations

import base64
import hashlib
import re
from importlib import resources
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, JSONResponse

from culvert_vision.archive.errors import NotFound
from culvert_vision.archive.web.deps import current_user

OPENAPI_URL = "/api/openapi.json"
ASSETS_URL = "/api/docs/assets"
#: The Swagger UI files the page loads, and their media types.
ASSETS = {
    "swagger-ui-bundle.js": "text/javascript; charset=utf-8",
    "swagger-ui.css": "text/css; charset=utf-8",
}
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.S)

router = APIRouter(
    prefix="/api", tags=["docs"], dependencies=[Depends(current_user)], include_in_schema=False
)


def assets_dir() -> Path:
    """Where Swagger UI's files lie (the ``fastapi-offline`` package's ``static/``)."""
    return Path(str(resources.files("fastapi_offline") / "static"))


@router.get("/openapi.json")
def openapi(request: Request) -> Any:
    return JSONResponse(request.app.openapi())


def docs_policy(html: str) -> str:
    """The docs page's content policy: the archive's own files and the page's own inline
    scripts (each by its sha256), nothing else."""
    hashes = " ".join(
        "'sha256-" + base64.b64encode(hashlib.sha256(s.encode()).digest()).decode() + "'"
        for s in _INLINE_SCRIPT.findall(html)
    )
    return (
        f"default-src 'none'; script-src 'self' {hashes}; style-src 'self' 'unsafe-inline'; "
        "img-src 'self' data:; connect-src 'self'; form-action 'self'; "
        "frame-ancestors 'none'; base-uri 'none'"
    )


@router.get("/docs")
def docs(request: Request) -> Any:
    page = get_swagger_ui_html(
        openapi_url=OPENAPI_URL,
        title=request.app.title + " API",
        swagger_js_url=f"{ASSETS_URL}/swagger-ui-bundle.js",
        swagger_css_url=f"{ASSETS_URL}/swagger-ui.css",
        swagger_favicon_url="data:,",
        # no badge from the public validator (validator.swagger.io): nothing leaves the archive
        swagger_ui_parameters={"validatorUrl": None},
    )
    page.headers["Content-Security-Policy"] = docs_policy(bytes(page.body).decode())
    return page


@router.get("/docs/assets/{name}")
def docs_asset(name: str) -> Any:
    """One of Swagger UI's files (:data:`ASSETS`); 404 for any other name."""
    if name not in ASSETS:
        raise NotFound(f"no docs asset {name!r}")
    return FileResponse(
        assets_dir() / name,
        media_type=ASSETS[name],
        headers={"Cache-Control": "private, max-age=86400"},
    )
