"""Backends behind one interface: ``make_proposer(backend, **options)`` and
``make_assessor(backend, **options)``.

========================  =====================================================================
``openai``                OpenAI Responses API (GPT-5 by default), strict JSON schema; key from
                          ``OPENAI_API_KEY`` only.
``openai-compatible``     Chat Completions of any OpenAI-compatible server (vLLM, Ollama,
                          llama.cpp server, LM Studio) at ``base_url``; a VLM on the robot.
``offline``               No model, no network: :mod:`culvert_vision.perception.offline`.
``sim-oracle``            Simulator truth through an error model (a test double, never a default).
``replay``                Answers recorded in an earlier mission's journal (``run_dir``).
========================  =====================================================================

Heavy or optional parts (the ``openai`` package, the simulator, the mission journal) are
imported only when their backend is made.
"""

from __future__ import annotations

import importlib
from typing import Any

from culvert_vision.vlm.types import Assessor, Proposer

BACKENDS: tuple[str, ...] = ("openai", "openai-compatible", "offline", "sim-oracle", "replay")
DEFAULT_BACKEND = "offline"


class BackendError(ValueError):
    """A backend name or its options are wrong; the message lists what is allowed."""


def _lazy(module: str) -> Any:
    """Import a rim module only when its backend is made, with a message if it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BackendError(f"this backend needs {module}, which cannot be imported: {exc}") from exc


def _check_backend(backend: str) -> str:
    b = backend.strip().lower().replace("_", "-")
    if b not in BACKENDS:
        import difflib

        hint = difflib.get_close_matches(b, BACKENDS, n=1)
        more = f" (did you mean '{hint[0]}'?)" if hint else ""
        raise BackendError(
            f"unknown VLM backend '{backend}'{more}; choose one of {', '.join(BACKENDS)}"
        )
    return b


def _pop_unknown(options: dict[str, Any], allowed: set[str], backend: str) -> None:
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise BackendError(
            f"backend '{backend}' does not take option(s) {', '.join(unknown)}; "
            f"it takes: {', '.join(sorted(allowed)) or 'none'}"
        )


def _oracle_parts(options: dict[str, Any]) -> tuple[Any, Any, int]:
    import dataclasses

    oracle = _lazy("culvert_vision.sim.oracle")  # the simulator is a rim adapter
    error_keys = {f.name for f in dataclasses.fields(oracle.OracleErrorModel)}
    _pop_unknown(options, {"scene", "seed", "error_model", *error_keys}, "sim-oracle")
    scene = options.get("scene")
    if scene is None:
        raise BackendError(
            "backend 'sim-oracle' needs scene= (a Scene or a scene name like 'culvert-110')"
        )
    if isinstance(scene, str):
        scene = _lazy("culvert_vision.sim").load_scene(scene)
    em = options.get("error_model")
    if em is None:
        em = oracle.OracleErrorModel(**{k: options[k] for k in error_keys if k in options})
    elif set(options) & error_keys:
        raise BackendError("give either error_model= or its fields (miss_rate=, ...), not both")
    return scene, em, int(options.get("seed", 0))


#: What each role is made from, per backend: (offline class, openai factory, oracle class,
#: replay class); one table, so that a backend added for one role is added for both.
_MAKERS: dict[str, tuple[str, str, str, str]] = {
    "proposer": ("OfflineProposer", "make_openai_proposer", "SimOracleProposer", "ReplayProposer"),
    "assessor": ("OfflineAssessor", "make_openai_assessor", "SimOracleAssessor", "ReplayAssessor"),
}


def _make(role: str, backend: str, options: dict[str, Any]) -> Any:
    offline_cls, openai_factory, oracle_cls, replay_cls = _MAKERS[role]
    b = _check_backend(backend)
    if b == "offline":
        from culvert_vision.perception import offline

        return getattr(offline, offline_cls)(**options)
    if b in ("openai", "openai-compatible"):
        from culvert_vision.vlm.backends import openai_api

        return getattr(openai_api, openai_factory)(b, **options)
    if b == "sim-oracle":
        oracle = _lazy("culvert_vision.sim.oracle")
        scene, em, seed = _oracle_parts(dict(options))
        return getattr(oracle, oracle_cls)(scene, em, seed)
    _pop_unknown(options, {"run_dir"}, "replay")
    if "run_dir" not in options:
        raise BackendError("backend 'replay' needs run_dir= (the folder of an earlier mission)")
    replay = _lazy("culvert_vision.mission.replay")
    return getattr(replay, replay_cls)(options["run_dir"])


def make_proposer(backend: str = DEFAULT_BACKEND, **options: Any) -> Proposer:
    """A proposer for ``backend`` (see the module docstring); ``options`` go to its config.

    openai / openai-compatible: ``model``, ``prompt``, ``box_format``, ``timeout_s``,
    ``max_retries``, ``deadline_s``, ``max_output_tokens``, ... (see
    :class:`culvert_vision.vlm.backends.openai_api.VlmConfig`), ``base_url`` for the latter.
    offline: :class:`culvert_vision.perception.offline.OfflineConfig` fields and ``circle``.
    sim-oracle: ``scene``, ``seed``, ``miss_rate``, ``false_alarm_rate``, ``jitter``,
    ``confidence_noise``, ``latency_s``, ... (the fields of ``OracleErrorModel``, or
    ``error_model=``). replay: ``run_dir``.
    """
    proposer: Proposer = _make("proposer", backend, options)
    return proposer


def make_assessor(backend: str = DEFAULT_BACKEND, **options: Any) -> Assessor:
    """An assessor for ``backend``; options as for :func:`make_proposer` (offline takes the
    thresholds of :class:`culvert_vision.perception.offline.OfflineAssessor`)."""
    assessor: Assessor = _make("assessor", backend, options)
    return assessor


__all__ = ["BACKENDS", "DEFAULT_BACKEND", "BackendError", "make_assessor", "make_proposer"]
