"""VLM backends over the OpenAI API and the servers that speak it.

- ``openai``: the Responses API (the paper's GPT-5), image as a base64 data URL, strict JSON
  schema through ``text.format``; the key from ``OPENAI_API_KEY`` only.
- ``openai-compatible``: Chat Completions with ``response_format`` json_schema at ``base_url``
  (vLLM, Ollama, llama.cpp server, LM Studio). A server that rejects the schema (HTTP 400) is
  asked again with the schema described in the prompt instead, and remembered.

Retries with backoff on 408/409/429/5xx and connection errors follow the ``openai`` client's
rules (``Retry-After`` honoured, else 0.5 s doubling to 8 s with jitter) but run here, one
attempt per worker thread (``max_retries``, ``timeout`` per attempt), so that ``deadline_s``
bounds a whole call, retries and the one re-ask of a truncated answer included, and a request
abandoned at the deadline ends at its own HTTP timeout instead of retrying on in the
background. Proposers and assessors never raise for a bad
answer or a failed call: they return a typed :class:`~culvert_vision.core.ports.VlmFailure`.
The API key is scrubbed from everything kept (raw answers, failure messages, meta).
"""

from __future__ import annotations

import email.utils
import functools
import json
import logging
import os
import random
import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from culvert_vision.core.observation import Camera1Frame, Camera2Frame, WallMosaic
from culvert_vision.core.ports import (
    AssessmentResult,
    CheckResult,
    FailureKind,
    ProposalResult,
    RoiProposal,
    VlmFailure,
)
from culvert_vision.errors import BackendError, MissingExtraError, require_extra
from culvert_vision.vlm.images import data_url, prepare_image, resize_rgb
from culvert_vision.vlm.parsing import BOX_FORMATS, parse_assessment, parse_proposals
from culvert_vision.vlm.prompts import (
    DEFAULT_ASSESSMENT_PROMPT,
    DEFAULT_PROPOSAL_PROMPT,
    Prompt,
    load_prompt,
)
from culvert_vision.vlm.schemas import answer_schema

log = logging.getLogger(__name__)

OPENAI_KEY_ENV = "OPENAI_API_KEY"
COMPATIBLE_KEY_ENV = "OPENAI_COMPATIBLE_API_KEY"
DEFAULT_OPENAI_MODEL = "gpt-5"
PREFLIGHT_TIMEOUT_S = 10.0  # the pre-flight request: a server that cannot answer a list is down


class VlmConfig(BaseModel):
    """Settings of an OpenAI-API backend (config beside the backend, LeRobot style)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    model: str | None = None  # openai: gpt-5; openai-compatible: required
    base_url: str | None = None  # openai-compatible: e.g. http://robot:8000/v1
    prompt: str | None = None  # name or path; default proposal-v1 / assessment-v1
    box_format: str = "auto"
    structured: bool | None = None  # send the strict schema; None: as the prompt file says
    timeout_s: float = Field(default=120.0, gt=0)  # per HTTP attempt
    max_retries: int = Field(default=2, ge=0)  # retries with backoff after a retryable failure
    deadline_s: float = Field(default=300.0, gt=0)  # a whole call, all attempts together
    max_output_tokens: int = Field(default=16000, ge=16)  # gpt-5 spends some on reasoning
    truncation_retry_factor: float = Field(default=2.0, ge=1.0)
    image_max_side: int = Field(default=2048, ge=64)
    image_detail: Literal["auto", "low", "high"] = "high"
    qwen_resize: bool | None = None  # None: when the box format or the model is Qwen2.5-VL
    reasoning_effort: str | None = None  # Responses API: minimal | low | medium | high
    temperature: float | None = None
    api_key_env: str | None = None  # openai-compatible only; openai reads OPENAI_API_KEY
    closeup_max_side: int = Field(default=1536, ge=64)  # assessment images


# -- secrets ------------------------------------------------------------------------------------
_KEYLIKE = re.compile(r"\b(sk-[A-Za-z0-9_\-]{6,}|Bearer\s+[A-Za-z0-9_\-.=]{6,})")


def scrub(value: Any, secrets: Sequence[str | None] = ()) -> Any:
    """``value`` with every secret, and anything shaped like an API key, replaced by
    '[redacted]'; strings inside dicts and lists are scrubbed too."""
    if isinstance(value, str):
        out = value
        for s in secrets:
            if s and len(s) >= 4:
                out = out.replace(s, "[redacted]")
        return _KEYLIKE.sub("[redacted]", out)
    if isinstance(value, dict):
        return {k: scrub(v, secrets) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(scrub(v, secrets) for v in value)
    return value


# -- one request ----------------------------------------------------------------------------------
@dataclass
class _Answer:
    text: str | None = None
    finish_reason: str | None = None  # 'stop' | 'length' | ...
    refusal: str | None = None
    usage: dict[str, Any] = field(default_factory=dict)
    model: str | None = None


class _CallFailed(Exception):
    def __init__(self, kind: FailureKind, message: str) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message


def _map_error(exc: BaseException) -> _CallFailed:
    """An exception of the openai client -> a failure kind and a message naming the fix."""
    import openai

    if isinstance(exc, openai.APITimeoutError):
        return _CallFailed("timeout", "the request timed out (raise timeout_s / deadline_s?)")
    if isinstance(exc, openai.APIConnectionError):
        return _CallFailed(
            "connection", f"cannot reach the server: {exc} (check base_url and the link)"
        )
    if isinstance(exc, openai.AuthenticationError | openai.PermissionDeniedError):
        return _CallFailed(
            "auth", f"the server refused the credentials ({exc.status_code}): check the API key"
        )
    if isinstance(exc, openai.RateLimitError):
        return _CallFailed("rate_limit", f"rate limited after retries: {exc.message}")
    if isinstance(exc, openai.APIStatusError):
        kind: FailureKind = "server" if exc.status_code >= 500 else "other"
        return _CallFailed(kind, f"HTTP {exc.status_code}: {exc.message}")
    return _CallFailed("other", f"{type(exc).__name__}: {exc}")


#: Statuses worth another try (and any 5xx), as the openai client decides.
_RETRY_STATUS = frozenset({408, 409, 429})


def _retry_after_s(headers: Any) -> float | None:
    """The server's ``retry-after-ms`` / ``retry-after`` (seconds or an HTTP date), if any."""
    try:
        ms = headers.get("retry-after-ms")
        if ms is not None:
            return float(ms) / 1000.0
        value = headers.get("retry-after")
        if value is None:
            return None
        try:
            return float(value)
        except ValueError:
            when = email.utils.parsedate_to_datetime(value)
            return when.timestamp() - time.time()
    except (TypeError, ValueError):
        return None


def _retry_wait_s(exc: BaseException, attempt: int, jitter: random.Random) -> float | None:
    """Seconds to wait before retry ``attempt + 1`` after ``exc``, or None when ``exc`` is not
    worth a retry: the rules of the openai client (connection errors and timeouts, 408, 409,
    429, 5xx, or what ``x-should-retry`` says; a ``Retry-After`` up to 60 s, else 0.5 s
    doubling to 8 s less up to 25 % jitter). ``jitter`` is the backend's own generator: the
    global ``random`` state is not touched."""
    import openai

    if isinstance(exc, openai.APIStatusError):
        headers = exc.response.headers
        should = headers.get("x-should-retry")
        if should == "false":
            return None
        if should != "true" and exc.status_code not in _RETRY_STATUS and exc.status_code < 500:
            return None
        hinted = _retry_after_s(headers)
        if hinted is not None and 0 < hinted <= 60:
            return hinted
    elif not isinstance(exc, openai.APIConnectionError):  # APITimeoutError is one too
        return None
    return min(0.5 * 2.0**attempt, 8.0) * (1 - 0.25 * jitter.random())


def _failure_of(exc: Exception) -> VlmFailure:
    """The typed failure of an exception that ended a call (unscrubbed: ``_result`` scrubs)."""
    if isinstance(exc, _CallFailed):
        return VlmFailure(exc.kind, exc.message)
    return VlmFailure("other", f"{type(exc).__name__}: {exc}")


def _run_with_deadline(fn: Any, deadline_s: float) -> Any:
    """Run ``fn()`` in a worker thread; give up (timeout) after ``deadline_s``. The abandoned
    request ends by itself at its own HTTP timeout."""
    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # handed back to the caller's thread
            box["error"] = exc

    t = threading.Thread(target=work, daemon=True, name="vlm-request")
    t.start()
    t.join(max(deadline_s, 0.0))
    if t.is_alive():
        raise _CallFailed("timeout", f"no answer within the call deadline of {deadline_s:.1f} s")
    if "error" in box:
        raise box["error"]
    return box["value"]


class _Transport:
    """Sends one prompt (system, user text, images) and returns the answer."""

    def __init__(self, client: Any, cfg: VlmConfig, model: str) -> None:
        self.client = client
        self.cfg = cfg
        self.model = model
        self.schema_rejected = False

    def send(
        self,
        system: str,
        user: str,
        images: list[str],
        schema: tuple[str, dict[str, Any]] | None,
        max_tokens: int,
        timeout_s: float,
    ) -> _Answer:
        raise NotImplementedError


class ResponsesTransport(_Transport):
    """The OpenAI Responses API."""

    def send(
        self,
        system: str,
        user: str,
        images: list[str],
        schema: tuple[str, dict[str, Any]] | None,
        max_tokens: int,
        timeout_s: float,
    ) -> _Answer:
        content: list[dict[str, Any]] = [{"type": "input_text", "text": user}]
        content += [
            {"type": "input_image", "image_url": u, "detail": self.cfg.image_detail} for u in images
        ]
        kwargs: dict[str, Any] = {
            "model": self.model,
            "instructions": system,
            "input": [{"role": "user", "content": content}],
            "max_output_tokens": max_tokens,
        }
        if schema is not None:
            kwargs["text"] = {
                "format": {
                    "type": "json_schema",
                    "name": schema[0],
                    "schema": schema[1],
                    "strict": True,
                }
            }
        if self.cfg.reasoning_effort:
            kwargs["reasoning"] = {"effort": self.cfg.reasoning_effort}
        if self.cfg.temperature is not None:
            kwargs["temperature"] = self.cfg.temperature
        resp = self.client.with_options(timeout=timeout_s).responses.create(**kwargs)
        texts: list[str] = []
        refusal = None
        for item in getattr(resp, "output", None) or []:
            if getattr(item, "type", None) != "message":
                continue
            for part in getattr(item, "content", None) or []:
                ptype = getattr(part, "type", None)
                if ptype == "output_text":
                    texts.append(getattr(part, "text", "") or "")
                elif ptype == "refusal":
                    refusal = getattr(part, "refusal", None) or "refused"
        status = getattr(resp, "status", None)
        details = getattr(resp, "incomplete_details", None)
        reason = getattr(details, "reason", None) if details is not None else None
        finish = (
            "length"
            if status == "incomplete" and reason == "max_output_tokens"
            else ("content_filter" if reason == "content_filter" else "stop")
        )
        usage = getattr(resp, "usage", None)
        return _Answer(
            text="".join(texts) if texts else None,
            finish_reason=finish,
            refusal=refusal,
            usage=usage.model_dump() if usage is not None and hasattr(usage, "model_dump") else {},
            model=getattr(resp, "model", None),
        )


class ChatTransport(_Transport):
    """Chat Completions, as OpenAI-compatible servers implement it."""

    def send(
        self,
        system: str,
        user: str,
        images: list[str],
        schema: tuple[str, dict[str, Any]] | None,
        max_tokens: int,
        timeout_s: float,
    ) -> _Answer:
        import openai

        content: list[dict[str, Any]] = [{"type": "text", "text": user}]
        content += [{"type": "image_url", "image_url": {"url": u}} for u in images]
        messages: list[dict[str, Any]] = [
            {"role": "system", "content": system},
            {"role": "user", "content": content},
        ]
        kwargs: dict[str, Any] = {
            "model": self.model,
            "messages": messages,
            "max_tokens": max_tokens,
        }
        if self.cfg.temperature is not None:
            kwargs["temperature"] = self.cfg.temperature
        client = self.client.with_options(timeout=timeout_s)
        if schema is not None and not self.schema_rejected:
            try:
                resp = client.chat.completions.create(
                    **kwargs,
                    response_format={
                        "type": "json_schema",
                        "json_schema": {"name": schema[0], "schema": schema[1], "strict": True},
                    },
                )
                return self._answer(resp)
            except openai.BadRequestError as exc:
                # The server does not do structured outputs: describe the schema in the prompt.
                log.info(
                    "server rejected response_format json_schema (%s); falling back to "
                    "JSON in the text",
                    exc.status_code,
                )
                self.schema_rejected = True
        if schema is not None:
            messages[1]["content"][0]["text"] = (
                user
                + "\n\nAnswer with JSON only that follows this JSON schema:\n"
                + json.dumps(schema[1])
            )
        return self._answer(client.chat.completions.create(**kwargs))

    @staticmethod
    def _answer(resp: Any) -> _Answer:
        choices = getattr(resp, "choices", None) or []
        if not choices:
            return _Answer(text=None, finish_reason=None)
        ch = choices[0]
        msg = getattr(ch, "message", None)
        usage = getattr(resp, "usage", None)
        return _Answer(
            text=getattr(msg, "content", None),
            finish_reason=getattr(ch, "finish_reason", None),
            refusal=getattr(msg, "refusal", None),
            usage=usage.model_dump() if usage is not None and hasattr(usage, "model_dump") else {},
            model=getattr(resp, "model", None),
        )


# -- the backends -------------------------------------------------------------------------------
class _OpenAIBase:
    """What proposer and assessor share: client, key, prompt, deadline, scrubbing."""

    kind: Literal["proposal", "assessment"] = "proposal"

    def __init__(self, backend: str, config: VlmConfig) -> None:
        self.name = backend
        self.config = config
        # the client package is the [vlm] extra: say so before any call, at construction
        require_extra("vlm", f"the {backend} VLM backend", "openai")
        if config.box_format not in BOX_FORMATS:
            raise BackendError(
                f"unknown box format '{config.box_format}'; choose one of {', '.join(BOX_FORMATS)}"
            )
        default_prompt = (
            DEFAULT_PROPOSAL_PROMPT if self.kind == "proposal" else DEFAULT_ASSESSMENT_PROMPT
        )
        self.prompt: Prompt = load_prompt(config.prompt or default_prompt, kind=self.kind)
        if backend == "openai":
            if config.api_key_env not in (None, OPENAI_KEY_ENV):
                raise BackendError("the openai backend reads its key from OPENAI_API_KEY only")
            self.model = config.model or DEFAULT_OPENAI_MODEL
            self._key_env = OPENAI_KEY_ENV
        else:
            if not config.base_url:
                raise BackendError(
                    "the openai-compatible backend needs base_url (e.g. http://localhost:8000/v1)"
                )
            if not config.model:
                raise BackendError(
                    "the openai-compatible backend needs model (the name the server serves)"
                )
            self.model = config.model
            self._key_env = config.api_key_env or COMPATIBLE_KEY_ENV
        self._transport: _Transport | None = None
        self._key: str | None = None
        self._jitter = random.Random()  # retry backoff jitter, apart from the global state

    @property
    def structured(self) -> bool:
        return (
            self.prompt.spec.structured
            if self.config.structured is None
            else self.config.structured
        )

    def _get_transport(self) -> _Transport:
        """The client, made on first use (so a missing key is a failure of the call, typed)."""
        key = os.environ.get(self._key_env)
        if self.name == "openai" and not key:
            raise _CallFailed(
                "auth", f"{OPENAI_KEY_ENV} is not set: export it, or use --vlm offline"
            )
        key = key or "not-needed"  # local servers mostly take any key
        if self._transport is None or key != self._key:
            try:
                import openai
            except ImportError as exc:
                raise _CallFailed(
                    "other", str(MissingExtraError("vlm", self.name, "openai"))
                ) from exc
            client = openai.OpenAI(
                api_key=key,
                base_url=self.config.base_url,
                timeout=self.config.timeout_s,
                max_retries=0,  # retried in _ask, inside the call deadline
            )
            cls = ResponsesTransport if self.name == "openai" else ChatTransport
            self._transport = cls(client, self.config, self.model)
            self._key = key
        return self._transport

    def preflight(self) -> list[CheckResult]:
        """Can this backend work? Its key variable is set (``openai``) and accepted: one tiny
        authenticated request (``GET /models``), which also shows whether the server serves
        the model. Never raises; a failed check's detail names the variable or the fix."""
        where = self.config.base_url or "api.openai.com"
        if self.name == "openai" and not os.environ.get(self._key_env):
            return [
                CheckResult(
                    "key", False, f"{self._key_env} is not set: export it, or use --vlm offline"
                )
            ]
        try:
            client = self._get_transport().client.with_options(
                timeout=min(self.config.timeout_s, PREFLIGHT_TIMEOUT_S), max_retries=0
            )
            served = [m.id for m in client.models.list().data]
        except _CallFailed as exc:
            return [CheckResult("client", False, exc.message)]
        except Exception as exc:  # the openai client's errors, mapped below
            import openai

            if isinstance(exc, openai.NotFoundError):  # a server without /models
                return [CheckResult("server", True, f"{where} lists no models; not checked")]
            failed = _map_error(exc)
            if failed.kind == "auth":
                return [
                    CheckResult(
                        "key",
                        False,
                        f"{where} rejected the key in {self._key_env} (HTTP "
                        f"{getattr(exc, 'status_code', '?')}): set the right key in "
                        f"{self._key_env}",
                    )
                ]
            return [CheckResult("server", False, f"{where}: {failed.message}")]
        checks = [CheckResult("key", True, f"{where} accepted the request")]
        if served and self.model not in served:
            shown = ", ".join(served[:8]) + (" ..." if len(served) > 8 else "")
            detail = f"{where} does not serve model '{self.model}'; it serves: {shown} (--model)"
            return [*checks, CheckResult("model", False, detail)]
        return [*checks, CheckResult("model", True, f"model '{self.model}'")]

    def _secrets(self) -> list[str | None]:
        return [self._key, os.environ.get(self._key_env), os.environ.get(OPENAI_KEY_ENV)]

    def _result_fields(
        self, t0: float, failure: VlmFailure | None, raw: str | None, meta: dict[str, Any]
    ) -> tuple[dict[str, Any], list[str | None]]:
        """What every result of this backend carries (who answered, the scrubbed failure, raw
        answer and meta, the latency since ``t0``), and the secrets to scrub the rest with."""
        secrets = self._secrets()
        fields = {
            "backend": self.name,
            "model": self.model,
            "prompt": self.prompt.name,
            "failure": self._logged_failure(failure, secrets),
            "raw": scrub(raw, secrets),
            "latency_s": time.perf_counter() - t0,
            "meta": scrub(meta, secrets),
        }
        return fields, secrets

    def _logged_failure(
        self, failure: VlmFailure | None, secrets: Sequence[str | None]
    ) -> VlmFailure | None:
        """``failure`` with the secrets scrubbed from its message, logged as a warning."""
        if failure is None:
            return None
        failure = VlmFailure(failure.kind, scrub(failure.message, secrets))
        log.warning("%s %s failed (%s): %s", self.name, self.kind, failure.kind, failure.message)
        return failure

    def _ask(
        self, system: str, user: str, images: list[str], t0: float, max_tokens: int
    ) -> _Answer:
        transport = self._get_transport()
        schema = answer_schema(self.prompt.spec.answer) if self.structured else None
        deadline_s = self.config.deadline_s
        for attempt in range(self.config.max_retries + 1):
            remaining = deadline_s - (time.perf_counter() - t0)
            if remaining <= 0:
                raise _CallFailed("timeout", f"call deadline of {deadline_s} s spent")
            per_try = min(self.config.timeout_s, remaining)
            send = functools.partial(
                transport.send, system, user, images, schema, max_tokens, per_try
            )
            try:
                answer: _Answer = _run_with_deadline(send, remaining)
                return answer
            except _CallFailed:
                raise
            except Exception as exc:
                last = attempt == self.config.max_retries
                wait = None if last else _retry_wait_s(exc, attempt, self._jitter)
                if wait is None:
                    raise _map_error(exc) from None
                if wait >= deadline_s - (time.perf_counter() - t0):
                    raise _CallFailed(
                        "timeout",
                        f"call deadline of {deadline_s} s spent before retry {attempt + 1} "
                        f"({_map_error(exc).message})",
                    ) from None
                log.info("%s: retry %d in %.2f s after %s", self.name, attempt + 1, wait, exc)
                time.sleep(wait)
        raise AssertionError("unreachable: the last attempt returns or raises")


class OpenAIProposer(_OpenAIBase):
    """ROI proposals from a VLM over the OpenAI API (``openai`` or ``openai-compatible``)."""

    kind: Literal["proposal", "assessment"] = "proposal"

    def _qwen_resize(self) -> bool:
        if self.config.qwen_resize is not None:
            return self.config.qwen_resize
        from culvert_vision.vlm.parsing import model_hint

        return self.config.box_format == "qwen2.5" or (
            self.config.box_format == "auto" and model_hint(self.model) == "qwen2.5"
        )

    def propose(self, frame: Camera1Frame) -> ProposalResult:
        t0 = time.perf_counter()
        meta: dict[str, Any] = {"prompt_sha256": self.prompt.sha256, "structured": self.structured}
        raw: str | None = None
        try:
            img, img_meta = prepare_image(
                frame.rgb, qwen_resize=self._qwen_resize(), max_side=self.config.image_max_side
            )
            meta.update(img_meta)
            w, h = (int(v) for v in img_meta["sent_size"])
            system, user = self.prompt.render(width=w, height=h)
            url = data_url(img)
            answer = self._ask(system, user, [url], t0, self.config.max_output_tokens)
            raw = answer.text
            meta["finish_reason"] = answer.finish_reason
            meta["usage"] = answer.usage
            if answer.refusal:
                return self._result(
                    t0,
                    (),
                    None,
                    VlmFailure("refusal", f"the model refused: {answer.refusal}"),
                    answer.refusal,
                    meta,
                )
            parsed = self._parse(answer, (w, h))
            cut = answer.finish_reason == "length" or (
                parsed.truncated and (parsed.failure is None or parsed.failure.kind == "truncated")
            )
            if cut:
                # Keep what parsed whole; ask once more with room to finish.
                meta["truncated_first_answer"] = {"rois": len(parsed.rois), "raw": raw}
                tokens = int(self.config.max_output_tokens * self.config.truncation_retry_factor)
                try:
                    again = self._ask(system, user, [url], t0, tokens)
                    p2 = self._parse(again, (w, h))
                    meta["truncation_retry"] = {
                        "max_output_tokens": tokens,
                        "finish_reason": again.finish_reason,
                    }
                    if p2.failure is None and (
                        not p2.truncated or len(p2.rois) >= len(parsed.rois)
                    ):
                        parsed, raw = p2, again.text
                        meta["finish_reason"] = again.finish_reason
                except _CallFailed as exc:
                    meta["truncation_retry"] = {"failure": exc.kind, "message": exc.message}
            meta.update(parsed.meta)
            return self._result(t0, parsed.rois, parsed.box_format, parsed.failure, raw, meta)
        except Exception as exc:  # never raise from propose
            return self._result(t0, (), None, _failure_of(exc), raw, meta)

    def _parse(self, answer: _Answer, size: tuple[int, int]) -> Any:
        return parse_proposals(
            answer.text,
            box_format=self.config.box_format,
            image_size=size,
            model=self.model,
            expected_scale=self.prompt.spec.box_scale,
            expect_confidence=self.prompt.spec.answer == "proposal-v1",
            finish_reason=answer.finish_reason,
        )

    def _result(
        self,
        t0: float,
        rois: tuple[RoiProposal, ...],
        box_format: str | None,
        failure: VlmFailure | None,
        raw: str | None,
        meta: dict[str, Any],
    ) -> ProposalResult:
        fields, secrets = self._result_fields(t0, failure, raw, meta)
        return ProposalResult(
            box_format=box_format,
            rois=tuple(replace(r, rationale=scrub(r.rationale, secrets)) for r in rois),
            **fields,
        )


class OpenAIAssessor(_OpenAIBase):
    """Assessment of a hypothesis from its close-ups by a VLM over the OpenAI API."""

    kind: Literal["proposal", "assessment"] = "assessment"

    def assess(
        self,
        hypothesis: RoiProposal,
        closeups: list[Camera2Frame],
        frame: Camera1Frame | None = None,
        mosaic: WallMosaic | None = None,
    ) -> AssessmentResult:
        t0 = time.perf_counter()
        meta: dict[str, Any] = {"prompt_sha256": self.prompt.sha256, "structured": self.structured}
        raw: str | None = None
        try:
            if not closeups:
                raise _CallFailed("empty", "no close-ups to assess")
            urls = []
            for c in closeups:
                img, _ = prepare_image(c.rgb, max_side=self.config.closeup_max_side)
                urls.append(data_url(img))
            context = ""
            if mosaic is not None:  # a tiled ROI: its tiles, then them registered on the wall
                img, _ = prepare_image(mosaic.rgb, max_side=self.config.closeup_max_side)
                urls.append(data_url(img))
                context = mosaic_context(mosaic)
            if frame is not None:
                crop = _crop(frame.rgb, hypothesis.box)
                if crop is not None:
                    urls.append(data_url(crop))
                    context += ", followed by the region as cropped from the wide image"
            box = "[" + ", ".join(f"{v:.3f}" for v in hypothesis.box) + "]"
            system, user = self.prompt.render(
                rationale=hypothesis.rationale, box=box, n_closeups=len(closeups), context=context
            )
            answer = self._ask(system, user, urls, t0, self.config.max_output_tokens)
            raw = answer.text
            meta["finish_reason"] = answer.finish_reason
            if answer.refusal:
                raise _CallFailed("refusal", f"the model refused: {answer.refusal}")
            parsed = parse_assessment(answer.text, finish_reason=answer.finish_reason)
            if parsed.failure is not None and parsed.failure.kind == "truncated":
                tokens = int(self.config.max_output_tokens * self.config.truncation_retry_factor)
                again = self._ask(system, user, urls, t0, tokens)
                raw = again.text
                parsed = parse_assessment(again.text, finish_reason=again.finish_reason)
                meta["truncation_retry"] = {"max_output_tokens": tokens}
            if parsed.warnings:
                meta["warnings"] = list(parsed.warnings)
            if parsed.rationale:
                meta["rationale"] = parsed.rationale
            return self._result(t0, parsed.label, parsed.description, parsed.failure, raw, meta)
        except Exception as exc:  # never raise from assess
            return self._result(t0, None, "", _failure_of(exc), raw, meta)

    def _result(
        self,
        t0: float,
        label: Any,
        description: str,
        failure: VlmFailure | None,
        raw: str | None,
        meta: dict[str, Any],
    ) -> AssessmentResult:
        fields, secrets = self._result_fields(t0, failure, raw, meta)
        return AssessmentResult(label=label, description=scrub(description, secrets), **fields)


def mosaic_context(m: WallMosaic) -> str:
    """The prompt's words for a tiled ROI's mosaic (the image after its close-ups)."""
    along = m.x_range_m[1] - m.x_range_m[0]
    around = (m.angle_range_rad[1] - m.angle_range_rad[0]) * m.radius_m
    return (
        f", followed by one mosaic of these {m.tiles} close-ups registered on the wall (the "
        f"defect is larger than one close-up): {along:.2f} m along the barrel left to right, "
        f"{around:.2f} m around the wall top to bottom, {m.cell_m * 1000:.1f} mm a pixel, "
        "black where no close-up saw the wall"
    )


def _crop(
    rgb: np.ndarray, box: tuple[float, float, float, float], max_side: int = 768
) -> np.ndarray | None:
    H, W = rgb.shape[:2]
    u0, v0 = int(max(box[0], 0) * W), int(max(box[1], 0) * H)
    u1, v1 = int(np.ceil(min(box[2], 1) * W)), int(np.ceil(min(box[3], 1) * H))
    if u1 - u0 < 4 or v1 - v0 < 4:
        return None
    crop = np.ascontiguousarray(rgb[v0:v1, u0:u1, :3])
    s = min(1.0, max_side / max(crop.shape[:2]))
    if s < 1.0:
        crop = resize_rgb(crop, max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s)))
    return crop


def _config(backend: str, options: dict[str, Any]) -> VlmConfig:
    try:
        return VlmConfig(**options)
    except ValidationError as exc:
        from culvert_vision.config.loader import format_validation_error

        raise BackendError(
            format_validation_error(exc, VlmConfig, f"--vlm {backend} options")
        ) from None


def make_openai_proposer(backend: str, **options: Any) -> OpenAIProposer:
    """``openai`` or ``openai-compatible`` proposer; ``options`` are :class:`VlmConfig` fields."""
    return OpenAIProposer(backend, _config(backend, options))


def make_openai_assessor(backend: str, **options: Any) -> OpenAIAssessor:
    return OpenAIAssessor(backend, _config(backend, options))


__all__ = [
    "ChatTransport",
    "OpenAIAssessor",
    "OpenAIProposer",
    "ResponsesTransport",
    "VlmConfig",
    "make_openai_assessor",
    "make_openai_proposer",
    "scrub",
]
