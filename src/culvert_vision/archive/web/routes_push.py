"""The server side of ``archive push`` under ``/api/push`` (robot tokens only): the manifest,
each file verified as it arrives (resumable within a file: ``GET``/``HEAD`` says how many
bytes arrived, ``PUT`` with ``Content-Range`` sends the rest), then the import (see
:mod:`.pushserver`)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request  # routes' annotations resolve from these names
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from culvert_vision.archive.models import ApiToken
from culvert_vision.archive.services.staging import PushError, Receiver, parse_content_range
from culvert_vision.archive.web.context import (
    HttpError,
    WebContext,
)


def add_routes(app: FastAPI, ctx: WebContext) -> None:
    """Register this module's routes on ``app``."""

    def robot(request: Request) -> ApiToken:
        with ctx.archive.session() as s:
            w = ctx.who_of(request, s)
            if w.token is None:
                raise HttpError(401, "push needs a robot token: Authorization: Bearer <token>")
            return w.token

    @app.post("/api/push")
    async def push_manifest(request: Request) -> Any:
        from culvert_vision.archive.models import Culvert, Inspection
        from culvert_vision.archive.services.staging import parse_manifest

        await run_in_threadpool(robot, request)
        doc = await ctx.json_of(request)
        m = parse_manifest(doc, ctx.cfg.limits)

        def answer() -> dict[str, Any]:
            with ctx.archive.session() as s:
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
            ctx.staging.sweep(ctx.cfg.limits.upload_max_age_s)
            ctx.staging.open(m)
            present = ctx.staging.present(m)
            return {
                "push_id": m.push_id,
                "inspection_id": None,
                "imported": False,
                "missing": [f.path for f in m.files if f.path not in present],
                "present": sorted(present),
                # missing files of which some bytes arrived: send from there
                "partial": ctx.staging.partials(m),
            }

        return await run_in_threadpool(answer)

    @app.api_route("/api/push/{push_id}/files/{path:path}", methods=["GET", "HEAD"])
    async def push_file_status(request: Request, push_id: str, path: str) -> Any:
        """How many bytes of a file arrived (JSON, and the ``Upload-Offset`` header)."""
        from fastapi.responses import JSONResponse

        await run_in_threadpool(robot, request)
        m = ctx.staging.manifest(push_id, ctx.cfg.limits)
        entry = m.by_path().get(path)
        if entry is None:
            raise PushError(f"{path} is not in this push's manifest", 404)
        n = ctx.staging.received(m, entry)
        return JSONResponse(
            {"path": path, "size": entry.size, "received": n, "complete": n == entry.size},
            headers={"Upload-Offset": str(n)},
        )

    @app.put("/api/push/{push_id}/files/{path:path}")
    async def push_file(request: Request, push_id: str, path: str) -> Any:
        from starlette.requests import ClientDisconnect

        await run_in_threadpool(robot, request)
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
        return {
            "path": path,
            "sha256": entry.sha256,
            "received": rec.n,
            "verified": complete,
        }

    @app.post("/api/push/{push_id}/commit")
    async def push_commit(request: Request, push_id: str) -> Any:
        from culvert_vision.archive.importer import import_run

        await run_in_threadpool(robot, request)
        m = ctx.staging.manifest(push_id, ctx.cfg.limits)

        def commit() -> dict[str, Any]:
            present = ctx.staging.present(m)
            missing = [f.path for f in m.files if f.path not in present]
            if missing:
                raise PushError(
                    f"{len(missing)} file(s) have not arrived: " + ", ".join(missing[:5]), 409
                )
            with ctx.archive.session() as s:
                res = import_run(s, ctx.store, ctx.staging.run_dir(m), m.culvert_id)
                if res.inspection.manifest_sha256 != m.push_id:  # staged files are verified
                    raise PushError("the staged run differs from its manifest", 409)
                out = {
                    "inspection_id": res.inspection.id,
                    "created": res.created,
                    "notes": res.notes,
                    "culvert_id": m.culvert_id,
                    "mission_id": res.inspection.mission_id,
                }
            ctx.staging.discard(m.push_id)
            return out

        return await run_in_threadpool(commit)
