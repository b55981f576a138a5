"""The server side of ``archive push`` under ``/api/push`` (robot tokens only, on the router;
a session is refused): the manifest, each file verified as it arrives (resumable within a
file: ``GET``/``HEAD`` says how many bytes arrived, ``PUT`` with ``Content-Range`` sends the
rest), then the import (:mod:`..services.staging`, :mod:`..services.imports`)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from culvert_vision.archive.errors import ArchiveError
from culvert_vision.archive.services.imports import commit_push, imported_push, start_push
from culvert_vision.archive.services.staging import (
    PushError,
    Receiver,
    parse_content_range,
    parse_manifest,
)
from culvert_vision.archive.web import schemas as sc
from culvert_vision.archive.web.context import WebContext
from culvert_vision.archive.web.deps import BoundedJsonRoute, context, robot_token

router = APIRouter(
    prefix="/api/push",
    tags=["push"],
    dependencies=[Depends(robot_token)],
    route_class=BoundedJsonRoute,
)


def _start(ctx: WebContext, body: sc.ManifestIn) -> dict[str, Any]:
    m = parse_manifest(body.model_dump(), ctx.cfg.limits)
    with ctx.archive.session() as s:
        return start_push(s, ctx.staging, m, ctx.cfg.limits)


@router.post("", response_model=sc.PushStarted, response_model_exclude_unset=True)
async def push_manifest(body: sc.ManifestIn, ctx: WebContext = Depends(context)) -> Any:
    """A run's manifest in; what is missing, present and partly sent out (or the inspection
    when this run was imported already)."""
    return await run_in_threadpool(_start, ctx, body)


@router.get("/{push_id}/files/{path:path}", response_model=sc.FileStatus)
@router.head("/{push_id}/files/{path:path}", response_model=sc.FileStatus)
async def push_file_status(push_id: str, path: str, ctx: WebContext = Depends(context)) -> Any:
    """How many bytes of a file arrived (JSON, and the ``Upload-Offset`` header)."""
    m = ctx.staging.manifest(push_id, ctx.cfg.limits)
    entry = m.by_path().get(path)
    if entry is None:
        raise PushError(f"{path} is not in this push's manifest", 404)
    n = ctx.staging.received(m, entry)
    return JSONResponse(
        {"path": path, "size": entry.size, "received": n, "complete": n == entry.size},
        headers={"Upload-Offset": str(n)},
    )


@router.put("/{push_id}/files/{path:path}", response_model=sc.FileReceived)
async def push_file(
    request: Request, push_id: str, path: str, ctx: WebContext = Depends(context)
) -> Any:
    """A file's bytes (all, or from ``Content-Range``'s start), checked as they arrive."""
    from starlette.requests import ClientDisconnect

    m = ctx.staging.manifest(push_id, ctx.cfg.limits)
    declared = request.headers.get("content-length")
    entry = m.by_path().get(path)
    if entry is None:
        raise PushError(f"{path} is not in this push's manifest", 404)
    start, end = parse_content_range(request.headers.get("content-range"), entry.size)
    rest = end + 1 - start
    # fewer is a cut piece (the next PUT goes on from there); more cannot be this file
    if declared is not None and declared.isdigit() and int(declared) > rest:
        raise PushError(
            f"{path}: Content-Length {declared} is over the {rest} bytes from byte "
            f"{start} to {end} (the manifest says {entry.size} in all)",
            413,
        )
    rec = await run_in_threadpool(Receiver, ctx.staging, m, path, start, end)
    try:
        async for chunk in request.stream():
            rec.write(chunk)
        complete = rec.finish()
    except PushError:
        rec.abort()
        raise
    except ClientDisconnect:
        rec.keep()  # the resumed upload sends the rest
        raise PushError(f"{path}: the connection dropped after {rec.n} bytes", 400) from None
    except BaseException:
        rec.keep()
        raise
    return {"path": path, "sha256": entry.sha256, "received": rec.n, "verified": complete}


def _commit(ctx: WebContext, push_id: str) -> dict[str, Any]:
    # Idempotent: a second robot's push of the same run (or a retry whose answer was lost)
    # finds the inspection the first commit made, whatever became of the staged files.
    with ctx.archive.session() as s:
        done = imported_push(s, push_id)
    if done is not None:
        return done
    m = ctx.staging.manifest(push_id, ctx.cfg.limits)
    try:
        with ctx.archive.session() as s:
            out = commit_push(s, ctx.store, ctx.staging, m)
    except (ArchiveError, OSError):
        with ctx.archive.session() as s:  # the same run imported at the same time elsewhere
            done = imported_push(s, push_id)
        if done is None:
            raise
        return done
    ctx.staging.discard(m.push_id)  # after the commit: a failed one keeps the staged files
    return out


@router.post("/{push_id}/commit", response_model=sc.PushImported)
async def push_commit(push_id: str, ctx: WebContext = Depends(context)) -> Any:
    """Import the push once every file has arrived (409 naming the missing ones)."""
    return await run_in_threadpool(_commit, ctx, push_id)
