"""CLI commands of the ros2 area: ``culvert-vision ros2 sim-mission`` and ``build-interfaces``."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from culvert_vision.cli.common import (
    AssessmentPromptOption,
    BaseUrlOption,
    ModelOption,
    OutOption,
    ProposalPromptOption,
    RigOption,
    RobotOption,
    VlmOption,
    console,
    path_str,
    user_errors,
    vlm_launch,
)
from culvert_vision.errors import EXIT_INTERRUPTED
from culvert_vision.mission.hardware import HardwareFault

# A robot that stops answering ends the command with a message (the journal is intact).
_LINK_ERRORS: tuple[type[BaseException], ...] = (TimeoutError, HardwareFault)


RecordOption = typer.Option(
    False, "--record", help="Record the topics the mission used to RUN_DIR/recording.mcap."
)


def _need_rclpy() -> None:
    from culvert_vision.errors import MissingExtraError

    try:
        import rclpy  # noqa: F401
    except Exception as exc:  # a broken install raises more than ImportError (a missing .so)
        missing = isinstance(exc, ModuleNotFoundError) and exc.name == "rclpy"
        why = None if missing else f"rclpy does not import: {exc}"
        raise MissingExtraError("ros2", "ROS 2", "rclpy", reason=why) from None


def _install_transport(profile: str | Path | None, rig: str | None) -> None:
    """Before this process's first DDS participant: point Fast DDS at a profiles file for the
    robot profile's ``transport`` (shared memory sized for the rig's frames, or UDP with
    large socket buffers), unless the user named their own; a profile without ROS 2 driver
    devices changes nothing."""
    import tempfile

    from culvert_vision.config.rig import load_rig
    from culvert_vision.ros2.drivers.profile import driver_profile
    from culvert_vision.ros2.drivers.transport import (
        frames_of_rig,
        install_profiles_file,
        largest_frame_of,
    )

    if profile is None:
        return
    from culvert_vision.app.profile import load_robot_profile

    drivers = driver_profile(load_robot_profile(profile))
    if drivers is None:
        return
    r = load_rig(rig)  # the drivers publish at the cameras' own resolution, never scaled
    frames = frames_of_rig((r.camera1.width, r.camera1.height), (r.camera2.width, r.camera2.height))
    # one folder per user, one file per transport (a folder per process piled up in /tmp)
    where = Path(tempfile.gettempdir()) / f"culvert-vision-fastdds-{os.getuid()}"
    install_profiles_file(drivers.transport, largest_frame_of(frames), where)


def _serve_event() -> threading.Event:
    """Set by Ctrl-C or SIGTERM: a serving node then shuts down safely."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_a: stop.set())
    return stop


def _domain_id(domain_id: int | None) -> int:
    """The ROS domain of ``--domain-id``, else ``$ROS_DOMAIN_ID``, else 0."""
    return domain_id if domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))


def build_interfaces_cmd(
    force: bool = typer.Option(False, "--force", help="Rebuild even if current."),
) -> None:
    """Build culvert-vision's ROS 2 action interfaces into this environment (once; about
    20 s; done on first use otherwise)."""
    from culvert_vision.ros2 import build_interfaces

    with user_errors(build_interfaces.InterfaceBuildError):
        _need_rclpy()
        prefix = build_interfaces.ensure(force=force, log=lambda s: console().print(f"[dim]{s}[/]"))
    console().print(f"culvert_vision_interfaces installed in {prefix}")


def sim_mission_cmd(
    scene: str = typer.Option(
        "smoke", "--scene", help="Simulated scene (smoke, culvert-110, or a YAML)."
    ),
    vlm: str = VlmOption,
    model: str | None = ModelOption,
    base_url: str | None = BaseUrlOption,
    proposal_prompt: str | None = ProposalPromptOption,
    assessment_prompt: str | None = AssessmentPromptOption,
    seed: int = typer.Option(0, "--seed"),
    out: Path = OutOption,
    spacing: float | None = typer.Option(
        None,
        "--waypoint-spacing",
        help="Metres between waypoints (default: 2.5 with the offline proposer, else 5).",
    ),
    camera_scale: float = typer.Option(
        1.0, "--camera-scale", help="Scale both cameras' resolution."
    ),
    rig: Path | None = RigOption,
    robot: Path | None = RobotOption,
    domain_id: int | None = typer.Option(
        None,
        "--domain-id",
        help="ROS_DOMAIN_ID of the private graph (default: $ROS_DOMAIN_ID or 0).",
    ),
    resume: Path | None = typer.Option(
        None, "--resume", help="Continue the interrupted mission in RUN_DIR."
    ),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html at the end."),
    external_bridge: bool = typer.Option(
        False, "--external-bridge", help="The robot is another process's 'ros2 bridge'."
    ),
    planner: Path | None = typer.Option(None, "--planner", help="Planner YAML (default: shipped)."),
    serve: bool = typer.Option(
        False, "--serve", help="No executive: serve goals from 'culvert-vision ros2 goal'."
    ),
    record: bool = RecordOption,
    revisit: Path | None = typer.Option(
        None, "--revisit", help="Revisit RUN_DIR's known defects (see inspect --revisit)."
    ),
) -> None:
    """Run a simulated mission over a real ROS 2 graph: the simulator bridge and the
    inspection node in one process, one InspectWaypoint action goal per waypoint."""
    from culvert_vision.ros2 import build_interfaces

    with user_errors(build_interfaces.InterfaceBuildError, FileExistsError, *_LINK_ERRORS):
        _need_rclpy()
        from culvert_vision.app import launch
        from culvert_vision.ros2.sim_mission import run_sim_mission

        opts = launch.LaunchOptions(
            robot=launch.RobotOptions(
                scene=scene, profile=path_str(robot), rig=path_str(rig), camera_scale=camera_scale
            ),
            vlm=launch.VlmOptions(
                **vlm_launch(vlm, model, base_url, proposal_prompt, assessment_prompt)
            ),
            mission=launch.MissionOptions(
                seed=seed, waypoint_spacing_m=spacing, revisit=path_str(revisit)
            ),
            output=launch.OutputOptions(record=record),
        )
        c = console()
        dom = _domain_id(domain_id)
        c.print(f"ROS 2 graph on domain {dom} (Fast DDS, localhost discovery)")

        def fb(k: int, step: str, progress: float, detail: str) -> None:
            c.print(f"[dim]inspect_waypoint {k}: {step} {100 * progress:.0f}%  {detail}[/]")

        res = run_sim_mission(
            opts,
            out,
            domain_id=dom,
            resume=resume,
            on_feedback=fb,
            external_bridge=external_bridge,
            planner=None if planner is None else str(planner),
            serve=_serve_event() if serve else None,
            record=record,
        )
    _print_outcomes(res, messages=True)
    _print_summary(res, report=report)
    _exit_unless_completed(res, "culvert-vision ros2 sim-mission --resume")


def _print_outcomes(res: Any, *, messages: bool) -> None:
    c = console()
    for o in res.outcomes:
        tail = f"  {o.message}" if messages else ""
        c.print(f"waypoint {o.waypoint}: {o.status}  ROIs {o.rois}, close-ups {o.visited}{tail}")


def _print_summary(res: Any, *, report: bool) -> None:
    """The findings' summary, the robot's faults, the report."""
    c = console()
    from culvert_vision.runfolder import RunLayout

    fpath = RunLayout(res.run_dir).findings_json
    if fpath.is_file():
        doc = json.loads(fpath.read_text())
        s = doc["summary"]
        c.print(
            f"[bold]{s['status']}[/]: {len(doc['findings'])} findings, "
            f"simulated field time {s['sim_time_s'] / 60:.1f} min, "
            f"wall {s['wall_time_s']:.1f} s"
        )
    if res.bridge_faults:
        c.print(f"[yellow]robot faults:[/] {escape('; '.join(res.bridge_faults))}")
    from culvert_vision.report.changes import is_revisit, write_run_changes

    if fpath.is_file() and is_revisit(res.run_dir):
        c.print(f"changes: [bold]{escape(str(write_run_changes(res.run_dir)))}[/]")
    if report and fpath.is_file():
        from culvert_vision.report import write_report

        c.print(f"report: [bold]{write_report(res.run_dir)}[/]")


def _exit_unless_completed(res: Any, resume_with: str) -> None:
    c = console()
    c.print(f"run folder: [bold]{res.run_dir}[/]")
    if res.status != "completed":
        c.print(f"continue it with: {resume_with} {res.run_dir}")
        raise typer.Exit(EXIT_INTERRUPTED)


def bridge_cmd(
    scene: str = typer.Option("smoke", "--scene", help="Simulated scene."),
    seed: int = typer.Option(0, "--seed"),
    camera_scale: float = typer.Option(
        1.0, "--camera-scale", help="Scale both cameras' resolution."
    ),
    rig: Path | None = RigOption,
    robot: Path | None = RobotOption,
    domain_id: int | None = typer.Option(
        None, "--domain-id", help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or 0)."
    ),
    profile: str | None = typer.Option(
        None,
        "--profile",
        help="Serve the vendors' driver interfaces this robot profile names "
        "(spot-ros2-zed-flir, or a YAML) instead of culvert-vision's own.",
    ),
    rate: float = typer.Option(
        1.0, "--rate", help="With --profile: simulated seconds per wall second (/clock)."
    ),
    fault: list[str] = typer.Option(
        [], "--fault", help="With --profile: inject a fault, NAME=VALUE (repeatable)."
    ),
    depth_16uc1: bool = typer.Option(
        False, "--depth-16uc1", help="With --profile: the ZED's openni_depth_mode (mm)."
    ),
    full_resolution: bool = typer.Option(
        False,
        "--full-resolution",
        help="With --profile: publish the cameras at the rig's resolution whatever "
        "--camera-scale renders (2448x2048, 1280x720).",
    ),
    camera2_encoding: str = typer.Option(
        "bayer_rggb8", "--camera2-encoding", help="With --profile: bayer_rggb8, bgr8, rgb8, mono8."
    ),
    control_msgs: str | None = typer.Option(
        None,
        "--control-msgs",
        help="With --profile: the simulated controller's distribution (humble, jazzy, kilted; "
        "default: the profile's devices.pan_tilt.control_msgs).",
    ),
) -> None:
    """Serve a simulated robot on the ROS 2 graph until interrupted: cameras, depth,
    odometry, /clock out; MoveAxial, gimbal trajectories, lights in. With --profile, as the
    vendors' drivers instead (ZED, Spinnaker, joint_trajectory_controller, spot_ros2)."""
    from culvert_vision.ros2 import build_interfaces

    with user_errors(build_interfaces.InterfaceBuildError):
        _need_rclpy()
        from culvert_vision.app import launch
        from culvert_vision.config.inputs import check_number
        from culvert_vision.ros2.sim_mission import serve_sim_bridge

        opts = launch.LaunchOptions(
            robot=launch.RobotOptions(
                scene=scene, profile=path_str(robot), rig=path_str(rig), camera_scale=camera_scale
            ),
            mission=launch.MissionOptions(seed=seed),
        )
        check_number(rate, "--rate", positive=True, unit="x real time")
        stop = _serve_event()
        dom = _domain_id(domain_id)
        if profile is not None:
            sim_opts = {
                "rate": rate,
                "seed": seed,
                "faults": fault,
                "openni_depth_mode": depth_16uc1,
                "full_resolution": full_resolution,
                "camera2_encoding": camera2_encoding,
            }
            _serve_drivers(opts, profile, sim_opts, dom, stop, control_msgs)
            return
        console().print(
            f"simulator bridge for {scene} (seed {seed}) on ROS domain {dom}; Ctrl-C stops it"
        )
        serve_sim_bridge(opts, domain_id=dom, stop=stop)


def _serve_drivers(
    opts: Any,
    profile: str,
    sim: dict[str, Any],
    domain_id: int,
    stop: threading.Event,
    control_msgs: str | None = None,
) -> None:
    """``ros2 bridge --profile``: the simulated robot as the vendors' drivers."""
    from culvert_vision.ros2 import build_interfaces
    from culvert_vision.ros2.driver_sim import DriverSimOptions, parse_faults, serve_driver_sim
    from culvert_vision.ros2.drivers.profile import load_driver_profile

    prof = load_driver_profile(profile)
    if sim.get("full_resolution"):
        # frames of a driver's size need the profile's transport; the scaled-down frames of a
        # rehearsal keep Fast DDS's defaults (as a team's own drivers would, unconfigured)
        _install_transport(profile, opts.robot.rig)
    from culvert_vision.ros2.sim_mission import control_msgs_of

    gen = control_msgs or control_msgs_of(prof)
    if gen is not None:  # a simulated joint_trajectory_controller speaks one generation
        build_interfaces.use_control_msgs(gen)
    sim_opts = DriverSimOptions(**{**sim, "faults": parse_faults(sim["faults"])})
    sim_opts.check()
    rate = sim_opts.rate
    console().print(
        f"driver simulator for {opts.robot.scene} as {prof.name} on ROS domain {domain_id} "
        f"({rate:g}x real time); Ctrl-C stops it"
    )
    serve_driver_sim(prof, opts, sim_opts, domain_id=domain_id, stop=stop)


def inspect_robot_cmd(
    length: float | None = typer.Option(
        None, "--length", help="Metres of culvert to inspect (not on --resume)."
    ),
    vlm: str = VlmOption,
    model: str | None = ModelOption,
    base_url: str | None = BaseUrlOption,
    proposal_prompt: str | None = ProposalPromptOption,
    assessment_prompt: str | None = AssessmentPromptOption,
    seed: int = typer.Option(0, "--seed"),
    spacing: float | None = typer.Option(
        None,
        "--waypoint-spacing",
        help="Metres between waypoints (default: 2.5 with the offline proposer, else 5).",
    ),
    rig: Path | None = RigOption,
    out: Path = OutOption,
    wall_time: bool = typer.Option(
        False, "--wall-time", help="A real robot: wall clock instead of /clock."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID."),
    resume: Path | None = typer.Option(None, "--resume", help="Continue the mission in RUN_DIR."),
    planner: Path | None = typer.Option(None, "--planner", help="Planner YAML (default: shipped)."),
    serve: bool = typer.Option(
        False, "--serve", help="No executive: serve goals from 'culvert-vision ros2 goal'."
    ),
    robot: str | None = typer.Option(
        None,
        "--robot",
        "--profile",
        help="Robot profile: the vendors' ROS 2 drivers it names (spot-ros2-zed-flir, or a "
        "YAML); none: a driver speaking culvert-vision's own topics. On --resume, the run "
        "folder's own.",
    ),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html at the end."),
    record: bool = RecordOption,
) -> None:
    """Inspect with a robot that is already on the ROS 2 graph: the vendors' drivers a robot
    profile names (--robot/--profile), or a driver speaking culvert-vision's own topics and
    actions, or 'culvert-vision ros2 bridge'."""
    from culvert_vision.ros2 import build_interfaces

    with user_errors(build_interfaces.InterfaceBuildError, FileExistsError, *_LINK_ERRORS):
        _need_rclpy()
        from culvert_vision.app import launch
        from culvert_vision.ros2.sim_mission import run_sim_mission

        opts = launch.LaunchOptions(
            robot=launch.RobotOptions(scene=None, profile=robot, rig=path_str(rig)),
            vlm=launch.VlmOptions(
                **vlm_launch(vlm, model, base_url, proposal_prompt, assessment_prompt)
            ),
            mission=launch.MissionOptions(seed=seed, waypoint_spacing_m=spacing, length_m=length),
            output=launch.OutputOptions(record=record),
        )
        dom = _domain_id(domain_id)
        c = console()
        flown = None if resume is None else Path(resume) / "robot-profile.yaml"
        _install_transport(robot or (flown if flown and flown.is_file() else None), opts.robot.rig)
        res = run_sim_mission(
            opts,
            out,
            domain_id=dom,
            resume=resume,
            external_bridge=True,
            sim_time=not wall_time,
            planner=None if planner is None else str(planner),
            serve=_serve_event() if serve else None,
            on_feedback=lambda k, step, p, d: c.print(
                f"[dim]inspect_waypoint {k}: {step} {100 * p:.0f}%  {d}[/]"
            ),
            resume_robot=robot if resume is not None else None,
            record=record,
        )
    _print_outcomes(res, messages=True)
    _print_summary(res, report=report)
    _exit_unless_completed(res, "culvert-vision ros2 inspect --resume")


def goal_cmd(
    waypoint: int = typer.Option(
        -1, "--waypoint", "-w", help="Waypoint to inspect through (default -1: to the end)."
    ),
    domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID."),
    cancel_after: float | None = typer.Option(
        None, "--cancel-after", help="Cancel the goal after this many seconds."
    ),
) -> None:
    """Send one InspectWaypoint goal to a serving inspection node, print its feedback and
    result (the graph has no 'ros2 action' tool when ROS comes from PyPI)."""
    from culvert_vision.config.inputs import check_number
    from culvert_vision.ros2 import build_interfaces

    with user_errors(build_interfaces.InterfaceBuildError, *_LINK_ERRORS):
        check_number(waypoint, "--waypoint", minimum=-1)
        check_number(cancel_after, "--cancel-after", minimum=0.0, unit="s")
        _need_rclpy()
        from culvert_vision.ros2.sim_mission import send_goal

        dom = _domain_id(domain_id)
        c = console()
        o = send_goal(
            waypoint,
            domain_id=dom,
            cancel_after_s=cancel_after,
            on_feedback=lambda k, step, p, d: c.print(f"[dim]{step} {100 * p:.0f}%  {d}[/]"),
        )
    c.print(f"waypoint {o.waypoint}: {o.status}  ROIs {o.rois}, close-ups {o.visited}  {o.message}")
    print(json.dumps(o.findings, indent=2))
    if o.status != "succeeded":
        raise typer.Exit(EXIT_INTERRUPTED)  # the goal was cancelled or aborted: resumable


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    ros2 = typer.Typer(
        name="ros2",
        help="The stack as ROS 2 nodes and actions (the ros2 extra).",
        no_args_is_help=True,
    )
    app.add_typer(ros2, name="ros2")
    ros2.command("build-interfaces")(build_interfaces_cmd)
    ros2.command("sim-mission")(sim_mission_cmd)
    ros2.command("bridge")(bridge_cmd)
    ros2.command("inspect")(inspect_robot_cmd)
    ros2.command("goal")(goal_cmd)
