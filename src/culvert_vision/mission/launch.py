"""Build a mission from launch options (the CLI's ``inspect`` flags), resume one from its run
folder, or replay one from its recorded answers. The rim that wires the simulator, the VLM
factory and the planner to :class:`~culvert_vision.mission.runner.MissionRunner`.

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

from culvert_vision.geometry.rig import Rig
from culvert_vision.mission.controller import MissionConfig
from culvert_vision.mission.records import decode, encode
from culvert_vision.mission.runner import (
    MissionRunner,
    RunnerOptions,
    load_mission_json,
    open_for_resume,
)


@dataclass(frozen=True)
class LaunchOptions:
    """Everything ``culvert-vision inspect`` takes. Degrees and metres at this edge."""

    sim: str | None = "smoke"
    vlm: str = "offline"
    model: str | None = None
    base_url: str | None = None
    prompt: str | None = None
    box_format: str | None = None
    oracle_miss_rate: float = 0.0
    oracle_false_alarm_rate: float = 0.0
    oracle_jitter: float = 0.0
    oracle_latency_s: float | None = None
    replay_dir: str | None = None
    waypoint_spacing_m: float = 5.0
    length_m: float | None = None
    seed: int = 0
    rig: str | None = None
    pipeline: bool = True
    lookahead_m: float = 0.0
    next_frame: str = "auto"
    sweep_waypoints: int = 2
    merge_stops: bool = True
    camera_scale: float = 1.0
    sim_faults: dict[str, int] = dataclasses.field(default_factory=dict)
    vlm_max_in_flight: int = 4
    nominal_diameter_m: float = 1.2


def scaled_rig(rig: Rig, scale: float) -> Rig:
    """The rig with both cameras' resolution scaled (intrinsics follow): for fast tests."""
    if scale == 1.0:
        return rig
    if not 0.01 <= scale <= 1.0:
        raise ValueError(f"camera scale must be in [0.01, 1], got {scale}")

    def sc(cam: Any) -> Any:
        return cam.scaled(max(8, round(cam.width * scale)), max(8, round(cam.height * scale)))

    return dataclasses.replace(rig, camera1=sc(rig.camera1), camera2=sc(rig.camera2))


def vlm_options(opts: LaunchOptions, scene: Any) -> dict[str, Any]:
    b = opts.vlm
    if b in ("openai", "openai-compatible"):
        o: dict[str, Any] = {}
        for k in ("model", "prompt", "box_format", "base_url"):
            v = getattr(opts, k)
            if v is not None:
                o[k] = v
        return o
    if b == "sim-oracle":
        if scene is None:
            raise ValueError("--vlm sim-oracle needs a simulated scene: add --sim SCENE")
        o = {
            "scene": scene,
            "seed": opts.seed,
            "miss_rate": opts.oracle_miss_rate,
            "false_alarm_rate": opts.oracle_false_alarm_rate,
            "jitter": opts.oracle_jitter,
        }
        if opts.oracle_latency_s is not None:
            o["latency_s"] = opts.oracle_latency_s
        return o
    if b == "replay":
        if not opts.replay_dir:
            raise ValueError("--vlm replay needs the run folder to replay: use --replay RUN_DIR")
        return {"run_dir": opts.replay_dir}
    return {}


def _expected_latency_s(opts: LaunchOptions) -> float:
    """What a first answer is expected to take, for the "auto" next-frame policy."""
    if opts.vlm == "sim-oracle":
        return 45.0 if opts.oracle_latency_s is None else opts.oracle_latency_s
    if opts.vlm in ("offline", "replay"):
        return 0.0 if opts.vlm == "offline" else 45.0
    return 45.0


def mission_config(opts: LaunchOptions, length_m: float, rig: Rig | None = None) -> MissionConfig:
    speed = 0.3 if rig is None else rig.base_speed_m_s
    return MissionConfig(
        peek_min_latency_s=2.0 * opts.waypoint_spacing_m / speed,
        expected_latency_s=_expected_latency_s(opts),
        length_m=length_m,
        waypoint_spacing_m=opts.waypoint_spacing_m,
        pipeline=opts.pipeline,
        lookahead_m=opts.lookahead_m,
        next_frame=opts.next_frame,
        sweep_waypoints=opts.sweep_waypoints,
        nominal_radius_m=0.5 * opts.nominal_diameter_m,
        vlm_max_in_flight=opts.vlm_max_in_flight,
        seed=opts.seed,
    )


def build_runner(
    opts: LaunchOptions,
    run_dir: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    plan_fn: Any = None,
) -> tuple[MissionRunner, dict[str, Any] | None]:
    """A runner for ``opts`` writing into ``run_dir``, and the scene truth (sim runs)."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.vlm.backends import make_assessor, make_proposer

    rig = scaled_rig(load_rig(opts.rig), opts.camera_scale)
    scene = truth = None
    if opts.sim is None:
        raise ValueError(
            "no robot adapter is configured: run on the simulator with --sim SCENE "
            "(e.g. --sim smoke or --sim culvert-110); a robot runs through the ROS 2 adapter"
        )
    from culvert_vision.sim import robot as sim_robot
    from culvert_vision.sim import scene as sim_scene

    scene = sim_scene.load_scene(opts.sim)
    truth = sim_scene.scene_truth(scene)
    sim_opts: dict[str, Any] = {}
    if opts.sim_faults:
        sim_opts["fault_on_call"] = dict(opts.sim_faults)
    robot = sim_robot.make_sim_robot(scene, rig, seed=opts.seed, **sim_opts)
    length = opts.length_m if opts.length_m is not None else float(scene.length_m)
    vopts = vlm_options(opts, scene)
    proposer = make_proposer(opts.vlm, **vopts)
    assessor = make_assessor(opts.vlm, **vopts)
    runner = MissionRunner(
        run_dir=run_dir,
        robot=robot,
        rig=rig,
        config=mission_config(opts, length, rig),
        proposer=proposer,
        assessor=assessor,
        fallback_proposer=make_proposer("offline"),
        fallback_assessor=make_assessor("offline"),
        plan_fn=plan_fn,
        options=RunnerOptions(sim_time=True, merge_stops=opts.merge_stops),
        mission_id=run_dir.name,
        scene=scene.name,
        on_progress=on_progress,
    )
    return runner, truth


def new_run_dir(out: Path, opts: LaunchOptions) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = f"{stamp}-{opts.sim or 'robot'}-s{opts.seed}"
    d = Path(out) / base
    n = 2
    while d.exists():
        d = Path(out) / f"{base}-{n}"
        n += 1
    return d


def start(
    opts: LaunchOptions,
    out: Path,
    *,
    on_progress: Callable[[MissionRunner], None] | None = None,
    run_dir: Path | None = None,
) -> MissionRunner:
    """Create the run folder and set the runner up (connected, start journaled)."""
    run_dir = run_dir or new_run_dir(out, opts)
    runner, truth = build_runner(opts, run_dir, on_progress=on_progress)
    runner.setup({"launch": encode(opts)}, truth=truth)
    return runner


def launch_of(run_dir: Path) -> LaunchOptions:
    data = load_mission_json(run_dir)
    if "launch" not in data:
        raise ValueError(
            f"{run_dir}/mission.json has no launch options; it was not started by inspect"
        )
    launch: LaunchOptions = decode(LaunchOptions, data["launch"])
    return launch


def resume(
    run_dir: Path, *, on_progress: Callable[[MissionRunner], None] | None = None
) -> MissionRunner:
    """Set up a runner that continues the mission in ``run_dir`` from its journal."""
    run_dir = Path(run_dir)
    opts = launch_of(run_dir)
    # Faults injected for a test belong to the first attempt, not to the resumed one.
    opts = dataclasses.replace(opts, sim_faults={})
    contents = open_for_resume(run_dir)
    runner, _ = build_runner(opts, run_dir, on_progress=on_progress)
    runner.setup_resume(contents)
    return runner


def replay(
    source: Path, out: Path, *, on_progress: Callable[[MissionRunner], None] | None = None
) -> MissionRunner:
    """A new mission with the launch options of ``source`` and its recorded VLM answers."""
    opts = launch_of(Path(source))
    opts = dataclasses.replace(opts, vlm="replay", replay_dir=str(Path(source)), sim_faults={})
    run_dir = new_run_dir(out, opts)
    runner, truth = build_runner(opts, run_dir, on_progress=on_progress)
    runner.setup({"launch": encode(opts), "replay_of": str(source)}, truth=truth)
    return runner
