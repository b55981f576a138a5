"""CLI commands of the ros2 area: ``culvert-vision ros2 sim-mission`` and ``build-interfaces``."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import typer

from culvert_vision.cli.common import console, user_errors
from culvert_vision.mission.hardware import HardwareFault

# A robot that stops answering ends the command with a message (the journal is intact).
_LINK_ERRORS: tuple[type[BaseException], ...] = (TimeoutError, HardwareFault)

_EXTRA = "the ROS 2 extra is not installed: pip install -e '.[ros2]' (or make venv)"


def _need_rclpy() -> None:
    try:
        import rclpy  # noqa: F401
    except Exception as exc:
        raise ValueError(f"{_EXTRA} ({exc})") from None


def _serve_event() -> threading.Event:
    """Set by Ctrl-C or SIGTERM: a serving node then shuts down safely."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_a: stop.set())
    return stop


def _domain_id(domain_id: int | None) -> int:
    """The ROS domain of ``--domain-id``, else ``$ROS_DOMAIN_ID``, else 0."""
    return domain_id if domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    ros2 = typer.Typer(
        name="ros2",
        help="The stack as ROS 2 nodes and actions (the ros2 extra).",
        no_args_is_help=True,
    )
    app.add_typer(ros2, name="ros2")

    @ros2.command("build-interfaces")
    def build_interfaces_cmd(
        force: bool = typer.Option(False, "--force", help="Rebuild even if current."),
    ) -> None:
        """Build culvert-vision's ROS 2 action interfaces into this environment (once; about
        20 s; done on first use otherwise)."""
        from culvert_vision.ros2 import build_interfaces

        with user_errors(build_interfaces.InterfaceBuildError):
            _need_rclpy()
            prefix = build_interfaces.ensure(
                force=force, log=lambda s: console().print(f"[dim]{s}[/]")
            )
        console().print(f"culvert_vision_interfaces installed in {prefix}")

    @ros2.command("sim-mission")
    def sim_mission(
        scene: str = typer.Option(
            "smoke", "--scene", help="Simulated scene (smoke, culvert-110, or a YAML)."
        ),
        vlm: str = typer.Option(
            "offline", "--vlm", help="Proposer/assessor backend (offline, sim-oracle, ...)."
        ),
        seed: int = typer.Option(0, "--seed"),
        out: Path = typer.Option(Path("runs"), "--out", help="Folder for run folders."),
        spacing: float = typer.Option(5.0, "--waypoint-spacing", help="Metres between waypoints."),
        camera_scale: float = typer.Option(
            1.0, "--camera-scale", help="Scale both cameras' resolution."
        ),
        rig: Path | None = typer.Option(
            None, "--rig", help="Rig YAML (default: the shipped Spot rig)."
        ),
        domain_id: int | None = typer.Option(
            None,
            "--domain-id",
            help="ROS_DOMAIN_ID of the private graph (default: $ROS_DOMAIN_ID or 0).",
        ),
        resume: Path | None = typer.Option(
            None, "--resume", help="Continue the interrupted mission in RUN_DIR."
        ),
        report: bool = typer.Option(
            True, "--report/--no-report", help="Write report.html at the end."
        ),
        external_bridge: bool = typer.Option(
            False, "--external-bridge", help="The robot is another process's 'ros2 bridge'."
        ),
        planner: Path | None = typer.Option(
            None, "--planner", help="Planner YAML (default: shipped)."
        ),
        serve: bool = typer.Option(
            False, "--serve", help="No executive: serve goals from 'culvert-vision ros2 goal'."
        ),
    ) -> None:
        """Run a simulated mission over a real ROS 2 graph: the simulator bridge and the
        inspection node in one process, one InspectWaypoint action goal per waypoint."""
        from culvert_vision.ros2 import build_interfaces

        with user_errors(build_interfaces.InterfaceBuildError, FileExistsError, *_LINK_ERRORS):
            _need_rclpy()
            from culvert_vision.mission.launch import LaunchOptions
            from culvert_vision.ros2.sim_mission import run_sim_mission

            opts = LaunchOptions(
                sim=scene,
                vlm=vlm,
                seed=seed,
                waypoint_spacing_m=spacing,
                camera_scale=camera_scale,
                rig=None if rig is None else str(rig),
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
            )
        for o in res.outcomes:
            c.print(
                f"waypoint {o.waypoint}: {o.status}  ROIs {o.rois}, "
                f"close-ups {o.visited}  {o.message}"
            )
        fpath = res.run_dir / "findings.json"
        if fpath.is_file():
            doc = json.loads(fpath.read_text())
            s = doc["summary"]
            c.print(
                f"[bold]{s['status']}[/]: {len(doc['findings'])} findings, "
                f"simulated field time {s['sim_time_s'] / 60:.1f} min, "
                f"wall {s['wall_time_s']:.1f} s"
            )
        if res.bridge_faults:
            c.print(f"[yellow]robot faults:[/] {'; '.join(res.bridge_faults)}")
        if report and fpath.is_file():
            from culvert_vision.report import write_report

            c.print(f"report: [bold]{write_report(res.run_dir)}[/]")
        c.print(f"run folder: [bold]{res.run_dir}[/]")
        if res.status != "completed":
            c.print(f"continue it with: culvert-vision ros2 sim-mission --resume {res.run_dir}")
            raise typer.Exit(3)

    @ros2.command("bridge")
    def bridge(
        scene: str = typer.Option("smoke", "--scene", help="Simulated scene."),
        seed: int = typer.Option(0, "--seed"),
        camera_scale: float = typer.Option(
            1.0, "--camera-scale", help="Scale both cameras' resolution."
        ),
        rig: Path | None = typer.Option(
            None, "--rig", help="Rig YAML (default: the shipped Spot rig)."
        ),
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
    ) -> None:
        """Serve a simulated robot on the ROS 2 graph until interrupted: cameras, depth,
        odometry, /clock out; MoveAxial, gimbal trajectories, lights in. With --profile, as
        the vendors' drivers instead (ZED, Spinnaker, joint_trajectory_controller, spot_ros2)."""
        from culvert_vision.ros2 import build_interfaces

        with user_errors(build_interfaces.InterfaceBuildError):
            _need_rclpy()
            from culvert_vision.mission.launch import LaunchOptions
            from culvert_vision.ros2.sim_mission import serve_sim_bridge

            opts = LaunchOptions(
                sim=scene,
                seed=seed,
                camera_scale=camera_scale,
                rig=None if rig is None else str(rig),
            )
            stop = _serve_event()
            dom = _domain_id(domain_id)
            if profile is None:
                console().print(
                    f"simulator bridge for {scene} (seed {seed}) on ROS domain {dom}; "
                    "Ctrl-C stops it"
                )
                serve_sim_bridge(opts, domain_id=dom, stop=stop)
                return
            from culvert_vision.ros2.driver_sim import (
                DriverSimOptions,
                parse_faults,
                serve_driver_sim,
            )
            from culvert_vision.ros2.drivers.profile import load_profile

            prof = load_profile(profile)
            sim_opts = DriverSimOptions(
                rate=rate, seed=seed, faults=parse_faults(fault), openni_depth_mode=depth_16uc1
            )
            sim_opts.check()
            console().print(
                f"driver simulator for {scene} as {prof.name} on ROS domain {dom} "
                f"({rate:g}x real time); Ctrl-C stops it"
            )
            serve_driver_sim(prof, opts, sim_opts, domain_id=dom, stop=stop)

    @ros2.command("inspect")
    def inspect_robot(
        length: float | None = typer.Option(
            None, "--length", help="Metres of culvert to inspect (not on --resume)."
        ),
        vlm: str = typer.Option("offline", "--vlm", help="Proposer/assessor backend."),
        model: str | None = typer.Option(None, "--model", help="VLM model name."),
        base_url: str | None = typer.Option(None, "--base-url", help="OpenAI-compatible server."),
        seed: int = typer.Option(0, "--seed"),
        spacing: float = typer.Option(5.0, "--waypoint-spacing", help="Metres between waypoints."),
        rig: Path | None = typer.Option(
            None, "--rig", help="Rig YAML (default: the shipped Spot rig)."
        ),
        out: Path = typer.Option(Path("runs"), "--out", help="Folder for run folders."),
        wall_time: bool = typer.Option(
            False, "--wall-time", help="A real robot: wall clock instead of /clock."
        ),
        domain_id: int | None = typer.Option(None, "--domain-id", help="ROS_DOMAIN_ID."),
        resume: Path | None = typer.Option(
            None, "--resume", help="Continue the mission in RUN_DIR."
        ),
        planner: Path | None = typer.Option(
            None, "--planner", help="Planner YAML (default: shipped)."
        ),
        serve: bool = typer.Option(
            False, "--serve", help="No executive: serve goals from 'culvert-vision ros2 goal'."
        ),
        profile: str | None = typer.Option(
            None,
            "--profile",
            help="Robot profile of the vendors' drivers (spot-ros2-zed-flir, or a YAML); "
            "on --resume the run folder's own by default.",
        ),
        report: bool = typer.Option(
            True, "--report/--no-report", help="Write report.html at the end."
        ),
    ) -> None:
        """Inspect with a robot that is already on the ROS 2 graph: the vendors' drivers a
        robot profile names (--profile), or a driver speaking culvert-vision's own topics and
        actions, or 'culvert-vision ros2 bridge'."""
        from culvert_vision.ros2 import build_interfaces

        with user_errors(build_interfaces.InterfaceBuildError, FileExistsError, *_LINK_ERRORS):
            _need_rclpy()
            from culvert_vision.mission.launch import LaunchOptions
            from culvert_vision.ros2.sim_mission import run_sim_mission

            opts = LaunchOptions(
                sim=None,
                vlm=vlm,
                model=model,
                base_url=base_url,
                seed=seed,
                waypoint_spacing_m=spacing,
                length_m=length,
                rig=None if rig is None else str(rig),
            )
            dom = _domain_id(domain_id)
            c = console()
            prof = None
            if profile is not None:
                from culvert_vision.ros2.drivers.profile import load_profile

                prof = load_profile(profile)
            res = run_sim_mission(
                opts,
                out,
                domain_id=dom,
                resume=resume,
                external_bridge=True,
                profile=prof,
                sim_time=not wall_time,
                planner=None if planner is None else str(planner),
                serve=_serve_event() if serve else None,
                on_feedback=lambda k, step, p, d: c.print(
                    f"[dim]inspect_waypoint {k}: {step} {100 * p:.0f}%  {d}[/]"
                ),
            )
        for o in res.outcomes:
            c.print(
                f"waypoint {o.waypoint}: {o.status}  ROIs {o.rois}, close-ups {o.visited}  "
                f"{o.message}"
            )
        fpath = res.run_dir / "findings.json"
        if report and fpath.is_file():
            from culvert_vision.report import write_report

            c.print(f"report: [bold]{write_report(res.run_dir)}[/]")
        c.print(f"run folder: [bold]{res.run_dir}[/]")
        if res.status != "completed":
            c.print(f"continue it with: culvert-vision ros2 inspect --resume {res.run_dir} ...")
            raise typer.Exit(3)

    @ros2.command("goal")
    def goal(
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
        from culvert_vision.ros2 import build_interfaces

        with user_errors(build_interfaces.InterfaceBuildError, *_LINK_ERRORS):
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
        c.print(
            f"waypoint {o.waypoint}: {o.status}  ROIs {o.rois}, close-ups {o.visited}  {o.message}"
        )
        print(json.dumps(o.findings, indent=2))
        if o.status != "succeeded":
            raise typer.Exit(3)
