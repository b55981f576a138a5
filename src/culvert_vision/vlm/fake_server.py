"""A scripted OpenAI-compatible HTTP server on 127.0.0.1, for tests and for trying a setup
without a model: it speaks ``POST /v1/responses`` and ``POST /v1/chat/completions`` well
enough for the real ``openai`` client, and answers from a script of :class:`Reply` objects
(text in any box format, truncated, refused, slow, HTTP errors with retry hints, garbage).

    with FakeOpenAIServer() as srv:
        srv.push(Reply(text='[{"reason": "rust", "probability": 1, "bbox": [10, 10, 30, 40]}]'))
        proposer = make_proposer("openai-compatible", base_url=srv.base_url, model="m")
        # make_proposer: culvert_vision.app.vlm

Stdlib only; one daemon thread per request; nothing leaves the loopback interface.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Reply:
    """One scripted answer. ``status`` != 200 sends an OpenAI-style error body; ``text`` is
    the model's answer text; ``finish`` 'length' marks it truncated; ``refusal`` sends a
    refusal instead of text; ``delay_s`` waits before answering; ``raw_body`` sends these bytes
    as they are (for garbage that is not even JSON)."""

    text: str | None = None
    status: int = 200
    finish: str = "stop"
    refusal: str | None = None
    delay_s: float = 0.0
    headers: dict[str, str] = field(default_factory=dict)
    error_message: str = "scripted error"
    raw_body: bytes | None = None


@dataclass
class Request:
    """What the server received (for tests to inspect)."""

    path: str
    headers: dict[str, str]
    body: dict[str, Any]


class FakeOpenAIServer:
    """See the module docstring. ``reject_schema``: answer HTTP 400 to any Chat Completions
    request that carries ``response_format`` (as servers without structured outputs do).
    ``GET /v1/models`` lists ``models`` (none: an empty list). With ``api_key`` set, any
    request without ``Authorization: Bearer <api_key>`` gets HTTP 401, as a real server's."""

    def __init__(
        self,
        *,
        reject_schema: bool = False,
        default: Reply | None = None,
        models: tuple[str, ...] = (),
        api_key: str | None = None,
    ) -> None:
        self.reject_schema = reject_schema
        self.models = tuple(models)
        self.api_key = api_key
        self.default = default or Reply(text="[]")
        self.requests: list[Request] = []
        self._script: list[Reply] = []
        self._lock = threading.Lock()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- script ------------------------------------------------------------------------------
    def push(self, *replies: Reply) -> None:
        """Queue replies; each request takes the next, the default when none is left."""
        with self._lock:
            self._script.extend(replies)

    def _next(self) -> Reply:
        with self._lock:
            return self._script.pop(0) if self._script else self.default

    # -- life cycle --------------------------------------------------------------------------
    @property
    def base_url(self) -> str:
        if self._httpd is None:
            raise RuntimeError("the server is not started")
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}/v1"

    def start(self) -> str:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: Any) -> None:  # quiet
                del format, args

            def do_POST(self) -> None:
                n = int(self.headers.get("content-length", "0"))
                raw = self.rfile.read(n) if n else b""
                try:
                    body = json.loads(raw or b"{}")
                except json.JSONDecodeError:
                    body = {}
                server.requests.append(Request(self.path, dict(self.headers.items()), body))
                if server._authorized(self):
                    server._answer(self, body)

            def do_GET(self) -> None:
                server.requests.append(Request(self.path, dict(self.headers.items()), {}))
                if not server._authorized(self):
                    return
                if self.path.rstrip("/").endswith("/models"):
                    data = [
                        {"id": m, "object": "model", "created": 0, "owned_by": "fake"}
                        for m in server.models
                    ]
                    server._send(self, 200, {"object": "list", "data": data})
                else:
                    server._send(
                        self, 404, {"error": {"message": f"no route {self.path}", "type": "x"}}
                    )

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(
            target=self._httpd.serve_forever,
            kwargs={"poll_interval": 0.02},  # so that stop() returns at once
            daemon=True,
            name="fake-openai",
        )
        self._thread.start()
        return self.base_url

    def stop(self) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None

    def __enter__(self) -> FakeOpenAIServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- answers -----------------------------------------------------------------------------
    def _authorized(self, h: BaseHTTPRequestHandler) -> bool:
        """True when no key is required or the right one came; else answers 401."""
        if self.api_key is None or h.headers.get("authorization") == f"Bearer {self.api_key}":
            return True
        error = {"message": "Incorrect API key provided", "type": "invalid_request_error"}
        self._send(h, 401, {"error": {**error, "code": "invalid_api_key", "param": None}})
        return False

    def _answer(self, h: BaseHTTPRequestHandler, body: dict[str, Any]) -> None:
        path = h.path.rstrip("/")
        if path.endswith("/chat/completions") and self.reject_schema and "response_format" in body:
            self._send(
                h,
                400,
                {
                    "error": {
                        "message": "response_format 'json_schema' is not supported",
                        "type": "invalid_request_error",
                        "param": "response_format",
                        "code": None,
                    }
                },
            )
            return
        reply = self._next()
        if reply.delay_s > 0:
            time.sleep(reply.delay_s)
        if reply.raw_body is not None:
            self._send_bytes(h, reply.status, reply.raw_body, reply.headers)
            return
        if reply.status != 200:
            self._send(
                h,
                reply.status,
                {
                    "error": {
                        "message": reply.error_message,
                        "type": "scripted",
                        "param": None,
                        "code": None,
                    }
                },
                reply.headers,
            )
            return
        model = str(body.get("model", "fake"))
        if path.endswith("/responses"):
            self._send(h, 200, _responses_body(reply, model), reply.headers)
        elif path.endswith("/chat/completions"):
            self._send(h, 200, _chat_body(reply, model), reply.headers)
        else:
            self._send(h, 404, {"error": {"message": f"no route {h.path}", "type": "not_found"}})

    @staticmethod
    def _send(
        h: BaseHTTPRequestHandler,
        status: int,
        obj: dict[str, Any],
        headers: dict[str, str] | None = None,
    ) -> None:
        FakeOpenAIServer._send_bytes(h, status, json.dumps(obj).encode(), headers)

    @staticmethod
    def _send_bytes(
        h: BaseHTTPRequestHandler, status: int, data: bytes, headers: dict[str, str] | None = None
    ) -> None:
        try:
            h.send_response(status)
            h.send_header("content-type", "application/json")
            h.send_header("content-length", str(len(data)))
            for k, v in (headers or {}).items():
                h.send_header(k, v)
            h.end_headers()
            h.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
            pass


def _usage() -> dict[str, int]:
    return {"input_tokens": 10, "output_tokens": 10, "total_tokens": 20}


def _responses_body(reply: Reply, model: str) -> dict[str, Any]:
    content: list[dict[str, Any]]
    if reply.refusal is not None:
        content = [{"type": "refusal", "refusal": reply.refusal}]
    else:
        content = [{"type": "output_text", "text": reply.text or "", "annotations": []}]
    truncated = reply.finish == "length"
    return {
        "id": "resp_fake",
        "object": "response",
        "created_at": int(time.time()),
        "model": model,
        "status": "incomplete" if truncated else "completed",
        "incomplete_details": {"reason": "max_output_tokens"} if truncated else None,
        "output": [
            {
                "type": "message",
                "id": "msg_fake",
                "status": "completed",
                "role": "assistant",
                "content": content,
            }
        ],
        "parallel_tool_calls": False,
        "tool_choice": "auto",
        "tools": [],
        "usage": {
            **_usage(),
            "input_tokens_details": {"cached_tokens": 0},
            "output_tokens_details": {"reasoning_tokens": 0},
        },
    }


def _chat_body(reply: Reply, model: str) -> dict[str, Any]:
    msg: dict[str, Any] = {"role": "assistant", "content": reply.text, "refusal": reply.refusal}
    if reply.refusal is not None:
        msg["content"] = None
    return {
        "id": "chatcmpl-fake",
        "object": "chat.completion",
        "created": int(time.time()),
        "model": model,
        "choices": [{"index": 0, "message": msg, "finish_reason": reply.finish, "logprobs": None}],
        "usage": {"prompt_tokens": 10, "completion_tokens": 10, "total_tokens": 20},
    }


__all__ = ["FakeOpenAIServer", "Reply", "Request"]
