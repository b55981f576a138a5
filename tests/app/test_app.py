"""The composition root: robot profiles, the device registry, per-role prompts, pre-flight,
and a custom rig flown through ``inspect`` with the field time following its speed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from culvert_vision.app import launch
from culvert_vision.app.devices import DEVICE_BACKENDS, BuildContext
from culvert_vision.app.profile import DeviceSpec, load_robot_profile
from culvert_vision.cli.main import build_app
from culvert_vision.errors import ConfigError, PreflightError
from culvert_vision.vlm.fake_server import FakeOpenAIServer, Reply

SCALE = 0.2
FAST = ["--sim", "smoke", "--camera-scale", str(SCALE), "--quiet", "--no-report"]


def _text(res: Any) -> str:
    return " ".join(str(res.output).split())


def _only_run(out: Path) -> Path:
    (d,) = [p for p in out.iterdir() if p.is_dir()]
    return d


def _journal(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (run_dir / "journal.jsonl").read_text().splitlines()]


MOTION = {"observation", "capture", "vlm_request", "proposal", "fusion", "plan"}


# -- robot profiles -------------------------------------------------------------------------------
def test_the_shipped_sim_profile_loads_and_builds_the_simulator() -> None:
    profile = load_robot_profile("sim")
    assert profile.name == "sim" and profile.clock == "sim"
    assert {profile.spec(r).backend for r in ("base", "camera1", "lights")} == {"sim"}
    assert profile.safety.min_battery_percent is None
    mission = launch.build_mission(
        launch.LaunchOptions.of(sim="smoke", camera_scale=SCALE), Path("/nonexistent/run")
    )
    assert type(mission.runner.robot.camera2).__name__ == "SimCamera2"


def test_a_typo_in_a_profile_names_the_file_the_key_and_the_fix(tmp_path: Path) -> None:
    doc = yaml.safe_load(Path(load_robot_profile("sim").source).read_text())
    bad = dict(doc, devices={**doc["devices"], "camrea1": doc["devices"]["camera1"]})
    del bad["devices"]["camera1"]
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"typo.yaml: devices.camrea1: .*did you mean 'camera1'"):
        load_robot_profile(path)
    bad = dict(doc, devices={**doc["devices"], "base": {"backend": "simm"}})
    path.write_text(yaml.safe_dump(bad))
    opts = launch.LaunchOptions.of(sim="smoke", camera_scale=SCALE, robot=str(path))
    with pytest.raises(ConfigError, match=r"devices.base.backend: .*'simm'.*did you mean 'sim'"):
        launch.build_mission(opts, tmp_path / "run")
    bad = dict(doc, devices={**doc["devices"], "base": {"backend": "sim", "gait_overhed_s": 1}})
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match=r"devices.base.gait_overhed_s: .*'gait_overhead_s'"):
        launch.build_mission(opts, tmp_path / "run")
    path.write_text(yaml.safe_dump(dict(doc, clock="wal")))
    with pytest.raises(ConfigError, match=r"typo.yaml: clock: no clock 'wal'.*'wall'"):
        launch.build_mission(opts, tmp_path / "run")
    with pytest.raises(ConfigError, match="did you mean 'sim'"):
        load_robot_profile("simm")


def test_sim_options_in_a_profile_reach_the_simulated_robot(tmp_path: Path) -> None:
    doc = yaml.safe_load(Path(load_robot_profile("sim").source).read_text())
    doc["devices"]["base"] = {"backend": "sim", "gait_overhead_s": 4.0}
    path = tmp_path / "slow-gait.yaml"
    path.write_text(yaml.safe_dump(doc))
    opts = launch.LaunchOptions.of(sim="smoke", camera_scale=SCALE, robot=str(path))
    robot = launch.build_mission(opts, tmp_path / "run").runner.robot
    robot.connect()
    assert robot.base.move_to(1.0).duration_s == pytest.approx(1.0 / 0.3 + 4.0, abs=0.1)


def test_simulated_cameras_render_from_whatever_base_is_configured() -> None:
    """A profile with a real (here scripted) base and simulated cameras: camera-1 renders from
    the scripted base's pose, exactly what the simulated base renders there without drift."""
    from culvert_vision.config.rig import load_rig
    from culvert_vision.mission.testing import FakeClock, FaultPlan, ScriptedBase
    from culvert_vision.sim.robot import make_sim_robot
    from culvert_vision.sim.scene import load_scene

    rig = launch.scaled_rig(load_rig(), SCALE)
    scene = load_scene("smoke")
    clock = FakeClock()
    ctx = BuildContext(rig=rig, clock=clock, seed=3, scene=scene)
    ctx.profile = load_robot_profile("sim")
    base = ScriptedBase(clock, 0.5, FaultPlan())
    ctx.devices["base"] = base
    sim = DeviceSpec(backend="sim")
    for role in ("pan_tilt", "lights", "camera1"):
        ctx.devices[role] = DEVICE_BACKENDS[(role, "sim")].factory(sim, ctx)
    for d in ctx.devices.values():
        d.connect()
    base.move_to(3.0)
    ctx.devices["lights"].set_flood(True)  # type: ignore[attr-defined]
    frame = ctx.devices["camera1"].capture()  # type: ignore[attr-defined]
    assert frame.x_m == 3.0 and frame.T_S_C1[0, 3] == pytest.approx(rig.T_S_C1(3.0)[0, 3])

    ref = make_sim_robot(scene, rig, seed=3, odometry_drift_per_m=0.0, stop_error_m=0.0)
    ref.connect()
    ref.base.move_to(3.0)
    ref.lights.set_flood(True)
    np.testing.assert_array_equal(frame.rgb, ref.camera1.capture().rgb)
    assert clock.now() > 3.0 / 0.5  # the scripted base's walk and the capture, on its clock


def test_the_robot_profile_is_recorded_in_the_run_folder(tmp_path: Path) -> None:
    res = CliRunner().invoke(build_app(), ["inspect", *FAST, "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    doc = json.loads((_only_run(tmp_path) / "mission.json").read_text())
    rp = doc["robot_profile"]
    assert rp["name"] == "sim" and rp["devices"]["camera1"] == {"backend": "sim"}
    assert rp["source"].endswith("robots/sim.yaml") and "safety" in rp
    # the offline proposer's own spacing, recorded as flown (a resume flies the same stops)
    assert doc["launch"]["mission"]["waypoint_spacing_m"] == 2.5


# -- waypoint spacing -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("vlm", "given", "flown"),
    [
        ("offline", None, 2.5),
        ("sim-oracle", None, 5.0),
        ("offline", 4.0, 4.0),
        ("openai", 3.0, 3.0),
    ],
)
def test_the_waypoint_spacing_follows_the_proposer_unless_the_user_sets_it(
    vlm: str, given: float | None, flown: float
) -> None:
    # the offline proposer finds the small dark defects only within ~2.5 m, the paper's VLM
    # at 5 m; --waypoint-spacing always wins
    opts = launch.LaunchOptions.of(sim="smoke", vlm=vlm, waypoint_spacing_m=given)
    rig = launch.load_rig_for(opts)
    config = launch.mission_config(opts, 20.0, rig)
    assert config.waypoint_spacing_m == flown
    assert config.peek_min_latency_s == pytest.approx(2.0 * flown / rig.base_speed_m_s)
    assert config.waypoints_m[:2] == (0.0, flown)
    if vlm != "openai":  # (its proposer needs a key to be built)
        mission = launch.build_mission(dataclasses_replace(opts, camera_scale=SCALE), Path("/x/r"))
        assert mission.meta()["launch"]["mission"]["waypoint_spacing_m"] == flown
        assert mission.runner.config.waypoint_spacing_m == flown


# -- prompts per role -----------------------------------------------------------------------------
PAPER_ANSWER = json.dumps(
    [
        {
            "reason": "rust staining at the corrugations",
            "probability": 0.6,
            "bbox": [5, 20, 30, 60],
        },
        {"reason": "a dark patch near the crown", "probability": 0.4, "bbox": [60, 5, 80, 25]},
    ]
)
ASSESS_ANSWER = json.dumps({"label": "Confirmed", "description": "rust staining on the wall"})


def test_inspect_with_the_papers_proposal_prompt_against_a_scripted_server(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", "sk-test-compatible-123456")
    with FakeOpenAIServer(models=("m",), api_key="sk-test-compatible-123456") as srv:
        srv.default = Reply(text=ASSESS_ANSWER)
        srv.push(Reply(text=PAPER_ANSWER))
        args = ["inspect", *FAST, "--vlm", "openai-compatible", "--base-url", srv.base_url]
        args += ["--model", "m", "--proposal-prompt", "proposal-paper", "--out", str(tmp_path)]
        res = CliRunner().invoke(build_app(), args)
        assert res.exit_code == 0, res.output
        requests = list(srv.requests)
    run = _only_run(tmp_path)
    doc = json.loads((run / "findings.json").read_text())
    assert doc["summary"]["status"] == "completed"
    prompts = {
        e["event"]["proposal"]["prompt"] for e in _journal(run) if e["type"] == "proposal"
    } | {e["event"]["assessment"]["prompt"] for e in _journal(run) if e["type"] == "assessment"}
    assert "proposal-paper" in prompts and "assessment-v1" in prompts
    posts = [r for r in requests if r.path.endswith("/chat/completions")]
    texts = [json.dumps(r.body) for r in posts]
    assert any("0-100 scale" in t for t in texts)  # the paper's proposal prompt was sent
    assert any("Confirmed" in t and "0-100 scale" not in t for t in texts)  # assessment's own
    assert requests[0].path.endswith("/models")  # pre-flight first, before any frame


def test_prompt_flags_are_per_role() -> None:
    opts = launch.LaunchOptions.of(
        vlm="openai", proposal_prompt="proposal-paper", assessment_prompt="assessment-v1"
    )
    assert launch.vlm_options(opts, None, "proposer")["prompt"] == "proposal-paper"
    assert launch.vlm_options(opts, None, "assessor")["prompt"] == "assessment-v1"
    assert "prompt" not in launch.vlm_options(launch.LaunchOptions.of(vlm="openai"), None)


# -- pre-flight -----------------------------------------------------------------------------------
def test_inspect_openai_without_a_key_exits_2_before_any_motion(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    res = CliRunner().invoke(
        build_app(), ["inspect", *FAST, "--vlm", "openai", "--out", str(tmp_path)]
    )
    assert res.exit_code == 2, res.output
    assert "OPENAI_API_KEY" in _text(res) and "vlm.proposer" in _text(res)
    assert "Traceback" not in res.output and _text(res).count("error:") == 1
    assert list(tmp_path.iterdir()) == []  # no run folder left behind per failed try (#27)

    # the same through the API, which keeps the record: the simulated robot never moved and
    # no time passed, the journal holds the failed pre-flight and no motion
    mission = launch.build_mission(
        launch.LaunchOptions.of(sim="smoke", vlm="openai", camera_scale=SCALE), tmp_path / "api"
    )
    with pytest.raises(PreflightError, match="OPENAI_API_KEY") as info:
        launch.setup_and_check(mission)
    assert info.value.check == "vlm.proposer.key"
    entries = _journal(tmp_path / "api")
    assert not {e["type"] for e in entries} & MOTION  # no frame, no move, no VLM call
    (pre,) = [e for e in entries if e["type"] == "preflight"]
    failed = [c["name"] for c in pre["checks"] if not c["ok"]]
    assert pre["ok"] is False and failed[0] == "vlm.proposer.key"
    robot = mission.runner.robot
    assert robot.base.pose_x() == 0.0 and robot.clock.now() == 0.0 and not robot.base.is_connected


def test_a_rejected_key_names_its_variable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", "sk-wrong-key-000000")
    with FakeOpenAIServer(models=("m",), api_key="sk-right-key-111111") as srv:
        args = ["inspect", *FAST, "--vlm", "openai-compatible", "--base-url", srv.base_url]
        res = CliRunner().invoke(build_app(), [*args, "--model", "m", "--out", str(tmp_path)])
        posts = [r for r in srv.requests if r.path.endswith("/chat/completions")]
    assert res.exit_code == 2, res.output
    assert "OPENAI_COMPATIBLE_API_KEY" in _text(res) and "rejected" in _text(res)
    assert "sk-wrong" not in res.output and not posts


def test_a_model_the_server_does_not_serve_fails_preflight(tmp_path: Path) -> None:
    with FakeOpenAIServer(models=("qwen2.5-vl",)) as srv:
        opts = launch.LaunchOptions.of(
            sim="smoke", vlm="openai-compatible", base_url=srv.base_url, model="qwen-typo"
        )
        mission = launch.build_mission(dataclasses_replace(opts, camera_scale=SCALE), tmp_path)
        with pytest.raises(PreflightError, match=r"does not serve model 'qwen-typo'.*qwen2\.5-vl"):
            launch.setup_and_check(mission)


def dataclasses_replace(opts: launch.LaunchOptions, **kw: Any) -> launch.LaunchOptions:
    return opts.replace(**kw)


def test_a_device_check_fails_the_mission_and_a_crashing_check_is_a_failure(
    tmp_path: Path,
) -> None:
    from culvert_vision.app.preflight import ask
    from culvert_vision.core.ports import CheckResult

    class LowBattery:
        def preflight(self) -> list[CheckResult]:
            return [CheckResult("battery", False, "12 % left; charge above 20 %")]

    class Broken:
        def preflight(self) -> list[CheckResult]:
            raise RuntimeError("lost the lease")

    assert ask("device.base", object()) == []
    assert ask("device.base", Broken())[0].ok is False
    mission = launch.build_mission(launch.LaunchOptions.of(camera_scale=SCALE), tmp_path / "r")
    mission.runner.robot.base.preflight = LowBattery().preflight  # type: ignore[attr-defined]
    with pytest.raises(PreflightError, match=r"device\.base\.battery.*12 %"):
        launch.setup_and_check(mission)


# -- a custom rig ---------------------------------------------------------------------------------
def _rig_file(tmp_path: Path, speed: float) -> Path:
    from culvert_vision.config.rig import default_rig_path

    doc = yaml.safe_load(Path(default_rig_path()).read_text())
    doc["name"] = f"custom-{speed}"
    doc["base"]["axial_speed_m_s"] = speed
    doc["camera2"]["position_m"] = [0.09, 0.0, 0.03]
    path = tmp_path / f"rig-{speed}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _walk(run_dir: Path) -> tuple[list[float], float, float]:
    """The axial positions the robot worked at, in order, ending at its exit portal, the field
    time portal to portal and its floor."""
    xs = []
    for e in _journal(run_dir):
        if e["type"] in ("observation", "capture"):
            rec = e["event"]["frame" if e["type"] == "observation" else "capture"]
            xs.append(float(rec["x_m"]))
        if e["type"] == "exited":
            xs.append(float(e["event"]["x_m"]))
    s = json.loads((run_dir / "findings.json").read_text())["summary"]
    return xs, float(s["field_time_s"]), float(s["floor_s"])


def test_a_custom_rigs_speed_sets_the_field_time(tmp_path: Path) -> None:
    runs = {}
    for speed in (0.3, 0.6):
        out = tmp_path / f"out-{speed}"
        rig = _rig_file(tmp_path, speed)
        # the oracle's modelled answers take no time: the field time is the robot's own
        # (the offline proposer's answers take their real compute time, which varies)
        args = ["--vlm", "sim-oracle", "--oracle-latency", "0", "--rig", str(rig)]
        res = CliRunner().invoke(build_app(), ["inspect", *FAST, *args, "--out", str(out)])
        assert res.exit_code == 0, res.output
        runs[speed] = _walk(_only_run(out))
        mission = json.loads((_only_run(out) / "mission.json").read_text())
        assert mission["launch"]["robot"]["rig"] == str(rig)
    (xs_slow, t_slow, floor_slow), (xs_fast, t_fast, floor_fast) = runs[0.3], runs[0.6]
    assert xs_slow == pytest.approx(xs_fast)  # the same stops (the mount moved both alike)
    walked = float(np.abs(np.diff([0.0, *xs_slow])).sum())
    assert walked > 5.0
    # every metre walked costs 1/0.3 - 1/0.6 s more at the slower speed (stop errors: mm),
    # less what of the gimbal's slews the longer walks hide (it turns while the base walks)
    extra = walked * (1 / 0.3 - 1 / 0.6)
    assert 0.8 * extra <= t_slow - t_fast <= extra + 0.25
    # the floor walks the same route at the rig's own speed
    assert floor_slow - floor_fast == pytest.approx(extra, rel=0.02)


def test_a_resumed_mission_flies_the_rig_and_robot_it_recorded_not_edited_files(
    tmp_path: Path,
) -> None:
    rig_path = _rig_file(tmp_path, 0.6)
    profile = yaml.safe_load(Path(load_robot_profile("sim").source).read_text())
    profile["devices"]["base"] = {"backend": "sim", "gait_overhead_s": 2.0}
    profile_path = tmp_path / "robot.yaml"
    profile_path.write_text(yaml.safe_dump(profile))
    opts = launch.LaunchOptions.of(
        sim="smoke",
        camera_scale=SCALE,
        rig=str(rig_path),
        robot=str(profile_path),
        sim_faults={"camera2": 2},
    )
    first = launch.start(opts, tmp_path)
    flown = first.rig
    first.run()
    assert first.state.phase == "interrupted"
    doc = yaml.safe_load(rig_path.read_text())
    doc["base"]["axial_speed_m_s"] = 0.1  # edited after the flight
    rig_path.write_text(yaml.safe_dump(doc))
    profile["devices"]["base"] = {"backend": "simm"}  # broken after the flight
    profile_path.write_text(yaml.safe_dump(profile))
    again = launch.resume(first.run_dir)
    assert again.rig == flown and again.rig.base_speed_m_s == 0.6
    assert again.robot.base.opts.gait_overhead_s == 2.0  # type: ignore[attr-defined]
    again.run()
    assert again.state.phase == "done"


def test_a_resumed_mission_checks_its_key_before_the_robot_walks_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from culvert_vision.sim.robot import SimBase

    key = "sk-test-compatible-123456"
    monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", key)
    with FakeOpenAIServer(models=("m",), api_key=key) as srv:
        srv.default = Reply(text=ASSESS_ANSWER)
        srv.push(Reply(text=PAPER_ANSWER))
        opts = launch.LaunchOptions.of(
            sim="smoke",
            vlm="openai-compatible",
            base_url=srv.base_url,
            model="m",
            proposal_prompt="proposal-paper",
            camera_scale=SCALE,
            sim_faults={"camera2": 2},
        )
        first = launch.start(opts, tmp_path)
        first.run()
        assert first.state.phase == "interrupted"
        lines_before = len(_journal(first.run_dir))

        monkeypatch.setenv("OPENAI_COMPATIBLE_API_KEY", "sk-revoked-000000")
        moves: list[float] = []
        real_move = SimBase.move_to

        def move_to(self: SimBase, x_m: float) -> Any:
            moves.append(x_m)
            return real_move(self, x_m)

        monkeypatch.setattr(SimBase, "move_to", move_to)
        # A resumed simulated robot stands where the journal last saw it; this one is found at
        # the portal (as a stand-in restarted at its origin), so the runner would walk it back.
        monkeypatch.setattr(launch, "last_x", lambda _contents: 0.0)
        with pytest.raises(PreflightError, match="OPENAI_COMPATIBLE_API_KEY"):
            launch.resume(first.run_dir)
    assert moves == []  # it never walked back
    new = _journal(first.run_dir)[lines_before:]
    assert [e["type"] for e in new] == ["preflight"] and new[0]["ok"] is False


def test_shared_resources_are_made_once_and_closed_last_first() -> None:
    """What a ROS 2 (or SDK) device backend relies on: one node for every device, released
    when the robot disconnects; a resource the caller handed in is the caller's to close."""
    from culvert_vision.config.rig import load_rig

    ctx = BuildContext(rig=load_rig())
    made: list[str] = []
    closed: list[str] = []

    def make_graph() -> str:
        made.append("graph")
        return "G"

    for _ in range(3):  # three ROS devices ask for the one graph
        assert ctx.resource("ros2.graph", make_graph, closed.append) == "G"
    ctx.resource("spot.lease", lambda: "L", closed.append)
    ctx.provide("ros2.node", "N")
    assert ctx.resource("ros2.node", lambda: "other") == "N"
    assert made == ["graph"]
    ctx.close()
    assert closed == ["L", "G"]  # last made first; the provided node is not closed here
