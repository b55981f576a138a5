"""The VLM backend registry: one entry per ``--vlm`` name, each a pair of small factories with
local imports (so a missing extra is met only by the backend that needs it, and mypy sees every
import).

========================  =====================================================================
``openai``                OpenAI Responses API (GPT-5 by default), strict JSON schema; key from
                          ``OPENAI_API_KEY`` only.
``openai-compatible``     Chat Completions of any OpenAI-compatible server (vLLM, Ollama,
                          llama.cpp server, LM Studio) at ``base_url``; a VLM on the robot.
``offline``               No model, no network: :mod:`culvert_vision.perception.offline`.
``sim-oracle``            Simulator truth through an error model (a test double, never a default).
``replay``                Answers recorded in an earlier mission's journal (``run_dir``).
========================  =====================================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from culvert_vision.config.loader import did_you_mean
from culvert_vision.core.ports import Assessor, Proposer
from culvert_vision.errors import BackendError, InputError

if TYPE_CHECKING:
    from culvert_vision.app.launch import LaunchOptions

DEFAULT_BACKEND = "offline"
#: What a first answer is expected to take where a backend does not say (a VLM over a network).
VLM_LATENCY_S = 45.0
#: Metres between waypoints where neither the user nor the backend says: the paper's VLM
#: finds a defect from 5 m.
VLM_WAYPOINT_SPACING_M = 5.0
#: The offline proposer's: it finds the small dark defects (joints, spalling, seepage in the
#: unlit far field) only within ~2.5 m; at 5 m most of them are seen from one waypoint only,
#: 3.5-5 m ahead, and missed (benchmarks/offline_inspection.py --spacing 2.5 5: recall about
#: 0.46 at 5 m, 0.75+ at 2.5 m, precision and assessment unchanged).
OFFLINE_WAYPOINT_SPACING_M = 2.5

LaunchBuilder = Callable[["LaunchOptions", Any, str], dict[str, Any]]


@dataclass(frozen=True)
class VlmBackend:
    """How one ``--vlm`` backend makes each role from its options (a dict the factory may
    consume; it raises :class:`BackendError` for an option it does not take)."""

    name: str
    summary: str
    proposer: Callable[[dict[str, Any]], Proposer]
    assessor: Callable[[dict[str, Any]], Assessor]
    #: ``(launch options, scene or None, role) -> options`` for ``role`` (proposer/assessor)
    from_launch: LaunchBuilder
    #: the options that ``propose``/``assess`` may take from their own flags
    cli_options: frozenset[str] = frozenset()
    #: what a first answer is expected to take, for the "auto" next-frame policy
    expected_latency_s: Callable[[LaunchOptions], float] = lambda _opts: VLM_LATENCY_S
    #: metres between waypoints when ``--waypoint-spacing`` is not given: how near this
    #: proposer needs a defect to find it
    waypoint_spacing_m: float = VLM_WAYPOINT_SPACING_M
    #: the environment variable holding its key, for messages (None: no key)
    key_env: str | None = None


def _reject_unknown(options: Mapping[str, Any], allowed: set[str], backend: str) -> None:
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise BackendError(
            f"backend '{backend}' does not take option(s) {', '.join(unknown)}; "
            f"it takes: {', '.join(sorted(allowed)) or 'none'}"
        )


# -- options from the launch options (inspect's flags), per backend ---------------------------
def _no_options(opts: LaunchOptions, scene: Any, role: str) -> dict[str, Any]:
    return {}


def _openai_options(opts: LaunchOptions, scene: Any, role: str) -> dict[str, Any]:
    proposer = role == "proposer"
    o = {
        "model": opts.vlm.model,
        "prompt": opts.vlm.proposal_prompt if proposer else opts.vlm.assessment_prompt,
        "box_format": opts.vlm.box_format if proposer else None,
        "base_url": opts.vlm.base_url,
    }
    return {k: v for k, v in o.items() if v is not None}


def _oracle_options(opts: LaunchOptions, scene: Any, role: str) -> dict[str, Any]:
    if scene is None:
        raise BackendError("--vlm sim-oracle needs a simulated scene: add --sim SCENE")
    o: dict[str, Any] = {
        "scene": scene,
        "seed": opts.mission.seed,
        "miss_rate": opts.vlm.oracle_miss_rate,
        "false_alarm_rate": opts.vlm.oracle_false_alarm_rate,
        "jitter": opts.vlm.oracle_jitter,
    }
    if opts.vlm.oracle_latency_s is not None:
        o["latency_s"] = opts.vlm.oracle_latency_s
    if opts.vlm.oracle_rate_limit_rate:
        o["rate_limit_rate"] = opts.vlm.oracle_rate_limit_rate
    return o


def _oracle_latency_s(opts: LaunchOptions) -> float:
    return VLM_LATENCY_S if opts.vlm.oracle_latency_s is None else opts.vlm.oracle_latency_s


def _replay_options(opts: LaunchOptions, scene: Any, role: str) -> dict[str, Any]:
    if not opts.vlm.replay_dir:
        raise BackendError("--vlm replay needs the run folder to replay: use --replay RUN_DIR")
    return {"run_dir": opts.vlm.replay_dir}


_HTTP_CLI = frozenset({"model", "base_url", "prompt", "box_format", "timeout_s"})


# -- offline ------------------------------------------------------------------------------------
def _offline_options_error(exc: Exception, allowed: Iterable[str] = ()) -> BackendError:
    """One line for a bad ``-o KEY=VALUE`` of the offline backend (pydantic's own message is
    several lines with a web address)."""
    from pydantic import ValidationError

    if not isinstance(exc, ValidationError):
        return BackendError(f"backend 'offline': {exc}")
    names = sorted(allowed)
    parts = []
    for e in exc.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(options)"
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown option '{key}'{did_you_mean(key, names)}")
        else:
            parts.append(f"option '{key}': {e['msg']} (got {e.get('input')!r})")
    takes = f"; it takes: {', '.join(names)}" if names else ""
    return BackendError(f"backend 'offline': {'; '.join(parts)}{takes}")


def _offline_proposer(options: dict[str, Any]) -> Proposer:
    from pydantic import ValidationError

    from culvert_vision.perception.offline import OfflineProposer

    try:
        return OfflineProposer(**options)
    except (TypeError, ValidationError) as exc:  # an option it does not take, or a bad value
        raise _offline_options_error(exc, _offline_option_names()) from None


def _offline_option_names() -> list[str]:
    from culvert_vision.perception.offline import OfflineConfig

    return [*OfflineConfig.model_fields, "config", "circle"]


def _offline_assessor(options: dict[str, Any]) -> Assessor:
    from culvert_vision.perception.offline import OfflineAssessor

    try:
        return OfflineAssessor(**options)
    except TypeError as exc:  # an option it does not take
        raise _offline_options_error(exc) from None


# -- openai / openai-compatible -----------------------------------------------------------------
def _openai_proposer(backend: str) -> Callable[[dict[str, Any]], Proposer]:
    def make(options: dict[str, Any]) -> Proposer:
        from culvert_vision.vlm.backends.openai_api import make_openai_proposer

        return make_openai_proposer(backend, **options)

    return make


def _openai_assessor(backend: str) -> Callable[[dict[str, Any]], Assessor]:
    def make(options: dict[str, Any]) -> Assessor:
        from culvert_vision.vlm.backends.openai_api import make_openai_assessor

        return make_openai_assessor(backend, **options)

    return make


# -- sim-oracle ---------------------------------------------------------------------------------
def _oracle_parts(options: dict[str, Any]) -> tuple[Any, Any, int]:
    from culvert_vision.sim.oracle import OracleErrorModel
    from culvert_vision.sim.scene import load_scene

    error_keys = {f.name for f in dataclasses.fields(OracleErrorModel)}
    _reject_unknown(options, {"scene", "seed", "error_model", *error_keys}, "sim-oracle")
    scene = options.get("scene")
    if scene is None:
        raise BackendError(
            "--vlm sim-oracle needs the simulated scene it answers from: add --scene NAME "
            "(e.g. --scene culvert-110; inspect takes it from --sim)"
        )
    if isinstance(scene, str):
        scene = load_scene(scene)
    em = options.get("error_model")
    if em is None:
        try:
            em = OracleErrorModel(**{k: options[k] for k in error_keys if k in options})
        except ValueError as exc:  # a rate out of range: the message names it
            raise BackendError(f"backend 'sim-oracle': {exc}") from None
    elif set(options) & error_keys:
        raise BackendError("give either error_model= or its fields (miss_rate=, ...), not both")
    return scene, em, int(options.get("seed", 0))


def _oracle_proposer(options: dict[str, Any]) -> Proposer:
    from culvert_vision.sim.oracle import SimOracleProposer

    return SimOracleProposer(*_oracle_parts(options))


def _oracle_assessor(options: dict[str, Any]) -> Assessor:
    from culvert_vision.sim.oracle import SimOracleAssessor

    return SimOracleAssessor(*_oracle_parts(options))


# -- replay -------------------------------------------------------------------------------------
def _replay_dir(options: dict[str, Any]) -> Any:
    _reject_unknown(options, {"run_dir"}, "replay")
    if "run_dir" not in options:
        raise BackendError("backend 'replay' needs run_dir= (the folder of an earlier mission)")
    return options["run_dir"]


def _replay_proposer(options: dict[str, Any]) -> Proposer:
    from culvert_vision.mission.replay import ReplayProposer

    return ReplayProposer(_replay_dir(options))


def _replay_assessor(options: dict[str, Any]) -> Assessor:
    from culvert_vision.mission.replay import ReplayAssessor

    return ReplayAssessor(_replay_dir(options))


VLM_BACKENDS: Mapping[str, VlmBackend] = MappingProxyType(
    {
        b.name: b
        for b in (
            VlmBackend(
                "openai",
                "the OpenAI Responses API (GPT-5 by default)",
                _openai_proposer("openai"),
                _openai_assessor("openai"),
                _openai_options,
                cli_options=_HTTP_CLI,
                key_env="OPENAI_API_KEY",
            ),
            VlmBackend(
                "openai-compatible",
                "any OpenAI-compatible server at base_url (vLLM, Ollama, llama.cpp, LM Studio)",
                _openai_proposer("openai-compatible"),
                _openai_assessor("openai-compatible"),
                _openai_options,
                cli_options=_HTTP_CLI,
                key_env="OPENAI_COMPATIBLE_API_KEY",
            ),
            VlmBackend(
                "offline",
                "no model: appearance and depth anomalies",
                _offline_proposer,
                _offline_assessor,
                _no_options,
                expected_latency_s=lambda _opts: 0.0,  # answers at once
                waypoint_spacing_m=OFFLINE_WAYPOINT_SPACING_M,
            ),
            VlmBackend(
                "sim-oracle",
                "the simulator's truth through an error model (a test double)",
                _oracle_proposer,
                _oracle_assessor,
                _oracle_options,
                cli_options=frozenset({"scene"}),
                expected_latency_s=_oracle_latency_s,
            ),
            VlmBackend(
                "replay",
                "answers recorded in an earlier mission's journal",
                _replay_proposer,
                _replay_assessor,
                _replay_options,
                cli_options=frozenset({"run_dir"}),
            ),
        )
    }
)
BACKENDS: tuple[str, ...] = tuple(VLM_BACKENDS)


def vlm_backend(backend: str) -> VlmBackend:
    """The registry entry of ``backend`` (case and ``_``/``-`` do not matter)."""
    b = backend.strip().lower().replace("_", "-")
    if b not in VLM_BACKENDS:
        raise BackendError(
            f"unknown VLM backend '{backend}'{did_you_mean(b, BACKENDS)}; "
            f"choose one of {', '.join(BACKENDS)}"
        )
    return VLM_BACKENDS[b]


def refuse_flags(backend: str, given: Iterable[str], flag_of: Mapping[str, str]) -> None:
    """Refuse the command-line flags a backend does not take (its ``cli_options``), naming
    the backends that do: one rule for ``propose``/``assess`` and ``inspect``. ``given``: the
    options set (``model``, ``prompt``, ``box_format`` ...), ``flag_of``: each one's flag."""
    entry = vlm_backend(backend)
    refused = [k for k in given if k not in entry.cli_options]
    if refused:
        takers = sorted({b.name for b in VLM_BACKENDS.values() if set(refused) <= b.cli_options})
        names = ", ".join(flag_of.get(k, k) for k in refused)
        where = " / ".join(f"--vlm {b}" for b in takers) or "no backend"
        raise InputError(f"{names} apply to {where}, not to --vlm {entry.name}")


def make_proposer(backend: str = DEFAULT_BACKEND, **options: Any) -> Proposer:
    """A proposer for ``backend``; ``options`` go to its config.

    openai / openai-compatible: ``model``, ``prompt``, ``box_format``, ``timeout_s``,
    ``max_retries``, ``deadline_s``, ``max_output_tokens``, ... (see
    :class:`culvert_vision.vlm.backends.openai_api.VlmConfig`), ``base_url`` for the latter.
    offline: :class:`culvert_vision.perception.offline.OfflineConfig` fields and ``circle``.
    sim-oracle: ``scene``, ``seed``, ``miss_rate``, ``false_alarm_rate``, ``jitter``,
    ``confidence_noise``, ``latency_s``, ... (the fields of ``OracleErrorModel``, or
    ``error_model=``). replay: ``run_dir``.
    """
    return vlm_backend(backend).proposer(dict(options))


def make_assessor(backend: str = DEFAULT_BACKEND, **options: Any) -> Assessor:
    """An assessor for ``backend``; options as for :func:`make_proposer` (offline takes the
    thresholds of :class:`culvert_vision.perception.offline.OfflineAssessor`)."""
    return vlm_backend(backend).assessor(dict(options))


__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "VLM_BACKENDS",
    "BackendError",
    "VlmBackend",
    "make_assessor",
    "make_proposer",
    "refuse_flags",
    "vlm_backend",
]
