"""The inspection node: the unchanged mission runner over ROS-backed devices, with the mission's
steps as ROS 2 actions.

- ``inspection/inspect_waypoint`` (``culvert_vision_interfaces/action/InspectWaypoint``): run
  the mission through waypoint k (see, decide, visit every reachable viewpoint; the last
  waypoint, or k = -1, also assesses and writes ``findings.json``). Feedback after every step;
  cancel interrupts the mission safely (safe state, everything journaled, findings marked
  interrupted), and ``--resume RUN_DIR`` continues it later.
- ``inspection/visit_viewpoint`` (``VisitViewpoint``): an operator's close-up outside the
  mission plan (move, aim, light, settle, capture), saved under ``RUN_DIR/manual/``; refused
  while a waypoint goal runs.
- ``inspection/markers`` (MarkerArray: ROIs and viewpoints), ``inspection/findings``
  (std_msgs/String: ``findings.json``), ``inspection/events`` (std_msgs/String: one JSON line
  per mission step).

Parameters (declared on the node): ``rig``, ``proposer``, ``model``, ``base_url``,
``planner``, ``scene``, ``seed``, ``waypoint_spacing_m``, ``length_m``, ``camera_scale``, plus
``use_sim_time``.
"""

from __future__ import annotations

import functools
import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from culvert_vision.mission.hardware import HardwareFault
from culvert_vision.ros2 import build_interfaces
from culvert_vision.ros2.markers import mission_markers
from culvert_vision.ros2.names import RosNames
from culvert_vision.ros2.qos import latched, reliable

INSPECTION_NODE = "culvert_inspection"


@dataclass(frozen=True)
class InspectionParams:
    """The inspection node's ROS parameters (names as declared)."""

    rig: str = ""  # rig YAML; "" = the shipped Spot rig
    proposer: str = "offline"  # VLM backend for proposals and assessments
    model: str = ""
    base_url: str = ""
    planner: str = ""  # planner YAML; "" = the shipped one
    scene: str = ""  # simulated scene ("" = a robot)
    seed: int = 0
    waypoint_spacing_m: float = 5.0
    length_m: float = 0.0  # 0 = the scene's length
    camera_scale: float = 1.0

    def declare(self, node: Node) -> InspectionParams:
        """Declare every field on ``node`` (defaults from self) and read them back."""
        values: dict[str, Any] = {}
        for name, default in vars(self).items():
            if not node.has_parameter(name):
                node.declare_parameter(name, default)
            values[name] = node.get_parameter(name).value
        return InspectionParams(**values)

    def overrides(self) -> list[Any]:
        from rclpy.parameter import Parameter

        return [Parameter(k, value=v) for k, v in vars(self).items()]


def planner_plan_fn(path: str) -> Any:
    """A plan function with the planner settings of ``path`` (None: the runner's default)."""
    if not path:
        return None
    from culvert_vision.planning import load_planner_config, plan_viewpoints

    return functools.partial(plan_viewpoints, config=load_planner_config(path))


def waypoint_done(state: Any, k: int) -> bool:
    """Waypoint k's frame is taken, its plan made and every stop of it visited."""
    plan = state.plans.get(k)
    return (
        k in state.frames and plan is not None and all(s.id in state.captures for s in plan.stops)
    )


def interrupt(runner: Any, reason: str) -> None:
    """Interrupt a running mission as Ctrl-C does: fault event, safe state, findings marked
    interrupted, journal closed. The run folder then resumes with ``--resume``."""
    runner.interrupt(reason)
    for _ in range(1000):  # deliver what is still due, write findings, journal the end
        if not runner.tick():
            break


class InspectionNode:
    """Hosts a set-up :class:`~culvert_vision.mission.runner.MissionRunner` (whose robot is a
    ROS robot) on ``node`` and serves its actions."""

    def __init__(self, node: Node, runner: Any, *, names: RosNames | None = None) -> None:
        self.node, self.runner = node, runner
        self.n = names or RosNames()
        self._run_lock = threading.Lock()
        self._group = ReentrantCallbackGroup()
        self._seen: tuple[int, ...] = ()
        self._findings_sent = False
        self._manual = 0
        actions = build_interfaces.load_actions()
        self.Inspect, self.Visit = actions.InspectWaypoint, actions.VisitViewpoint
        self.pub_markers = node.create_publisher(MarkerArray, self.n.markers, latched(1))
        self.pub_findings = node.create_publisher(String, self.n.findings, latched(1))
        self.pub_events = node.create_publisher(String, self.n.events, reliable(100))
        self._servers = [
            ActionServer(
                node,
                self.Inspect,
                self.n.inspect_waypoint,
                execute_callback=self._execute_waypoint,
                goal_callback=self._accept,
                cancel_callback=lambda _g: CancelResponse.ACCEPT,
                callback_group=self._group,
            ),
            ActionServer(
                node,
                self.Visit,
                self.n.visit_viewpoint,
                execute_callback=self._execute_visit,
                goal_callback=self._accept,
                cancel_callback=lambda _g: CancelResponse.ACCEPT,
                callback_group=self._group,
            ),
        ]

    # -- goals -----------------------------------------------------------------------------------
    def _accept(self, _goal: Any) -> GoalResponse:
        # One goal at a time drives the robot; a second is refused rather than queued.
        return GoalResponse.REJECT if self._run_lock.locked() else GoalResponse.ACCEPT

    def _event(self, step: str, **data: Any) -> None:
        self.pub_events.publish(String(data=json.dumps({"step": step, **data})))

    def _execute_waypoint(self, gh: Any) -> Any:
        res = self.Inspect.Result()
        k = int(gh.request.waypoint)
        if not self._run_lock.acquire(blocking=False):
            res.message = "another goal is running"
            gh.abort()
            return res
        try:
            return self._run_waypoint(gh, k, res)
        finally:
            self._run_lock.release()

    def _run_waypoint(self, gh: Any, k: int, res: Any) -> Any:
        r = self.runner
        n = r.state.n_waypoints
        if not -1 <= k < n:
            res.message = f"waypoint must be in [-1, {n - 1}] (-1: to the end), got {k}"
            gh.abort()
            return res
        to_end = k in (-1, n - 1)
        last_fb: tuple[str, float] | None = None
        while not r.finished:
            if gh.is_cancel_requested and r.at_robot_boundary:
                interrupt(r, f"goal inspect_waypoint {k} canceled over ROS 2")
                self._publish(force=True)
                self._fill(res, k)
                res.message = (
                    f"canceled: the mission is interrupted; resume it with --resume {r.run_dir}"
                )
                self._event("canceled", waypoint=k)
                gh.canceled()
                return res
            if not to_end and waypoint_done(r.state, k):
                break
            r.tick()
            fb = self._feedback(k)
            if (fb.step, fb.progress) != last_fb:
                last_fb = (fb.step, fb.progress)
                gh.publish_feedback(fb)
            self._publish()
        self._fill(res, k)
        if r.state.phase == "interrupted":
            f = r.state.fault
            res.message = f"mission interrupted: {f.message if f is not None else 'fault'}"
            gh.abort()
        else:
            res.success = True
            gh.succeed()
        return res

    def _feedback(self, k: int) -> Any:
        st = self.runner.state
        plan = st.plans.get(k)
        if st.findings_status is not None:
            step = "done"
        elif k >= 0 and plan is not None and plan.stops:
            step = "visit"
        elif k >= 0 and k in st.frames:
            step = "decide"
        else:
            step = "see"
        stops = plan.stops if plan is not None else ()
        done = (k in st.frames) + sum(s.id in st.captures for s in stops)
        total = 1 + len(stops) + (1 if plan is None else 0)
        fb = self.Inspect.Feedback()
        fb.step = step
        fb.progress = float(min(1.0, done / total))
        fb.detail = (
            f"waypoint {len(st.frames)} of {st.n_waypoints}, ROIs {len(st.primary_rois())}, "
            f"close-ups {len(st.captures)}, assessed {len(st.assessments)}, "
            f"t_sim {self.runner.now():.1f} s"
        )
        return fb

    def _fill(self, res: Any, k: int) -> None:
        st = self.runner.state
        ks = range(st.n_waypoints) if k == -1 else [k]
        res.rois = sum(1 for r in st.rois.values() if r.waypoint in ks)
        res.visited = sum(
            1
            for kk in ks
            for s in (st.plans[kk].stops if kk in st.plans else ())
            if s.id in st.captures
        )
        doc = self._findings_doc()
        if doc is not None:
            items = [f for f in doc["findings"] if k == -1 or f.get("waypoint") == k]
        else:
            items = [
                {
                    "id": r.id,
                    "waypoint": r.waypoint,
                    "clock": r.clock_h,
                    "center_S": r.center_S,
                    "rationale": r.hypothesis.rationale,
                }
                for r in st.primary_rois()
                if r.waypoint in ks
            ]
        res.findings_json = json.dumps(items)

    def _findings_doc(self) -> dict[str, Any] | None:
        p = self.runner.layout.findings_json
        if self.runner.state.findings_status is None or not p.is_file():
            return None
        doc: dict[str, Any] = json.loads(p.read_text())
        return doc

    def _publish(self, *, force: bool = False) -> None:
        """Markers when the ROIs, plans or assessments changed; findings once written."""
        st = self.runner.state
        seen = (len(st.frames), len(st.rois), len(st.plans), len(st.captures), len(st.assessments))
        if force or seen != self._seen:
            if seen[:3] != self._seen[:3] or seen[4:] != self._seen[4:] or force:
                stamp = self.node.get_clock().now().to_msg()
                self.pub_markers.publish(
                    mission_markers(st, self.runner.rig, self.n.ccf_frame, stamp)
                )
            self._event(
                "progress",
                frames=seen[0],
                rois=seen[1],
                plans=seen[2],
                captures=seen[3],
                assessments=seen[4],
                t_sim_s=self.runner.now(),
            )
            self._seen = seen
        if not self._findings_sent:
            doc = self._findings_doc()
            if doc is not None:
                self.pub_findings.publish(String(data=json.dumps(doc)))
                self._findings_sent = True

    # -- an operator's close-up ------------------------------------------------------------------
    def _execute_visit(self, gh: Any) -> Any:
        res = self.Visit.Result()
        if not self._run_lock.acquire(blocking=False):
            res.message = "a waypoint goal is running"
            gh.abort()
            return res
        try:
            return self._visit(gh, res)
        except (HardwareFault, ValueError) as exc:
            res.message = str(exc)
            gh.abort()
            return res
        finally:
            self._run_lock.release()

    def _visit(self, gh: Any, res: Any) -> Any:
        from culvert_vision.runfolder import MANUAL_DIR, atomic_write_json, png_bytes, write_new

        q, robot, rig = gh.request, self.runner.robot, self.runner.rig
        connected_here = not robot.base.is_connected
        if connected_here:
            robot.connect()
        try:
            steps = ("move", "aim", "light", "settle", "capture")

            def step(i: int) -> bool:
                if gh.is_cancel_requested:
                    return False
                fb = self.Visit.Feedback()
                fb.step, fb.progress = steps[i], i / len(steps)
                gh.publish_feedback(fb)
                return True

            if not step(0):
                return self._visit_canceled(gh, res)
            moved = robot.base.move_to(float(q.x_m))
            if not step(1):
                return self._visit_canceled(gh, res)
            cmd = robot.pan_tilt.command(float(q.pan_rad), float(q.tilt_rad))
            if not step(2):
                return self._visit_canceled(gh, res)
            robot.lights.set_inspection(True)
            try:
                step(3)
                robot.clock.sleep(rig.settle_s)
                step(4)
                frame = robot.camera2.capture()
            finally:
                robot.lights.set_inspection(False)
            self._manual += 1
            roi = "".join(c if c.isalnum() or c in "-_" else "_" for c in q.roi_id) or "manual"
            rel = f"{MANUAL_DIR}/{roi}-{int(time.time())}-{self._manual}.png"
            out = Path(self.runner.run_dir) / rel
            out.parent.mkdir(parents=True, exist_ok=True)
            sha = write_new(out, png_bytes(frame.rgb))
            atomic_write_json(
                out.with_suffix(".json"),
                {
                    "roi_id": q.roi_id,
                    "sha256": sha,
                    "pan_rad": frame.pan_rad,
                    "tilt_rad": frame.tilt_rad,
                    "x_m": frame.x_m,
                    "stamp_s": frame.stamp_s,
                    "requested": {"x_m": q.x_m, "pan_rad": q.pan_rad, "tilt_rad": q.tilt_rad},
                },
            )
            res.success, res.message = True, ""
            res.x_m, res.pan_rad, res.tilt_rad = moved.x_m, cmd.pan_rad, cmd.tilt_rad
            res.clamped, res.closeup_path = cmd.clamped, rel
            self._event("manual_closeup", path=rel, roi_id=q.roi_id)
            gh.succeed()
            return res
        finally:
            if connected_here:
                robot.safe_state()
                robot.disconnect()

    def _visit_canceled(self, gh: Any, res: Any) -> Any:
        self.runner.robot.safe_state()
        res.message = "canceled"
        gh.canceled()
        return res
