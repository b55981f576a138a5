"""``culvert-vision ros2 sim-mission``: the simulator bridge and the inspection node in one
process (one multi-threaded executor, three nodes), and a mission executive that sends one
``InspectWaypoint`` goal per waypoint over the graph.

The mission is built exactly as ``inspect --sim`` builds it (:func:`app.launch.build_mission`:
the same rig, robot profile, proposer, assessor and mission config); its simulated robot then
moves behind the bridge, and the runner gets the ROS robot instead.
So the run folder and the findings are those of ``inspect --sim`` on the same options; only the
robot calls went through DDS.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.action import ActionClient
from rclpy.parameter import Parameter

from culvert_vision.errors import ConfigError
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.bridge import BRIDGE_NODE, SimBridge
from culvert_vision.ros2.devices import RosRobotConfig, make_ros_robot
from culvert_vision.ros2.drivers.transport import PROFILES_ENV
from culvert_vision.ros2.graph import RosGraph, wait_discovered, wait_future
from culvert_vision.ros2.inspection import (
    INSPECTION_NODE,
    InspectionNode,
    InspectionParams,
    planner_plan_fn,
)
from culvert_vision.ros2.names import RosNames
from culvert_vision.ros2.recorder import McapRecorder

EXECUTIVE_NODE = "culvert_mission_executive"


@dataclass
class WaypointOutcome:
    waypoint: int
    status: str  # "succeeded", "aborted", "canceled"
    message: str
    rois: int
    visited: int
    findings: list[dict[str, Any]]


@dataclass
class SimMissionResult:
    run_dir: Path
    outcomes: list[WaypointOutcome]
    feedback: list[tuple[int, str, float, str]]  # (waypoint, step, progress, detail)
    bridge_faults: list[str]

    @property
    def status(self) -> str:
        """ "completed" once the mission wrote complete findings, else "interrupted"."""
        import json

        from culvert_vision.runfolder import RunLayout

        p = RunLayout(self.run_dir).findings_json
        if any(o.status != "succeeded" for o in self.outcomes) or not p.is_file():
            return "interrupted"
        return str(json.loads(p.read_text())["summary"]["status"])


def params_of(opts: Any, planner: str | None = None) -> InspectionParams:
    """The inspection node's parameters for launch options (what the node declares)."""
    from culvert_vision.app.launch import waypoint_spacing_m

    return InspectionParams(
        rig=opts.robot.rig or "",
        proposer=opts.vlm.backend,
        model=opts.vlm.model or "",
        base_url=opts.vlm.base_url or "",
        planner=planner or "",
        scene=opts.robot.scene or "",
        seed=opts.mission.seed,
        waypoint_spacing_m=waypoint_spacing_m(opts),
        length_m=opts.mission.length_m or 0.0,
        camera_scale=opts.robot.camera_scale,
    )


@dataclass
class _Start:
    """What a (resumed) sim-mission flies: its launch options, run folder, robot profile,
    planner, and on a resume the journal's contents, the recorded rig and where the journal
    last saw the robot (the simulated robot behind the bridge is built standing there)."""

    opts: Any
    run_dir: Path
    profile: Any
    planner: str | None
    contents: Any = None
    rig: Any = None
    robot_at_m: float | None = None


def _mission_start(
    opts: Any,
    out: Path,
    *,
    resume: Path | None,
    run_dir: Path | None,
    resume_robot: str | None,
    planner: str | None,
    external_bridge: bool,
) -> _Start:
    """A new mission's options and (new) run folder, or a resumed one's, as it recorded them
    (faults injected for a test belong to the first attempt)."""
    from culvert_vision.app import launch
    from culvert_vision.mission.runner import last_x, open_for_resume
    from culvert_vision.runfolder import read_mission

    if resume is None:
        # checked before the run folder exists (build_mission checks again, too late to
        # leave no folder behind)
        launch.check_launch(opts, launch.load_scene_for(opts)[0])
        profile = _robot_profile(opts, Path(out), resumed=False)
        _check_external(opts, _driver_profile(profile), external_bridge)
        run_dir = run_dir or launch.new_run_dir(Path(out), opts)
        return _Start(opts, Path(run_dir), profile, planner)
    run_dir = Path(resume)
    opts = launch.launch_of(run_dir).replace(sim_faults={})
    if resume_robot is not None:
        _replace_profile(run_dir, resume_robot)
    planner = (read_mission(run_dir).get("ros2") or {}).get("planner") or None
    profile = _robot_profile(opts, run_dir, resumed=True)
    contents = open_for_resume(run_dir)
    rig = launch.flown_rig(run_dir, opts)
    return _Start(opts, run_dir, profile, planner, contents, rig, last_x(contents))


def _check_external(opts: Any, drivers: Any, external_bridge: bool) -> None:
    if not opts.robot.scene and not external_bridge and drivers is None:
        raise ConfigError(
            "without a scene the robot is on the graph already: add --external-bridge "
            "(a robot driver or 'culvert-vision ros2 bridge' serves it)"
        )


@dataclass
class _RobotLink:
    """How the mission reaches its robot over the graph: the vendors' drivers (a profile on
    driver backends), or culvert-vision's own interface served by the simulator bridge here
    (with a scene) or by another process. :meth:`make_robot` is the app's ``make_robot``."""

    graph: RosGraph
    node: Any
    names: RosNames
    drivers: Any
    sim_time: bool
    run_dir: Path
    serve_sim: bool  # the simulated robot behind a bridge in this process
    runner: Any = None  # set once the mission is built (the journal of device warnings)
    bridge: SimBridge | None = None

    def make_robot(self, ctx: Any) -> Any:
        from culvert_vision.app.devices import build_robot, guard_base

        if self.drivers is not None:
            return self._driver_robot(ctx)
        if self.serve_sim:
            # the simulated robot, built as inspect --sim builds it, moves behind the bridge
            sim_robot = build_robot(ctx.profile, ctx)
            sim_robot.on_disconnect.append(ctx.close)
            guard_base(sim_robot, ctx.profile, ctx.length_m)
            node = self.graph.create_node(BRIDGE_NODE)
            self.bridge = SimBridge(node, sim_robot, names=self.names)
        cfg = RosRobotConfig(
            names=self.names,
            sim_time=self.sim_time,
            expect_truth=ctx.scene is not None,
            odom_match_tolerance_m=1e-6 if self.sim_time else 0.05,
            # a simulator reports the commanded angles exactly: equality proves the command
            # was executed (not merely that the gimbal was already close)
            pan_tilt_tolerance_rad=0.0 if self.sim_time else 1e-3,
        )
        return make_ros_robot(self.node, ctx.rig, cfg)

    def _driver_robot(self, ctx: Any) -> Any:
        """The robot of the profile, its driver devices as clients on the node, built through
        the app's device registry (other backends of a mixed profile as registered)."""
        from culvert_vision.app.devices import build_robot, guard_base
        from culvert_vision.ros2.drivers import provide_driver_context

        provide_driver_context(
            ctx,
            self.node,
            sim_time=self.sim_time,
            warn=lambda dev, msg: _journal_warning(self.runner, dev, msg),
            state_dir=self.run_dir,
        )
        robot = build_robot(ctx.profile, ctx)  # clock: ros2 is the graph's (/clock or system)
        robot.on_disconnect.append(ctx.close)
        # the vendor's driver walks wherever it is told: the culvert bounds, the step limit
        # and the slip check go in front of it, as in front of every base that is not simulated
        if ctx.length_m is not None:
            guard_base(robot, ctx.profile, ctx.length_m)
        return robot


def run_sim_mission(
    opts: Any,
    out: Path,
    *,
    domain_id: int | None = None,
    resume: Path | None = None,
    run_dir: Path | None = None,
    cancel: Callable[[int, str, float], bool] | None = None,
    on_feedback: Callable[[int, str, float, str], None] | None = None,
    timeout_s: float = 600.0,
    external_bridge: bool = False,
    sim_time: bool = True,
    planner: str | None = None,
    serve: threading.Event | None = None,
    resume_robot: str | None = None,
    record: bool | None = None,
) -> SimMissionResult:
    """Run (or resume) a simulated mission over a private ROS 2 graph.

    ``opts`` are :class:`culvert_vision.app.launch.LaunchOptions` (ignored on resume: the run
    folder's own are used); the app builds the mission from them
    (:func:`culvert_vision.app.launch.build_mission`), its robot the one over the graph
    (:class:`_RobotLink`). ``cancel(waypoint, step, progress)`` is asked on every feedback;
    True cancels that goal (the mission is then interrupted and resumable). With
    ``external_bridge`` the robot is another process's (``culvert-vision ros2 bridge``, or a
    real robot's driver) and only the inspection node and the executive run here; without a
    scene (``opts.robot.scene`` None) the robot must be external, and ``sim_time`` False takes
    the wall clock (a real robot). With ``serve`` there is no executive: the inspection node
    serves goals from other processes until the mission is finished or ``serve`` is set.

    A robot profile (``opts.robot.profile``) whose devices are the vendors' ROS 2 drivers
    (``spot-ros2``, ``jtc``, ``zed-ros2``, ``spinnaker-ros2``) makes the robot those drivers'
    clients, built through the app's device registry on this node: the robot is on the graph
    already (a real one, or ``ros2 bridge --profile``); the graph's ``/clock``, when something
    publishes one, is the mission's time. The profile is copied into the run folder and a
    resume reads it from there, unless ``resume_robot`` names another (a corrected profile:
    the run folder keeps the earlier one beside it).

    ``record`` (None: ``opts.output.record``) writes the topics the mission used (the drivers'
    streams, or the bridge's, and the inspection node's markers, findings and events) to
    ``RUN_DIR/recording.mcap`` (``recording-2.mcap`` ... on a resume) for Foxglove.
    """
    from culvert_vision.app import launch

    build_interfaces.ensure()
    start = _mission_start(
        opts,
        out,
        resume=resume,
        run_dir=run_dir,
        resume_robot=resume_robot,
        planner=planner,
        external_bridge=external_bridge,
    )
    drivers = _driver_profile(start.profile)
    external_bridge = external_bridge or drivers is not None
    _check_external(start.opts, drivers, external_bridge)
    record = start.opts.output.record if record is None else record
    with RosGraph(domain_id) as graph:
        if drivers is not None:
            sim_time = _graph_sim_time(graph, drivers)
        link = _RobotLink(
            graph,
            _inspection_node(graph, start.opts, start.planner, sim_time),
            RosNames(),
            drivers,
            sim_time,
            start.run_dir,
            serve_sim=bool(start.opts.robot.scene) and not external_bridge,
        )
        mission = launch.build_mission(
            start.opts,
            start.run_dir,
            plan_fn=planner_plan_fn(start.planner or ""),
            make_robot=link.make_robot,
            # a driver's clock runs by itself (wall, or a simulator's free-running /clock)
            sim_time=sim_time and drivers is None,
            rig=start.rig,
            profile=start.profile,
            robot_at_m=start.robot_at_m,
        )
        link.runner = mission.runner
        recorder: McapRecorder | None = None
        if link.bridge is not None:
            link.bridge.start()
        try:
            _begin(mission, start, link)
            inspection = InspectionNode(link.node, mission.runner, names=link.names)
            if record:
                recorder = _start_recorder(graph, start.run_dir, link.names, drivers)
            if serve is not None:
                # No executive here: goals come from elsewhere ('culvert-vision ros2 goal').
                while not mission.runner.finished and not serve.wait(0.2):
                    pass
                return SimMissionResult(start.run_dir, [], [], _faults(link.bridge))
            return _execute(
                graph, inspection, mission.runner, start.run_dir, link.bridge,
                cancel=cancel, on_feedback=on_feedback, timeout_s=timeout_s,
            )  # fmt: skip
        finally:
            mission.runner.shutdown()  # safe state over the graph, disconnect, close the journal
            if recorder is not None:
                recorder.shutdown()
            if link.bridge is not None:
                link.bridge.close()


def _inspection_node(graph: RosGraph, opts: Any, planner: str | None, sim_time: bool) -> Any:
    """The inspection node, its parameters declared from the launch options (what a ROS user
    sees of the mission: rig, proposer, planner, scene, ...)."""
    node = graph.create_node(
        INSPECTION_NODE,
        parameter_overrides=[
            *params_of(opts, planner).overrides(),
            Parameter("use_sim_time", value=sim_time),
        ],
    )
    InspectionParams().declare(node)
    return node


def _begin(mission: Any, start: _Start, link: _RobotLink) -> None:
    """Set up the run folder and pass the pre-flight: a new mission's start (with what it
    flies on the graph in mission.json), or a resume from its journal."""
    from culvert_vision.app import launch

    if start.contents is not None:
        launch.resume_and_check(mission, start.contents)
        return
    drivers = link.drivers
    ros2_meta: dict[str, Any] = {"transport": "rmw_fastrtps_cpp", "planner": start.planner}
    if drivers is not None:
        ros2_meta["robot_profile"] = {
            "name": drivers.name,
            "file": PROFILE_FILE,
            "sim_time": link.sim_time,
            "topics": drivers.topics(),
            # how frames travel: the profile's choice and the Fast DDS file used
            "frames_transport": drivers.transport.kind,
            "control_msgs": control_msgs_of(drivers),
            "fastdds_profiles_file": os.environ.get(PROFILES_ENV[0]),
        }
        _keep_profile(start.run_dir, drivers)
    launch.setup_and_check(mission, ros2=ros2_meta)


def _execute(
    graph: RosGraph,
    inspection: InspectionNode,
    runner: Any,
    run_dir: Path,
    bridge: SimBridge | None,
    *,
    cancel: Callable[[int, str, float], bool] | None,
    on_feedback: Callable[[int, str, float, str], None] | None,
    timeout_s: float,
) -> SimMissionResult:
    """The mission executive: one ``InspectWaypoint`` goal per waypoint, until one fails or
    the mission is finished."""
    feedback: list[tuple[int, str, float, str]] = []
    outcomes: list[WaypointOutcome] = []
    exe = graph.create_node(EXECUTIVE_NODE)
    client: Any = ActionClient(exe, inspection.Inspect, inspection.n.inspect_waypoint)
    if not wait_discovered(client, 30.0):
        raise RuntimeError("the inspection node's inspect_waypoint action did not appear")
    time.sleep(0.5)  # let the endpoints match (see devices.RosLink.ready)
    for k in range(runner.state.n_waypoints):
        o = _send_waypoint(client, inspection.Inspect, k, feedback, cancel, on_feedback, timeout_s)
        outcomes.append(o)
        if o.status != "succeeded" or runner.finished:
            break
    return SimMissionResult(run_dir, outcomes, feedback, _faults(bridge))


PROFILE_FILE = "robot-profile.yaml"


def recording_path(run_dir: Path) -> Path:
    """``recording.mcap``, or ``recording-N.mcap`` for a resumed mission's later sessions."""
    path, n = run_dir / "recording.mcap", 2
    while path.exists() or path.with_name(path.name + ".partial").exists():
        path, n = run_dir / f"recording-{n}.mcap", n + 1
    return path


def _start_recorder(graph: RosGraph, run_dir: Path, names: RosNames, drivers: Any) -> McapRecorder:
    """Record what the mission uses: the drivers' topics (types from their publishers), or
    the simulator bridge's, and the inspection node's outputs."""
    if drivers is not None:
        robot_topics = list(drivers.topics())
    else:
        robot_topics = [
            names.camera1_rgb,
            names.camera1_depth,
            names.camera1_info,
            names.camera2_image,
            names.camera2_info,
            names.odom,
            names.culvert_odom,
            names.joint_states,
        ]
    ours = [names.markers, names.findings, names.events]
    topics = {t if t.startswith("/") else f"/{t}": None for t in [*robot_topics, *ours]}
    recorder = McapRecorder(recording_path(run_dir), topics)
    recorder.setup(graph.create_node("culvert_vision_recorder"))
    return recorder


def _robot_profile(opts: Any, run_dir: Path, *, resumed: bool) -> Any:
    """The robot profile to fly: the launch's; on a resume the run folder's (its
    ``robot-profile.yaml`` when the mission ran on drivers: the latest, a corrected one
    included), else what ``mission.json`` recorded."""
    from culvert_vision.app import launch
    from culvert_vision.app.profile import load_robot_profile

    if not resumed:
        return load_robot_profile(opts.robot.profile)
    if (run_dir / PROFILE_FILE).is_file():
        return load_robot_profile(run_dir / PROFILE_FILE)
    return launch.flown_profile(run_dir, opts)


def _driver_profile(robot_profile: Any) -> Any:
    """The driver view of the robot profile, or None (no ROS 2 driver backends)."""
    from culvert_vision.ros2.drivers.profile import driver_profile

    try:
        return driver_profile(robot_profile)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def _keep_profile(run_dir: Path, drivers: Any) -> None:
    """The profile's text into the run folder (before the mission starts there)."""
    if (run_dir / "journal.jsonl").exists():
        raise FileExistsError(f"{run_dir} already holds a mission; use --resume {run_dir}")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / PROFILE_FILE).write_text(drivers.source)


def _replace_profile(run_dir: Path, robot: str) -> None:
    """A resume with another profile: it becomes the run folder's, the earlier one is kept
    as ``robot-profile.before-N.yaml``."""
    from culvert_vision.app.profile import profile_path

    text = profile_path(robot).read_text()
    cur = run_dir / PROFILE_FILE
    if cur.is_file():
        if cur.read_text() == text:
            return
        n = 1
        while (run_dir / f"robot-profile.before-{n}.yaml").exists():
            n += 1
        cur.rename(run_dir / f"robot-profile.before-{n}.yaml")
    cur.write_text(text)


def control_msgs_of(drivers: Any) -> str | None:
    """The control_msgs generation a profile's pan-tilt speaks (None: no action, a PTU)."""
    entry = drivers.devices.get("pan_tilt")
    return None if entry is None else getattr(entry.config, "control_msgs", None)


def _graph_sim_time(graph: RosGraph, drivers: Any) -> bool:
    """The profile's ``clock``: ``wall`` is the system's; ``ros2`` (the drivers' own) is sim
    time when something publishes /clock (a simulator under the drivers' names)."""
    if drivers.clock == "wall":
        return False
    if drivers.clock != "ros2":
        raise ConfigError(
            f"{drivers.path}: clock: {drivers.clock}: a robot on ROS 2 drivers runs on "
            "clock: ros2 (the graph's: a simulator's /clock, else the system's) or wall"
        )
    # Endpoints are discovered one by one (slowly on a loaded machine): look for the whole
    # probe time unless /clock shows up (a real robot's mission starts that much later).
    probe = graph.create_node("culvert_clock_probe")
    deadline = time.monotonic() + drivers.graph.clock_probe_s
    while time.monotonic() < deadline:
        if probe.count_publishers("/clock") > 0:
            return True
        time.sleep(0.05)
    return False


def _journal_warning(runner: Any, device: str, message: str) -> None:
    """A device's warning (e.g. intrinsics that disagree with the rig) into the journal."""
    runner.warnings.append(f"{device}: {message}")
    if runner.journal is not None:
        runner.journal.append("device_warning", runner.now(), device=device, message=message)


def _faults(bridge: SimBridge | None) -> list[str]:
    return list(bridge.faults) if bridge is not None else []


def send_goal(
    waypoint: int,
    *,
    domain_id: int | None = None,
    cancel_after_s: float | None = None,
    on_feedback: Callable[[int, str, float, str], None] | None = None,
    timeout_s: float = 3600.0,
) -> WaypointOutcome:
    """Send one ``InspectWaypoint`` goal to an inspection node on the graph and wait for its
    result (``culvert-vision ros2 goal``); ``cancel_after_s`` cancels it after that many wall
    seconds (the mission is then interrupted, resumable)."""
    actions = build_interfaces.load_actions()
    names = RosNames()
    t0 = time.monotonic()
    with RosGraph(domain_id) as graph:
        client: Any = ActionClient(
            graph.create_node("culvert_operator"), actions.InspectWaypoint, names.inspect_waypoint
        )
        if not wait_discovered(client, 30.0):
            raise TimeoutError("no inspection node serves inspection/inspect_waypoint")
        time.sleep(0.5)  # let the endpoints match (see devices.RosLink.ready)
        cancel = None
        if cancel_after_s is not None:
            limit = cancel_after_s

            def cancel(_k: int, _step: str, _p: float) -> bool:
                return time.monotonic() - t0 >= limit

        return _send_waypoint(
            client, actions.InspectWaypoint, waypoint, [], cancel, on_feedback, timeout_s
        )


def serve_sim_bridge(
    opts: Any, *, domain_id: int | None = None, stop: threading.Event | None = None
) -> None:
    """Serve the simulated robot of ``opts`` (scene, rig, camera scale, seed) on the graph
    until ``stop`` is set (or forever): ``culvert-vision ros2 bridge``."""
    from culvert_vision.app import launch
    from culvert_vision.app.profile import load_robot_profile

    if not opts.robot.scene:
        raise ConfigError("the bridge serves a simulated robot: give a scene (--scene smoke)")
    scene, _ = launch.load_scene_for(opts)
    robot, _ = launch.build_devices(
        opts, load_robot_profile(opts.robot.profile), launch.load_rig_for(opts), scene
    )
    stop = stop or threading.Event()
    with RosGraph(domain_id) as graph:
        bridge = SimBridge(graph.create_node(BRIDGE_NODE), robot).start()
        try:
            stop.wait()
        finally:
            bridge.close()


def _send_until_answered(
    client: Any, goal: Any, on_fb: Callable[[Any], None], timeout_s: float, what: str
) -> Any:
    """Send a goal, again every 2 s until a server answers: a server just (re)started
    may not have matched us yet, or the graph may still list a dead one (Fast DDS keeps stale
    endpoints for seconds), and then the goal reached no one. Every attempt stays valid: the
    first answer wins."""
    deadline = time.monotonic() + timeout_s
    futures: list[Any] = []
    while True:
        futures.append(client.send_goal_async(goal, feedback_callback=on_fb))
        retry_at = min(deadline, time.monotonic() + 2.0)
        while time.monotonic() < retry_at:
            for f in futures:
                if f.done():
                    return f.result()
            time.sleep(0.02)
        if time.monotonic() >= deadline:
            raise TimeoutError(
                f"no inspection node accepted or refused {what} in {timeout_s:.0f} s"
            )


def _send_waypoint(
    client: ActionClient,
    action: Any,
    k: int,
    feedback: list[tuple[int, str, float, str]],
    cancel: Callable[[int, str, float], bool] | None,
    on_feedback: Callable[[int, str, float, str], None] | None,
    timeout_s: float,
) -> WaypointOutcome:
    handle: dict[str, Any] = {}
    want_cancel = threading.Event()
    lock = threading.Lock()

    def on_fb(msg: Any) -> None:
        f = msg.feedback
        item = (k, f.step, float(f.progress), f.detail)
        feedback.append(item)
        if on_feedback is not None:
            on_feedback(*item)
        if cancel is not None and not want_cancel.is_set() and cancel(k, f.step, float(f.progress)):
            want_cancel.set()
            with lock:  # feedback may come before the goal handle does
                if "gh" in handle:
                    handle["gh"].cancel_goal_async()

    gh = _send_until_answered(client, action.Goal(waypoint=k), on_fb, 30.0, f"goal {k}")
    with lock:
        handle["gh"] = gh
        if want_cancel.is_set() and gh.accepted:
            gh.cancel_goal_async()
    if not gh.accepted:
        return WaypointOutcome(k, "rejected", "goal rejected", 0, 0, [])
    wrapped = wait_future(gh.get_result_async(), timeout_s, f"waypoint {k}")
    r = wrapped.result
    from action_msgs.msg import GoalStatus

    status = {
        GoalStatus.STATUS_SUCCEEDED: "succeeded",
        GoalStatus.STATUS_CANCELED: "canceled",
        GoalStatus.STATUS_ABORTED: "aborted",
    }.get(wrapped.status, str(wrapped.status))
    import json

    return WaypointOutcome(
        k, status, r.message, r.rois, r.visited, json.loads(r.findings_json or "[]")
    )
