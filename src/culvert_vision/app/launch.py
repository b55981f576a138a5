"""Configuration in, a wired mission out: the composition root of ``inspect``, ``demo``, the
``ros2`` commands and the benchmarks.

:func:`build_mission` runs the stages in order: the rig (:func:`load_rig_for`), the simulated
scene and its truth (:func:`load_scene_for`), the robot profile and its devices
(:func:`build_devices`), the proposer and the assessor (:func:`build_vlm`), the mission
config (:func:`mission_config`), and the runner. :func:`start` then creates the run folder and
runs the pre-flight checks (:mod:`culvert_vision.app.preflight`) before anything moves.

The launch options are written into ``mission.json``, so ``--resume`` rebuilds exactly the
same robot, proposer and assessor.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from culvert_vision.app.devices import BuildContext, build_robot, guard_base
from culvert_vision.app.profile import RobotProfile, load_robot_profile
from culvert_vision.app.vlm import make_assessor, make_proposer, vlm_backend
from culvert_vision.core.ports import Assessor, Proposer
from culvert_vision.errors import ConfigError
from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.hardware import Robot
from culvert_vision.mission.runner import MissionRunner, RunnerOptions, open_for_resume
from culvert_vision.runfolder import decode, encode, read_mission


@dataclass(frozen=True)
class LaunchOptions:
    """Everything ``culvert-vision inspect`` takes. Degrees and metres at this edge."""

    sim: str | None = "smoke"
    vlm: str = "offline"
    model: str | None = None
    base_url: str | None = None
    proposal_prompt: str | None = None
    assessment_prompt: str | None = None
    box_format: str | None = None
    oracle_miss_rate: float = 0.0
    oracle_false_alarm_rate: float = 0.0
    oracle_jitter: float = 0.0
    oracle_latency_s: float | None = None
    replay_dir: str | None = None
    #: None: the proposer's own (``VlmBackend.waypoint_spacing_m``: 2.5 m offline, 5 m with a
    #: VLM); resolved when the mission is built, so mission.json records the spacing flown
    waypoint_spacing_m: float | None = None
    length_m: float | None = None
    seed: int = 0
    rig: str | None = None
    robot: str | None = None  # robot profile: a name in configs/robots/ or a YAML path
    pipeline: bool = True
    lookahead_m: float = 0.0
    next_frame: str = "auto"
    sweep_waypoints: int = 2
    merge_stops: bool = True
    camera_scale: float = 1.0
    sim_faults: dict[str, int] = dataclasses.field(default_factory=dict)
    vlm_max_in_flight: int = 4
    nominal_diameter_m: float = 1.2


@dataclass
class Mission:
    """A wired mission: its options, robot profile, runner (robot, proposer, assessor,
    planner, run folder), the scene's truth (simulator runs) and the build context."""

    options: LaunchOptions
    profile: RobotProfile
    runner: MissionRunner
    truth: dict[str, Any] | None
    context: BuildContext

    def meta(self, **extra: Any) -> dict[str, Any]:
        """What ``mission.json`` records of the launch: options and the robot profile."""
        return {
            "launch": encode(self.options),
            "robot_profile": {"source": self.profile.source, **self.profile.model_dump()},
            **extra,
        }


# -- stages -------------------------------------------------------------------------------------
def scaled_rig(rig: Rig, scale: float) -> Rig:
    """The rig with both cameras' resolution scaled (intrinsics follow): for fast tests."""
    if scale == 1.0:
        return rig
    if not 0.01 <= scale <= 1.0:
        raise ConfigError(f"camera scale must be in [0.01, 1], got {scale}")

    def sc(cam: Any) -> Any:
        return cam.scaled(max(8, round(cam.width * scale)), max(8, round(cam.height * scale)))

    return dataclasses.replace(rig, camera1=sc(rig.camera1), camera2=sc(rig.camera2))


def load_rig_for(opts: LaunchOptions) -> Rig:
    from culvert_vision.config.rig import load_rig

    return scaled_rig(load_rig(opts.rig), opts.camera_scale)


def load_scene_for(opts: LaunchOptions) -> tuple[Any, dict[str, Any] | None]:
    """The simulated scene and its truth, or (None, None) without ``--sim``."""
    if opts.sim is None:
        return None, None
    from culvert_vision.sim import scene as sim_scene

    scene = sim_scene.load_scene(opts.sim)
    return scene, sim_scene.scene_truth(scene)


def vlm_options(opts: LaunchOptions, scene: Any, role: str = "proposer") -> dict[str, Any]:
    """The options of ``role``'s backend (``proposer`` or ``assessor``) from launch options."""
    return vlm_backend(opts.vlm).from_launch(opts, scene, role)


def build_vlm(opts: LaunchOptions, scene: Any) -> tuple[Proposer, Assessor]:
    """The proposer and the assessor of ``opts.vlm``, each with its own role's prompt."""
    proposer = make_proposer(opts.vlm, **vlm_options(opts, scene, "proposer"))
    assessor = make_assessor(opts.vlm, **vlm_options(opts, scene, "assessor"))
    return proposer, assessor


def waypoint_spacing_m(opts: LaunchOptions) -> float:
    """Metres between waypoints: ``--waypoint-spacing`` if given, else what the proposer needs
    (the offline one sees the small dark defects only within ~2.5 m, the paper's VLM at 5 m).
    A mission whose VLM link drops midway keeps its spacing: the waypoints are planned once."""
    if opts.waypoint_spacing_m is not None:
        return float(opts.waypoint_spacing_m)
    return vlm_backend(opts.vlm).waypoint_spacing_m


def with_resolved_defaults(opts: LaunchOptions) -> LaunchOptions:
    """``opts`` with the defaults that depend on other options filled in (the waypoint
    spacing), so that what mission.json records is what was flown, and a resume or a replay
    flies the same waypoints."""
    return dataclasses.replace(opts, waypoint_spacing_m=waypoint_spacing_m(opts))


def mission_config(opts: LaunchOptions, length_m: float, rig: Rig) -> MissionConfig:
    """The controller's config; the peek threshold follows the rig's own axial speed."""
    spacing = waypoint_spacing_m(opts)
    return MissionConfig(
        peek_min_latency_s=2.0 * spacing / rig.base_speed_m_s,
        expected_latency_s=vlm_backend(opts.vlm).expected_latency_s(opts),
        length_m=length_m,
        waypoint_spacing_m=spacing,
        pipeline=opts.pipeline,
        lookahead_m=opts.lookahead_m,
        next_frame=opts.next_frame,
        sweep_waypoints=opts.sweep_waypoints,
        nominal_radius_m=0.5 * opts.nominal_diameter_m,
        vlm_max_in_flight=opts.vlm_max_in_flight,
        seed=opts.seed,
    )


def build_devices(
    opts: LaunchOptions,
    profile: RobotProfile,
    rig: Rig,
    scene: Any,
    *,
    run_dir: Path | None = None,
    length_m: float | None = None,
) -> tuple[Robot, BuildContext]:
    """The robot of ``profile``: each device role from the device-backend registry."""
    sim_options: dict[str, Any] = {}
    if opts.sim_faults:
        sim_options["fault_on_call"] = dict(opts.sim_faults)
    ctx = BuildContext(
        rig=rig,
        seed=opts.seed,
        scene=scene,
        sim_options=sim_options,
        run_dir=run_dir,
        length_m=length_m,
    )
    robot = build_robot(profile, ctx)
    robot.on_disconnect.append(ctx.close)  # shared resources (a ROS node, ...) go with it
    return robot, ctx


def mission_length_m(opts: LaunchOptions, scene: Any) -> float:
    if opts.length_m is not None:
        return float(opts.length_m)
    if scene is None:
        raise ConfigError("a robot mission needs the length to inspect: --length METRES")
    return float(scene.length_m)


def build_mission(
    opts: LaunchOptions,
    run_dir: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    plan_fn: Any = None,
    with_devices: bool = True,
    sim_time: bool | None = None,
    rig: Rig | None = None,
    profile: RobotProfile | None = None,
) -> Mission:
    """Every part of the mission of ``opts``, wired, writing into ``run_dir`` (nothing is
    connected or written yet). ``with_devices`` False leaves ``runner.robot`` for the caller
    to set (a robot reached over ROS 2, whose node the caller owns). ``rig`` replaces the
    rig of ``opts`` and ``profile`` its robot profile (a resumed mission flies the rig and the
    robot it recorded)."""
    opts = with_resolved_defaults(opts)
    rig = load_rig_for(opts) if rig is None else rig
    scene, truth = load_scene_for(opts)
    profile = load_robot_profile(opts.robot) if profile is None else profile
    length_m = mission_length_m(opts, scene)
    if with_devices:
        robot, ctx = build_devices(opts, profile, rig, scene, run_dir=run_dir, length_m=length_m)
        guard_base(robot, profile, length_m)
    else:
        robot, ctx = None, BuildContext(rig=rig, seed=opts.seed, profile=profile)
    proposer, assessor = build_vlm(opts, scene)
    runner = MissionRunner(
        run_dir=run_dir,
        robot=robot,  # type: ignore[arg-type]  # None only until the caller sets it
        rig=rig,
        config=mission_config(opts, length_m, rig),
        proposer=proposer,
        assessor=assessor,
        fallback_proposer=make_proposer("offline"),
        fallback_assessor=make_assessor("offline"),
        plan_fn=plan_fn,
        options=RunnerOptions(
            sim_time=profile.clock == "sim" if sim_time is None else sim_time,
            merge_stops=opts.merge_stops,
            return_battery_percent=profile.safety.return_battery_percent,
        ),
        mission_id=run_dir.name,
        scene=None if scene is None else scene.name,
        on_progress=on_progress,
    )
    return Mission(opts, profile, runner, truth, ctx)


def new_run_dir(out: Path, opts: LaunchOptions) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    # A scene given as a YAML path is named by its file's stem (a path would nest folders).
    sim = Path(opts.sim).stem if opts.sim and opts.sim.endswith((".yaml", ".yml")) else opts.sim
    base = f"{stamp}-{sim or 'robot'}-s{opts.seed}"
    d = Path(out) / base
    n = 2
    while d.exists():
        d = Path(out) / f"{base}-{n}"
        n += 1
    return d


def setup_and_check(mission: Mission, **meta: Any) -> MissionRunner:
    """Create the run folder, connect, journal the start, then the pre-flight checks; a
    failed check shuts the robot down (it never moved) and raises ``PreflightError``."""
    from culvert_vision.app.preflight import run_preflight

    runner = mission.runner
    runner.setup(mission.meta(**meta), truth=mission.truth)
    try:
        run_preflight(mission)
    except BaseException:
        runner.shutdown()
        raise
    return runner


def resume_and_check(mission: Mission, contents: Any) -> MissionRunner:
    """Continue ``mission`` from its journal's ``contents``: the pre-flight runs once the
    robot is connected, before it walks back to where the journal last saw it; a failure
    shuts it down and raises ``PreflightError``."""
    from culvert_vision.app.preflight import run_preflight

    def check() -> None:
        run_preflight(mission)

    runner = mission.runner
    try:
        runner.setup_resume(contents, before_motion=check)
    except BaseException:
        runner.shutdown()
        raise
    return runner


# -- entry points -------------------------------------------------------------------------------
def start(
    opts: LaunchOptions,
    out: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    run_dir: Path | None = None,
) -> MissionRunner:
    """A new mission: run folder created, robot connected, pre-flight passed, start journaled."""
    run_dir = run_dir or new_run_dir(out, opts)
    return setup_and_check(build_mission(opts, run_dir, on_progress=on_progress))


def _legacy_launch(data: dict[str, Any]) -> dict[str, Any]:
    """Launch options of run folders written before the prompts were per role: their one
    ``prompt`` went to both roles."""
    if "prompt" in data:
        data = dict(data)
        prompt = data.pop("prompt")
        data.setdefault("proposal_prompt", prompt)
        data.setdefault("assessment_prompt", prompt)
    return data


def flown_rig(run_dir: Path, opts: LaunchOptions) -> Rig:
    """The rig a run folder recorded (so an edited rig file cannot change a resumed or replayed
    mission); folders that recorded it only in part fall back to ``opts``' rig file."""
    from culvert_vision.runfolder import rig_of_run

    rig, note = rig_of_run(run_dir)
    return rig if note is None else load_rig_for(opts)


def flown_profile(run_dir: Path, opts: LaunchOptions) -> RobotProfile:
    """The robot profile a run folder recorded (an edited profile file cannot change a resumed
    mission); folders from before profiles take ``opts``' profile."""
    from culvert_vision.config.loader import validate

    recorded = read_mission(run_dir).get("robot_profile")
    if not isinstance(recorded, dict):
        return load_robot_profile(opts.robot)
    where = f"{run_dir}/mission.json: robot_profile"
    fields = {k: v for k, v in recorded.items() if k != "source"}
    return validate(fields, RobotProfile, where).model_copy(update={"source": where})


def launch_of(run_dir: Path) -> LaunchOptions:
    data = read_mission(run_dir)
    if "launch" not in data:
        raise ConfigError(
            f"{run_dir}/mission.json has no launch options; it was not started by inspect"
        )
    launch: LaunchOptions = decode(LaunchOptions, _legacy_launch(data["launch"]))
    return launch


def resume(
    run_dir: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    robot: str | None = None,
) -> MissionRunner:
    """Set up a runner that continues the mission in ``run_dir`` from its journal.

    It flies the robot profile the run recorded, unless ``robot`` names a corrected one (a
    renamed topic, a freed joint, a new lease host): that change is journaled with the resume.
    """
    run_dir = Path(run_dir)
    opts = launch_of(run_dir)
    # Faults injected for a test belong to the first attempt, not to the resumed one.
    opts = dataclasses.replace(opts, sim_faults={})
    contents = open_for_resume(run_dir)
    if robot is None:
        profile = flown_profile(run_dir, opts)
    else:
        profile = load_robot_profile(robot)
        contents.warnings.append(f"resumed with the robot profile {profile.source}")
    mission = build_mission(
        opts,
        run_dir,
        on_progress=on_progress,
        rig=flown_rig(run_dir, opts),
        profile=profile,
    )
    return resume_and_check(mission, contents)


def replay(
    source: Path, out: Path, *, on_progress: Callable[[MissionRunner], None] | None = None
) -> MissionRunner:
    """A new mission with the launch options of ``source`` and its recorded VLM answers."""
    opts = launch_of(Path(source))
    opts = dataclasses.replace(opts, vlm="replay", replay_dir=str(Path(source)), sim_faults={})
    rig, profile = flown_rig(Path(source), opts), flown_profile(Path(source), opts)
    mission = build_mission(
        opts, new_run_dir(out, opts), on_progress=on_progress, rig=rig, profile=profile
    )
    return setup_and_check(mission, replay_of=str(source))


__all__ = [
    "LaunchOptions",
    "Mission",
    "build_mission",
    "build_vlm",
    "launch_of",
    "mission_config",
    "new_run_dir",
    "replay",
    "resume",
    "resume_and_check",
    "scaled_rig",
    "setup_and_check",
    "start",
    "vlm_options",
    "waypoint_spacing_m",
    "with_resolved_defaults",
]
