"""Configuration in, a wired mission out: the composition root of ``inspect``, ``demo``, the
``ros2`` commands and the benchmarks.

:func:`build_mission` runs the stages in order: the rig (:func:`load_rig_for`), the simulated
scene and its truth (:func:`load_scene_for`), the robot profile and its devices
(:func:`build_devices`), the proposer and the assessor (:func:`build_vlm`), the mission
config (:func:`mission_config`), and the runner. :func:`start` then creates the run folder and
runs the pre-flight checks (:mod:`culvert_vision.app.preflight`) before anything moves.

The launch options (:mod:`culvert_vision.app.options`, grouped as robot, VLM, mission and
output) are written into ``mission.json``, so ``--resume`` rebuilds exactly the same robot,
proposer and assessor.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from culvert_vision.app.devices import BuildContext, build_robot, guard_base
from culvert_vision.app.options import (
    LaunchOptions,
    MissionOptions,
    OutputOptions,
    RobotOptions,
    VlmOptions,
)
from culvert_vision.app.profile import RobotProfile, load_robot_profile
from culvert_vision.app.vlm import make_assessor, make_proposer, refuse_flags, vlm_backend
from culvert_vision.config.inputs import check_number, check_output_dir
from culvert_vision.core.ports import Assessor, Proposer
from culvert_vision.errors import ConfigError, PreflightError
from culvert_vision.geometry.rig import Rig, motion_check
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.hardware import Robot
from culvert_vision.mission.runner import (
    MissionRunner,
    RunnerOptions,
    last_x,
    open_for_resume,
)
from culvert_vision.planning.config import PlannerConfig
from culvert_vision.runfolder import encode, read_mission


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

    return scaled_rig(load_rig(opts.robot.rig), opts.robot.camera_scale)


def load_scene_for(opts: LaunchOptions) -> tuple[Any, dict[str, Any] | None]:
    """The simulated scene and its truth, or (None, None) without ``--sim``."""
    if opts.robot.scene is None:
        return None, None
    from culvert_vision.sim import scene as sim_scene

    scene = sim_scene.load_scene(opts.robot.scene)
    return scene, sim_scene.scene_truth(scene)


def vlm_options(opts: LaunchOptions, scene: Any, role: str = "proposer") -> dict[str, Any]:
    """The options of ``role``'s backend (``proposer`` or ``assessor``) from launch options."""
    return vlm_backend(opts.vlm.backend).from_launch(opts, scene, role)


def build_vlm(opts: LaunchOptions, scene: Any) -> tuple[Proposer, Assessor]:
    """The proposer and the assessor of ``opts.vlm.backend``, each with its own role's prompt."""
    proposer = make_proposer(opts.vlm.backend, **vlm_options(opts, scene, "proposer"))
    assessor = make_assessor(opts.vlm.backend, **vlm_options(opts, scene, "assessor"))
    return proposer, assessor


def waypoint_spacing_m(opts: LaunchOptions) -> float:
    """Metres between waypoints: ``--waypoint-spacing`` if given, else what the proposer needs
    (the offline one sees the small dark defects only within ~2.5 m, the paper's VLM at 5 m).
    A mission whose VLM link drops midway keeps its spacing: the waypoints are planned once."""
    if opts.mission.waypoint_spacing_m is not None:
        return float(opts.mission.waypoint_spacing_m)
    return vlm_backend(opts.vlm.backend).waypoint_spacing_m


def with_resolved_defaults(opts: LaunchOptions) -> LaunchOptions:
    """``opts`` with the defaults that depend on other options filled in (the waypoint
    spacing), so that what mission.json records is what was flown, and a resume or a replay
    flies the same waypoints."""
    return opts.replace(waypoint_spacing_m=waypoint_spacing_m(opts))


def resolve_site(opts: LaunchOptions, scene: Any, rig: Rig) -> LaunchOptions:
    """``opts`` with the exit portal (the culvert config's unless given) and whether frames
    are taken on the move (the rig's motion check at full camera resolution) filled in, so
    that mission.json records what was flown."""
    exit_ = opts.mission.exit
    if exit_ is None:
        exit_ = getattr(getattr(getattr(scene, "config", None), "culvert", None), "exit", None)
    if exit_ not in (None, "far", "entrance"):
        raise ConfigError(f"exit must be 'far' or 'entrance', got {exit_!r}")
    on_move = opts.mission.frames_on_the_move
    if on_move is None:
        # The blur in pixels scales with the camera's resolution: judge the full-size camera.
        check = motion_check(
            rig, 0.5 * opts.mission.nominal_diameter_m, max_blur_px=1.0 * opts.robot.camera_scale
        )
        on_move = check.ok
    return opts.replace(exit=exit_ or "far", frames_on_the_move=on_move)


def mission_config(opts: LaunchOptions, length_m: float, rig: Rig) -> MissionConfig:
    """The controller's config; the peek threshold follows the rig's own axial speed."""
    spacing = waypoint_spacing_m(opts)
    return MissionConfig(
        peek_min_latency_s=2.0 * spacing / rig.base_speed_m_s,
        expected_latency_s=vlm_backend(opts.vlm.backend).expected_latency_s(opts),
        length_m=length_m,
        waypoint_spacing_m=spacing,
        pipeline=opts.mission.pipeline,
        lookahead_m=opts.mission.lookahead_m,
        next_frame=opts.mission.next_frame,
        sweep_waypoints=opts.mission.sweep_waypoints,
        nominal_radius_m=0.5 * opts.mission.nominal_diameter_m,
        vlm_max_in_flight=opts.vlm.max_in_flight,
        vlm_reserved_for_proposals=opts.vlm.reserved_for_proposals,
        exit=opts.mission.exit,
        frames_on_the_move=bool(opts.mission.frames_on_the_move),
        need_ordered=opts.mission.need_ordered,
        # the shipped planner's (runner.default_plan_fn): how far past a frame its stops lie
        stop_reach_m=PlannerConfig().travel.max_advance_m,
        seed=opts.mission.seed,
    )


def build_context(
    opts: LaunchOptions,
    profile: RobotProfile,
    rig: Rig,
    scene: Any,
    *,
    run_dir: Path | None = None,
    length_m: float | None = None,
    robot_at_m: float | None = None,
) -> BuildContext:
    """What the device factories of one robot share (faults injected for a test included).
    ``robot_at_m``: where the robot stands (odometry x) as the mission goes on, on a resume
    where the journal last saw it: a simulated robot is built standing there, as a real one
    stays where it stopped while the software restarts (walked back from its start instead, it
    would stop with another stop error and take the next close-up from another pose)."""
    sim_options: dict[str, Any] = {}
    if opts.robot.sim_faults:
        sim_options["fault_on_call"] = dict(opts.robot.sim_faults)
    if robot_at_m is not None:
        sim_options["start_x_m"] = float(robot_at_m)
    return BuildContext(
        rig=rig,
        seed=opts.mission.seed,
        scene=scene,
        profile=profile,
        sim_options=sim_options,
        run_dir=run_dir,
        length_m=length_m,
    )


def build_devices(
    opts: LaunchOptions,
    profile: RobotProfile,
    rig: Rig,
    scene: Any,
    *,
    run_dir: Path | None = None,
    length_m: float | None = None,
    robot_at_m: float | None = None,
) -> tuple[Robot, BuildContext]:
    """The robot of ``profile``: each device role from the device-backend registry
    (``robot_at_m``: :func:`build_context`)."""
    ctx = build_context(
        opts, profile, rig, scene, run_dir=run_dir, length_m=length_m, robot_at_m=robot_at_m
    )
    robot = build_robot(profile, ctx)
    robot.on_disconnect.append(ctx.close)  # shared resources (a ROS node, ...) go with it
    return robot, ctx


def check_launch(opts: LaunchOptions, scene: Any) -> None:
    """What the launch options' own checks (made when they were) cannot know: the length
    against the simulated culvert, before a device is built or the robot moves (a length
    beyond it would otherwise walk until the base refuses the target, as a hardware fault)."""
    top = None if scene is None else float(scene.length_m)
    why = "" if scene is None else f" (scene {scene.name} is {top:g} m long)"
    length = opts.mission.length_m
    check_number(length, "--length", positive=True, maximum=top, unit="m", why_max=why)


#: inspect's flags of the VLM options, for :func:`check_vlm_flags`.
_INSPECT_FLAGS = {
    "model": "--model",
    "base_url": "--base-url",
    "prompt": "--prompt / --assessment-prompt",
    "box_format": "--box-format",
}


def check_vlm_flags(opts: LaunchOptions) -> None:
    """A VLM flag the backend does not take is refused, as ``propose`` refuses it (it would be
    ignored, and recorded in mission.json as if it had been used)."""
    given = {
        "model": opts.vlm.model,
        "base_url": opts.vlm.base_url,
        "prompt": opts.vlm.proposal_prompt or opts.vlm.assessment_prompt,
        "box_format": opts.vlm.box_format,
    }
    refuse_flags(opts.vlm.backend, [k for k, v in given.items() if v is not None], _INSPECT_FLAGS)


def mission_length_m(opts: LaunchOptions, scene: Any) -> float:
    if opts.mission.length_m is not None:
        return float(opts.mission.length_m)
    if scene is None:
        raise ConfigError("a robot mission needs the length to inspect: --length METRES")
    return float(scene.length_m)


#: How a caller reaches the robot instead of building the profile's devices (a robot over
#: ROS 2, whose node the caller owns): ``(ctx) -> Robot``, not connected.
RobotMaker = Callable[[BuildContext], Robot]


def scaled_plan_fn(camera_scale: float) -> Any:
    """The shipped planner for cameras scaled by ``camera_scale`` (None at 1: the runner's
    default). ``--camera-scale`` makes the simulated cameras coarser so that tests and
    benchmarks run fast; it does not make the rig another one, so the tiling rule's resolution
    (``tiling.fine_mm_per_px``) is judged at the rig's own resolution and a scaled run plans
    the tiles of the full-resolution mission. (Judged on the scaled cameras, a quarter-scale
    run read every view 4x coarser and tiled 131 close-ups where the mission takes 62.)"""
    cfg = PlannerConfig()
    fine = cfg.tiling.fine_mm_per_px
    if camera_scale == 1.0 or fine is None:
        return None
    from culvert_vision.planning import plan_viewpoints

    tiling = cfg.tiling.model_copy(update={"fine_mm_per_px": fine / camera_scale})
    return functools.partial(plan_viewpoints, config=cfg.model_copy(update={"tiling": tiling}))


def build_mission(
    opts: LaunchOptions,
    run_dir: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    plan_fn: Any = None,
    make_robot: RobotMaker | None = None,
    sim_time: bool | None = None,
    rig: Rig | None = None,
    profile: RobotProfile | None = None,
    robot_at_m: float | None = None,
) -> Mission:
    """Every part of the mission of ``opts``, wired, writing into ``run_dir`` (nothing is
    connected or written yet). The robot is the profile's devices, from the device registry,
    unless ``make_robot(ctx)`` makes it (``ros2 sim-mission``: the robot over the graph; the
    context holds the rig, the scene, the profile, the run folder and the length). ``rig``
    replaces the rig of ``opts`` and ``profile`` its robot profile (a resumed mission flies
    the rig and the robot it recorded); ``robot_at_m`` is where a resumed mission finds the
    robot (:func:`build_context`)."""
    opts = with_resolved_defaults(opts)
    rig = load_rig_for(opts) if rig is None else rig
    scene, truth = load_scene_for(opts)
    check_launch(opts, scene)
    opts = resolve_site(opts, scene, rig)
    profile = load_robot_profile(opts.robot.profile) if profile is None else profile
    length_m = mission_length_m(opts, scene)
    if make_robot is None:
        robot, ctx = build_devices(
            opts, profile, rig, scene, run_dir=run_dir, length_m=length_m, robot_at_m=robot_at_m
        )
        guard_base(robot, profile, length_m)
    else:
        ctx = build_context(
            opts, profile, rig, scene, run_dir=run_dir, length_m=length_m, robot_at_m=robot_at_m
        )
        robot = make_robot(ctx)
    proposer, assessor = build_vlm(opts, scene)
    config = mission_config(opts, length_m, rig)
    if opts.mission.revisit is not None:
        config = dataclasses.replace(config, revisit=revisit_plan(opts, rig, scene))
    runner = MissionRunner(
        run_dir=run_dir,
        robot=robot,
        rig=rig,
        config=config,
        proposer=proposer,
        assessor=assessor,
        fallback_proposer=make_proposer("offline"),
        fallback_assessor=make_assessor("offline"),
        plan_fn=plan_fn if plan_fn is not None else scaled_plan_fn(opts.robot.camera_scale),
        options=RunnerOptions(
            sim_time=profile.clock == "sim" if sim_time is None else sim_time,
            merge_stops=opts.mission.merge_stops,
            return_battery_percent=profile.safety.return_battery_percent,
            vlm_rate_limit_per_min=opts.vlm.rate_limit_per_min,
        ),
        mission_id=run_dir.name,
        scene=None if scene is None else scene.name,
        on_progress=on_progress,
    )
    return Mission(opts, profile, runner, truth, ctx)


def revisit_plan(opts: LaunchOptions, rig: Rig, scene: Any) -> Any:
    """The revisit plan of ``opts.mission.revisit`` (an earlier run folder of the culvert)."""
    from culvert_vision.app.revisit import load_revisit_plan

    m = opts.mission
    assert m.revisit is not None
    return load_revisit_plan(
        m.revisit,
        rig,
        None if scene is None else scene.name,
        tracks=m.revisit_tracks,
        label=m.revisit_label,
        new_stop_lag=m.revisit_new_stop_lag,
        paced=m.revisit_paced,
    )


def run_name(sim: str | None) -> str:
    """The culvert part of a run folder's name: a shipped scene's name, a scene file's stem
    (what the user typed: ``path/to/my-culvert.yaml`` is ``my-culvert``), ``robot`` for a robot
    mission; never a path, only letters, digits, ``.``, ``_`` and ``-`` (others become ``-``)."""
    if not sim:
        return "robot"
    p = Path(sim)
    is_file = p.suffix.lower() in (".yaml", ".yml") or len(p.parts) > 1
    name = p.stem if is_file else sim
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")
    return slug or "scene"


def new_run_dir(out: Path, opts: LaunchOptions) -> Path:
    """A new, empty run folder under ``out``, ``<UTC stamp>-<run_name>-s<seed>``, created
    here (``mkdir`` without ``exist_ok``) so that no folder is ever reused, not even by a
    mission started in the same second by another process: a taken name gets ``-2``, ``-3``."""
    check_output_dir(out, "--out")
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = f"{stamp}-{run_name(opts.robot.scene)}-s{opts.mission.seed}"
    Path(out).mkdir(parents=True, exist_ok=True)
    d, n = Path(out) / base, 2
    while True:
        try:
            d.mkdir()
            return d
        except FileExistsError:
            d, n = Path(out) / f"{base}-{n}", n + 1


@contextmanager
def reserved_run_dir(out: Path, opts: LaunchOptions, run_dir: Path | None = None) -> Iterator[Path]:
    """``run_dir``, or a new one from :func:`new_run_dir`. When the block fails before the
    mission started, a folder made here is removed again: still empty (a config error), or
    after a failed pre-flight (the robot never moved; a folder per failed try would only be
    clutter); so is ``--out`` when this made it and it is left empty."""
    given = run_dir is not None
    made_out = [] if given else [p for p in (Path(out), *Path(out).parents) if not p.exists()]
    d = run_dir if run_dir is not None else new_run_dir(out, opts)
    try:
        yield d
    except BaseException as exc:
        if not given and (isinstance(exc, PreflightError) or not any(d.iterdir())):
            shutil.rmtree(d, ignore_errors=True)
            for p in made_out:  # innermost first
                if p.is_dir() and not any(p.iterdir()):
                    p.rmdir()
        raise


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
    """A new mission: run folder created, robot connected, pre-flight passed, start journaled.
    A start that fails before the robot moves leaves no folder behind
    (:func:`reserved_run_dir`)."""
    check_vlm_flags(opts)
    with reserved_run_dir(out, opts, run_dir) as d:
        return setup_and_check(build_mission(opts, d, on_progress=on_progress))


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
        return load_robot_profile(opts.robot.profile)
    where = f"{run_dir}/mission.json: robot_profile"
    fields = {k: v for k, v in recorded.items() if k != "source"}
    return validate(fields, RobotProfile, where).model_copy(update={"source": where})


def launch_of(run_dir: Path) -> LaunchOptions:
    """What a run folder was launched with (the groups, or an older folder's flat options)."""
    data = read_mission(run_dir)
    if "launch" not in data:
        raise ConfigError(
            f"{run_dir}/mission.json has no launch options; it was not started by inspect"
        )
    return LaunchOptions.from_record(data["launch"], f"{run_dir}/mission.json")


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
    opts = opts.replace(sim_faults={})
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
        robot_at_m=last_x(contents),
    )
    return resume_and_check(mission, contents)


def replay(
    source: Path, out: Path, *, on_progress: Callable[[MissionRunner], None] | None = None
) -> MissionRunner:
    """A new mission with the launch options of ``source`` and its recorded VLM answers."""
    opts = launch_of(Path(source))
    opts = opts.replace(vlm="replay", replay_dir=str(Path(source)), sim_faults={})
    rig, profile = flown_rig(Path(source), opts), flown_profile(Path(source), opts)
    with reserved_run_dir(out, opts) as d:
        mission = build_mission(opts, d, on_progress=on_progress, rig=rig, profile=profile)
        return setup_and_check(mission, replay_of=str(source))


__all__ = [
    "LaunchOptions",
    "Mission",
    "MissionOptions",
    "OutputOptions",
    "RobotOptions",
    "VlmOptions",
    "build_context",
    "build_devices",
    "build_mission",
    "build_vlm",
    "check_launch",
    "check_vlm_flags",
    "launch_of",
    "mission_config",
    "new_run_dir",
    "replay",
    "reserved_run_dir",
    "resolve_site",
    "resume",
    "resume_and_check",
    "revisit_plan",
    "run_name",
    "scaled_rig",
    "setup_and_check",
    "start",
    "vlm_options",
    "waypoint_spacing_m",
    "with_resolved_defaults",
]
