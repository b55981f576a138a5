"""Revisits: registration of two runs' odometry, close-up alignment, the aged scene, and a
revisit of a short culvert end to end (offset found, every known defect imaged, changes.json
valid, refused revisits, a resumed revisit ending with the same change calls)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from culvert_vision.app import launch
from culvert_vision.config.loader import load_model
from culvert_vision.errors import InputError
from culvert_vision.geometry.imreg import align_closeups
from culvert_vision.mission import revisit as rv
from culvert_vision.mission.controller import (
    MissionConfig,
    MissionState,
    initial_state,
    robot_agenda,
)
from culvert_vision.mission.records import PlanRecord, StopRecord
from culvert_vision.report.changes import build_changes, classify, evaluate_changes
from culvert_vision.runfolder.changes import ChangesError, parse_changes, write_changes
from culvert_vision.sim.aging import age_scene
from culvert_vision.sim.scene import SceneConfig, scene_config_yaml, scene_from_config, scene_path


def _texture(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    g = rng.standard_normal((n, m))
    return rv._high_pass(g, 3)


@settings(max_examples=15, deadline=None)
@given(st.integers(-40, 40), st.integers(0, 10_000))
def test_match_shift_recovers_an_axial_shift(bins: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    wall = _texture(rng, 400, 36)
    ref = wall[100:300]
    cur = wall[100 - bins : 300 - bins] + 0.3 * rng.standard_normal((200, 36))
    shift, unc, _, prom = rv.match_shift(ref, cur, max_shift_m=1.0)
    assert prom > 4
    assert abs(shift - (-bins) * rv.GRID_BIN_M) <= max(unc, rv.GRID_BIN_M)


def test_fit_registration_recovers_offset_and_scale() -> None:
    rng = np.random.default_rng(3)
    off, s = 0.4, 0.005
    obs = []
    for k, x in enumerate(np.arange(3.0, 60.0, 5.0)):
        shift = off + x / (1 + s) - x + rng.normal(0, 0.01)
        obs.append(rv.ShiftObservation(k, float(x), float(shift), 0.01, 0.3, 8.0))
    obs.append(rv.ShiftObservation(99, 30.0, 1.2, 0.01, 0.3, 8.0))  # an outlier
    reg = rv.fit_registration(12, obs)
    assert reg.method == "offset+scale"
    assert abs(reg.offset_m - off) < 0.03 and abs(reg.scale_error - s) < 0.002
    assert reg.used == len(obs) - 1
    assert abs(reg.to_this(reg.to_earlier(17.0)) - 17.0) < 1e-9
    early = rv.fit_registration(0, obs[:1])  # one frame: the offset only
    assert early.method == "offset" and early.scale_unc is None
    assert abs(early.offset_m - off) < 0.05


def test_align_closeups_finds_the_translation_and_rejects_another_wall() -> None:
    rng = np.random.default_rng(5)
    big = np.clip(128 + 40 * rng.standard_normal((300, 340)), 0, 255)
    before = big[20:276, 20:276]
    after = big[31:287, 13:269]  # the wall moved 11 px up and 7 px right in the image
    du, dv, score = align_closeups(before, after, size=256)
    assert (du, dv) == (7.0, -11.0) and score > 0.5
    other = np.clip(128 + 40 * rng.standard_normal((256, 256)), 0, 255)
    assert align_closeups(before, other, size=256)[2] < 0.15


def test_age_scene_keeps_ids_and_applies_the_progression() -> None:
    cfg = load_model(scene_path("culvert-110"), SceneConfig)
    aged = age_scene(cfg, months=12, odometry_offset_m=0.4, odometry_scale_error=0.005)
    before = {d.id: d for d in scene_from_config(cfg).defects}
    after = {d.id: d for d in scene_from_config(aged).defects}
    assert "D10" not in after and len(set(after) - set(before)) == 2
    assert after["D08"].width_mm - before["D08"].width_mm == pytest.approx(0.6)
    area = [(d.x_max_m - d.x_min_m) * d.angle_span_rad for d in (before["D11"], after["D11"])]
    assert area[1] / area[0] == pytest.approx(1.54, abs=0.03)
    assert after["D03"] == dataclasses.replace(before["D03"])  # stable
    assert aged.name == cfg.name and aged.texture_seed == 0
    assert aged.robot.odometry_offset_m == 0.4
    assert load_model_roundtrip(aged) == aged


def load_model_roundtrip(cfg: SceneConfig) -> SceneConfig:
    import yaml

    from culvert_vision.config.loader import validate

    return validate(yaml.safe_load(scene_config_yaml(cfg)), SceneConfig, "aged")


def test_sim_base_honours_the_odometry_offset_and_scale() -> None:
    from culvert_vision.config.rig import load_rig
    from culvert_vision.sim.robot import SimWorld, sim_options

    cfg = load_model(scene_path("smoke"), SceneConfig)
    data = cfg.model_dump(mode="json")
    data["robot"].update(odometry_offset_m=0.4, odometry_scale_error=0.005)
    scene = scene_from_config(SceneConfig.model_validate(data))
    base = SimWorld.create(scene, load_rig(None), 0, sim_options(odometry_drift_per_m=0.0)).base()
    assert base.drift(0.0) == pytest.approx(0.4)
    assert 5.0 + base.drift(5.0) == pytest.approx(0.4 + 5.0 / 1.005)


def test_change_rules() -> None:
    grown = classify(
        "cracking", {"width_mm": 0.6, "width_unc_mm": 0.05}, {"width_mm": 1.1, "width_unc_mm": 0.05}
    )
    assert grown[0] == "grown" and grown[1][0]["change"] == pytest.approx(0.5)
    assert (
        classify(
            "cracking",
            {"width_mm": 0.6, "width_unc_mm": 0.05},
            {"width_mm": 0.7, "width_unc_mm": 0.05},
        )[0]
        == "stable"
    )
    assert (
        classify(
            "spalling",
            {"area_m2": 0.10, "area_unc_m2": 0.01},
            {"area_m2": 0.16, "area_unc_m2": 0.01},
        )[0]
        == "grown"
    )
    assert (
        classify(
            "spalling",
            {"area_m2": 0.10, "area_unc_m2": 0.04},
            {"area_m2": 0.16, "area_unc_m2": 0.04},
        )[0]
        == "stable"
    )
    assert (
        classify(
            "efflorescence",
            {"area_m2": 0.2, "area_unc_m2": 0.01},
            {"area_m2": 0.1, "area_unc_m2": 0.01},
        )[0]
        == "shrunk"
    )


# -- end to end on the short smoke culvert -------------------------------------------------------

OPTS = {"vlm": "sim-oracle", "camera_scale": 0.25, "length_m": 7.0}


def _fly(opts: launch.LaunchOptions, run_dir: Path) -> Path:
    runner = launch.start(opts, run_dir.parent, run_dir=run_dir)
    runner.run()
    return run_dir


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from culvert_vision.report import write_report

    out = tmp_path_factory.mktemp("revisit")
    first = _fly(launch.LaunchOptions.of(sim="smoke", seed=0, **OPTS), out / "first")
    write_report(first)
    cfg = load_model(scene_path("smoke"), SceneConfig)
    aged = out / "smoke-aged.yaml"
    aged.write_text(
        scene_config_yaml(
            age_scene(cfg, months=12, odometry_offset_m=0.4, odometry_scale_error=0.005)
        )
    )
    opts = launch.LaunchOptions.of(sim=str(aged), seed=1, revisit=str(first), **OPTS)
    rev = _fly(opts, out / "revisit")
    return {"out": out, "first": first, "aged": aged, "revisit": rev}


@pytest.mark.slow
def test_revisit_registers_and_images_every_known_defect(runs: dict[str, Path]) -> None:
    mission = json.loads((runs["revisit"] / "mission.json").read_text())
    known = mission["config"]["revisit"]["known"]
    assert known
    doc = build_changes(runs["revisit"])
    parse_changes(doc)
    write_changes(runs["revisit"], doc)
    ev = evaluate_changes(runs["revisit"])
    assert ev["offset_error_m"] <= 0.1
    assert ev["revisited"] == ev["known"] == len(known)
    findings = json.loads((runs["revisit"] / "findings.json").read_text())["findings"]
    ids = {f["id"] for f in findings}
    assert {"K-" + k["previous_finding"] for k in known} <= ids
    # the registration came before the first known close-up
    journal = [json.loads(line) for line in (runs["revisit"] / "journal.jsonl").open()]
    types = [e["type"] for e in journal]
    assert types.index("registration") < types.index("capture")
    assert ev["new_true"] and ev["new_found"] == ev["new_true"]
    from culvert_vision.report import write_report

    html = write_report(runs["revisit"]).read_text()
    assert html.index("What changed since") < html.index('id="summary"')


def test_changes_json_is_validated() -> None:
    with pytest.raises(ChangesError, match="status"):
        parse_changes(
            {
                "schema": "culvert-vision/changes/1",
                "mission_id": "m",
                "revisited": {},
                "registration": None,
                "summary": {},
                "entries": [
                    {"previous_finding": "a", "finding": None, "status": "worse", "rule": ""}
                ],
            }
        )


def test_revisit_refuses_another_culvert_another_rig_and_unreadable(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    other = tmp_path / "other.yaml"
    cfg = load_model(scene_path("smoke"), SceneConfig)
    other.write_text(scene_config_yaml(cfg.model_copy(update={"name": "culvert-7"})))
    first = str(runs["first"])
    cases = {
        "inspects 'culvert-7'": launch.LaunchOptions.of(sim=str(other), revisit=first, **OPTS),
        "another rig": launch.LaunchOptions.of(
            sim="smoke", revisit=first, **{**OPTS, "camera_scale": 0.3}
        ),
        "cannot read": launch.LaunchOptions.of(sim="smoke", revisit=str(tmp_path), **OPTS),
    }
    for why, opts in cases.items():
        with pytest.raises(InputError, match=why):
            launch.build_mission(opts, tmp_path / "run")
        assert not (tmp_path / "run").exists()  # refused before anything was written


@pytest.mark.slow
def test_resumed_revisit_ends_with_the_same_change_calls(runs: dict[str, Path]) -> None:
    opts = launch.LaunchOptions.of(
        sim=str(runs["aged"]), seed=1, revisit=str(runs["first"]), sim_faults={"camera2": 2}, **OPTS
    )
    d = _fly(opts, runs["out"] / "interrupted")
    assert json.loads((d / "findings.json").read_text())["summary"]["status"] == "interrupted"
    runner = launch.resume(d)
    runner.run()
    assert runner.state.phase == "done"

    def calls(p: Path) -> list[tuple[str, str]]:
        entries = build_changes(p)["entries"]
        return sorted((e["previous_finding"] or e["finding"], e["status"]) for e in entries)

    assert calls(d) == calls(runs["revisit"])
    assert not math.isnan(evaluate_changes(runs["revisit"])["offset_found_m"])


@pytest.mark.slow
def test_revisit_from_the_archive_knows_the_open_tracks(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    pytest.importorskip("sqlalchemy")
    from culvert_vision.app.revisit import load_revisit_plan
    from culvert_vision.archive.culverts import add_culvert, parse_spec
    from culvert_vision.archive.db import init_archive
    from culvert_vision.archive.importer import import_run
    from culvert_vision.archive.revisit import revisit_source
    from culvert_vision.runfolder import rig_of_run

    db = f"sqlite:///{tmp_path / 'archive.db'}"
    arch = init_archive(db, tmp_path / "store")
    with arch.session() as s:
        add_culvert(s, parse_spec({"id": "smoke", "scene": "smoke"}))
        import_run(s, arch.store_root, runs["first"], "smoke")
    arch.dispose()
    folder, tracks, label = revisit_source(db, "smoke", tmp_path / "out")
    assert "smoke" in label and tracks
    rig, _ = rig_of_run(runs["first"])
    plan = load_revisit_plan(folder, rig, "smoke", tracks=tracks, label=label)
    assert plan.known and all(k.track in tracks.values() for k in plan.known)
    assert {k.previous_finding for k in plan.known} <= set(tracks)
    from culvert_vision.archive.errors import ArchiveError

    with pytest.raises(ArchiveError, match="no inspection"):
        revisit_source(db, "culvert-9", tmp_path / "out")


def test_sim_age_cli_writes_an_aged_scene_and_never_overwrites(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from culvert_vision.cli.main import build_app
    from culvert_vision.sim.scene import load_scene

    out = tmp_path / "aged.yaml"
    args = ["sim", "age", "smoke", "--months", "6", "--seed", "2", "--out", str(out)]
    args += ["--odometry-offset", "0.25"]
    res = CliRunner().invoke(build_app(), args)
    assert res.exit_code == 0, res.output
    aged, base = load_scene(out), load_scene("smoke")
    assert {d.id for d in base.defects} - {d.id for d in aged.defects}  # one repaired
    assert aged.config.robot.odometry_offset_m == 0.25 and aged.name == base.name
    again = CliRunner().invoke(build_app(), args)
    assert again.exit_code == 2 and "exists" in again.output


# -- the paced agenda (pure) ---------------------------------------------------------------------

PACE = rv.Pace(speed_m_s=0.3, stop_s=6.5)


def _agenda_state(
    known_x: list[float],
    new_x: dict[int, list[float]],
    *,
    length_m: float = 15.0,
    pace: rv.Pace | None = PACE,
    planned: int | None = None,
) -> MissionState:
    """A revisit mid-flight, every frame taken and registered and every known close-up taken
    and found: known stops at ``known_x``, waypoint k's plan with new stops at ``new_x[k]``
    (plans of waypoints >= ``planned`` still missing)."""
    plan = rv.RevisitPlan("earlier", "m0", "", "c", (), pace=pace)
    cfg = MissionConfig(length_m=length_m, exit="far", revisit=plan)
    n = len(cfg.waypoints_m)
    known = {}
    for i, x in enumerate(sorted(known_x)):
        k = max(j for j in range(n) if cfg.waypoints_m[j] <= x)
        known[f"K-{i}"] = StopRecord(f"K-{i}-S", k, x, 0.0, 0.0, (f"K-{i}",))
    plans = {
        k: PlanRecord(
            k, (), tuple(StopRecord(f"W{k}-S{i}", k, x, 0.0, 0.0, (f"W{k}-R{i}",))
                         for i, x in enumerate(sorted(new_x.get(k, []))))
        )
        for k in range(n)
        if planned is None or k < planned
    }  # fmt: skip
    done: Any = object()  # the agenda only asks whether a frame or a close-up exists
    stop_ids = [s.id for s in known.values()] + [s.id for p in plans.values() for s in p.stops]
    return dataclasses.replace(
        initial_state(cfg),
        frames=dict.fromkeys(range(n), done),
        registrations=dict.fromkeys(range(n), rv.IDENTITY),
        known_stops=known,
        known_checks={
            rid: (rv.KnownCheck(rid, s.id, True, (0.0, 0.0), 1.0),) for rid, s in known.items()
        },
        captures=dict.fromkeys(stop_ids, done),
        plans=plans,
    )


def _route_m(items: list[Any]) -> float:
    """The robot's walk through the agenda's frames (5 m apart), stops and exit."""
    at = {"frame": lambda k: 5.0 * k, "stop": lambda s: s.x_m, "exit": float}
    xs = [0.0] + [float(at[kind](v)) for kind, v in items]
    return float(sum(abs(b - a) for a, b in itertools.pairwise(xs)))


def test_paced_agenda_takes_a_new_stop_on_the_way_not_after_the_known_ones_past_it() -> None:
    # Stretch 0 is dense with known defects: waypoint 0's plan is forecast to be in by the
    # time the robot leaves frame 1, so its new stop at 6.0 m is taken on the way to the
    # known one at 8.0 m; the lag-only agenda takes it after, walking back 2 m and on again.
    known, new = [1.0, 2.0, 3.0, 4.0, 8.0], {0: [6.0]}
    paced = robot_agenda(_agenda_state(known, new))
    old = robot_agenda(_agenda_state(known, new, pace=None))
    xs = [v.x_m for kind, v in paced if kind == "stop"]
    assert xs == sorted(xs)
    assert [v.x_m for kind, v in old if kind == "stop"][4:6] == [8.0, 6.0]
    assert _route_m(paced) < _route_m(old) - 3.9


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(0.5, 19.5), max_size=6),
    st.dictionaries(st.integers(0, 3), st.lists(st.floats(1.0, 6.0), max_size=3), max_size=4),
    st.integers(0, 4),
)
def test_paced_agenda_is_stable_and_visits_every_stop_once(
    known: list[float], new_rel: dict[int, list[float]], planned: int
) -> None:
    new = {k: [5.0 * k + d for d in ds] for k, ds in new_rel.items()}
    full = robot_agenda(_agenda_state(known, new, length_m=20.0))
    part = robot_agenda(_agenda_state(known, new, length_m=20.0, planned=planned))
    # What is laid out before a missing plan does not change once it is in: the robot never
    # finds that what it did was out of order.
    if part[-1][0] == "wait":
        part = part[:-1]
    assert full[: len(part)] == part
    stops = [v.id for kind, v in full if kind == "stop"]
    assert sorted(stops) == sorted(
        [f"K-{i}-S" for i in range(len(known))]
        + [f"W{k}-S{i}" for k, ds in new.items() for i in range(len(ds))]
    )
    assert [v for kind, v in full if kind == "frame"] == [0, 1, 2, 3]
    assert full[-1] == ("exit", 20.0)
