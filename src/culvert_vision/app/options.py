"""The launch options: what ``inspect``, ``demo``, the ``ros2`` commands and the benchmarks
give the composition root, typed and nested (:class:`RobotOptions`, :class:`VlmOptions`,
:class:`MissionOptions`, :class:`OutputOptions`) and validated once, when they are made: a bad
value is an ``InputError`` naming its command-line flag.

The flags are flat (``--sim``, ``--vlm``, ``--length``...), and so were the options of run
folders written before the nesting: :meth:`LaunchOptions.of` takes those flat names
(:data:`FLAT`: flat name -> (group, field)), :meth:`LaunchOptions.replace` changes them, and
:meth:`LaunchOptions.from_record` reads either form back from ``mission.json``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from culvert_vision.config.inputs import check_choice, check_number
from culvert_vision.errors import ConfigError


@dataclass(frozen=True)
class RobotOptions:
    """Which robot: the simulated scene (or none: a real robot), the robot profile, the rig."""

    scene: str | None = "smoke"  # --sim: a shipped scene's name or a scene YAML; None: a robot
    profile: str | None = None  # --robot: a name in configs/robots/ or a YAML path
    rig: str | None = None  # --rig: rig YAML; None: the shipped Spot rig
    camera_scale: float = 1.0  # both cameras' resolution scaled (fast tests)
    #: faults injected into the simulated robot (device call -> the call that fails)
    sim_faults: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_number(self.camera_scale, "--camera-scale", minimum=0.01, maximum=1.0)


@dataclass(frozen=True)
class VlmOptions:
    """The VLM backend of proposals and assessments, and how it is called."""

    backend: str = "offline"  # --vlm: a name in app.vlm.VLM_BACKENDS
    model: str | None = None
    base_url: str | None = None
    proposal_prompt: str | None = None
    assessment_prompt: str | None = None
    box_format: str | None = None
    oracle_miss_rate: float = 0.0
    oracle_false_alarm_rate: float = 0.0
    oracle_jitter: float = 0.0
    oracle_latency_s: float | None = None
    oracle_rate_limit_rate: float = 0.0  # sim-oracle: share of calls refused with a 429
    replay_dir: str | None = None
    max_in_flight: int = 4
    reserved_for_proposals: int = 1  # slots assessments leave free while frames remain
    #: the backend's rate limit (calls started per minute); None: none
    rate_limit_per_min: float | None = None

    def __post_init__(self) -> None:
        for flag, v in (
            ("--oracle-miss-rate", self.oracle_miss_rate),
            ("--oracle-jitter", self.oracle_jitter),
        ):
            check_number(v, flag, minimum=0.0, maximum=1.0)
        # the expected number of false alarms a frame (a Poisson mean), not a probability
        check_number(self.oracle_false_alarm_rate, "--oracle-false-alarm-rate", minimum=0.0)
        check_number(self.oracle_latency_s, "--oracle-latency", minimum=0.0, unit="s")


@dataclass(frozen=True)
class MissionOptions:
    """What the mission does: its length, waypoints, viewpoint policy, exit, revisit."""

    #: None: the proposer's own (``VlmBackend.waypoint_spacing_m``: 2.5 m offline, 5 m with a
    #: VLM); resolved when the mission is built, so mission.json records the spacing flown
    waypoint_spacing_m: float | None = None
    length_m: float | None = None  # None: the scene's length (a robot mission needs one)
    seed: int = 0
    pipeline: bool = True
    lookahead_m: float = 0.0
    next_frame: str = "auto"
    sweep_waypoints: int = 2
    merge_stops: bool = True
    nominal_diameter_m: float = 1.2
    #: where the robot leaves: "far" or "entrance" (survey out, inspect back); None: the
    #: culvert config's (a simulated scene's ``culvert.exit``), else "far"
    exit: str | None = None
    #: camera-1 frames without stopping; None: when the rig's motion check passes
    frames_on_the_move: bool | None = None
    #: VLM slots and plans in the order the robot's route needs them (MissionConfig.need_ordered);
    #: False: in waypoint order, as before issue 26's need-ordered schedule
    need_ordered: bool = True
    #: an earlier run folder of the same culvert to revisit (its known defects first)
    revisit: str | None = None
    #: --revisit-archive: the open tracks of the archived inspection in ``revisit``
    #: (finding id -> track key) and where it came from
    revisit_tracks: dict[str, str] | None = None
    revisit_label: str = ""
    revisit_new_stop_lag: int = 1  # see mission.revisit.RevisitPlan.new_stop_lag
    #: New stops join where their plan is forecast to be in (mission.revisit.paced_agenda);
    #: False: after the lag's known stops, as revisits were flown before.
    revisit_paced: bool = True

    def __post_init__(self) -> None:
        from culvert_vision.mission.controller import NEXT_FRAME_POLICIES

        check_number(self.length_m, "--length", positive=True, unit="m")
        check_number(self.waypoint_spacing_m, "--waypoint-spacing", positive=True, unit="m")
        check_number(self.lookahead_m, "--lookahead", minimum=0.0, unit="m")
        check_choice(self.next_frame, "--next-frame", NEXT_FRAME_POLICIES)
        check_number(self.sweep_waypoints, "--sweep-waypoints", minimum=1)


@dataclass(frozen=True)
class OutputOptions:
    """What a mission writes besides its run folder."""

    #: ``ros2`` commands: the topics the mission used into ``RUN_DIR/recording.mcap``
    record: bool = False


GROUPS: dict[str, type] = {
    "robot": RobotOptions,
    "vlm": VlmOptions,
    "mission": MissionOptions,
    "output": OutputOptions,
}

#: Flat names (the flags', and the records' before the nesting) whose field is named otherwise.
_ALIASES: dict[tuple[str, str], str] = {
    ("robot", "scene"): "sim",
    ("robot", "profile"): "robot",
    ("vlm", "backend"): "vlm",
    ("vlm", "max_in_flight"): "vlm_max_in_flight",
    ("vlm", "reserved_for_proposals"): "vlm_reserved_for_proposals",
    ("vlm", "rate_limit_per_min"): "vlm_rate_limit_per_min",
}

#: flat name -> (group, field)
FLAT: dict[str, tuple[str, str]] = {
    _ALIASES.get((g, f.name), f.name): (g, f.name)
    for g, tp in GROUPS.items()
    for f in dataclasses.fields(tp)
}


def _grouped(flat: dict[str, Any]) -> dict[str, dict[str, Any]]:
    unknown = sorted(set(flat) - set(FLAT))
    if unknown:
        from culvert_vision.config.loader import did_you_mean

        raise ConfigError(
            f"unknown launch option(s) {unknown}{did_you_mean(unknown[0], sorted(FLAT))}"
        )
    out: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
    for name, value in flat.items():
        g, f = FLAT[name]
        out[g][f] = value
    return out


@dataclass(frozen=True)
class LaunchOptions:
    """Everything ``culvert-vision inspect`` takes, by concern. Degrees and metres at this
    edge. Make them with :meth:`of` from the flags' flat names, or from the groups."""

    robot: RobotOptions = field(default_factory=RobotOptions)
    vlm: VlmOptions = field(default_factory=VlmOptions)
    mission: MissionOptions = field(default_factory=MissionOptions)
    output: OutputOptions = field(default_factory=OutputOptions)

    @classmethod
    def of(cls, **flat: Any) -> LaunchOptions:
        """The options of the flat names (``sim``, ``vlm``, ``length_m``, ... as in
        :data:`FLAT`); an unknown name is a ``ConfigError``."""
        return cls().replace(**flat)

    def replace(self, **flat: Any) -> LaunchOptions:
        """These options with the flat-named fields changed (validated again)."""
        groups = _grouped(flat)
        return LaunchOptions(
            **{
                g: dataclasses.replace(getattr(self, g), **kw) if kw else getattr(self, g)
                for g, kw in groups.items()
            }
        )

    def flat(self) -> dict[str, Any]:
        """Every field under its flat name."""
        return {name: getattr(getattr(self, g), f) for name, (g, f) in FLAT.items()}

    @classmethod
    def from_record(cls, data: dict[str, Any], where: str = "mission.json") -> LaunchOptions:
        """What ``mission.json`` recorded under ``launch``: the groups, or the flat options of
        run folders written before them (whose one ``prompt`` went to both roles). A value
        of the wrong type is a ``ConfigError`` naming its key."""
        if isinstance(data.get("vlm"), dict):
            unknown = sorted(set(data) - set(GROUPS))
            if unknown:
                raise ConfigError(f"{where}: launch: unknown group(s) {unknown}")
            groups = {g: dict(data.get(g) or {}) for g in GROUPS}
            names = {(g, f): f"{g}.{f}" for g, kw in groups.items() for f in kw}
        else:
            data = dict(data)
            if "prompt" in data:
                prompt = data.pop("prompt")
                data.setdefault("proposal_prompt", prompt)
                data.setdefault("assessment_prompt", prompt)
            groups = _grouped(data)
            names = {FLAT[k]: k for k in data}
        return cls(**{g: _decode_group(GROUPS[g], g, kw, names, where) for g, kw in groups.items()})


def _decode_group(
    tp: type, group: str, kw: dict[str, Any], names: dict[tuple[str, str], str], where: str
) -> Any:
    import typing

    from culvert_vision.runfolder import decode

    hints = typing.get_type_hints(tp)
    out: dict[str, Any] = {}
    for k, v in kw.items():
        if k not in hints:
            raise ConfigError(f"{where}: launch.{group}: unknown option {k!r}")
        try:
            out[k] = decode(hints[k], v)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: launch.{names[(group, k)]}: {exc}") from None
    return tp(**out)


__all__ = [
    "FLAT",
    "GROUPS",
    "LaunchOptions",
    "MissionOptions",
    "OutputOptions",
    "RobotOptions",
    "VlmOptions",
]
