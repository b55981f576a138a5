"""``culvert-vision inspect`` (a mission, new, resumed or replayed) and ``culvert-vision demo``."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.markup import escape

from culvert_vision.cli.common import (
    AssessmentPromptOption,
    BaseUrlOption,
    CrackModelOption,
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
from culvert_vision.errors import EXIT_INTERRUPTED, InputError

if TYPE_CHECKING:
    from culvert_vision.app.launch import LaunchOptions
    from culvert_vision.mission.runner import MissionRunner


def field_time_line(s: dict[str, Any]) -> str:
    """The summary's field time, portal to portal, beside its floor (older runs: none)."""
    field, floor = s.get("field_time_s"), s.get("floor_s")
    if not isinstance(field, int | float):
        return "simulated field time not recorded"
    out = f"simulated field time {_fmt_time(field)} ({field / 60:.1f} min) portal to portal"
    if s.get("exit"):
        out += f" ({s['exit']} exit)"
    if isinstance(floor, int | float) and floor > 0:
        out += f", floor {floor / 60:.1f} min ({field / floor:.2f}x)"
    return out


def _fmt_time(s: float) -> str:
    m, sec = divmod(max(s, 0.0), 60)
    h, m = divmod(m, 60)
    return f"{int(h)}:{int(m):02d}:{sec:04.1f}" if h else f"{int(m)}:{sec:04.1f}"


class _Progress:
    """A rich live line: waypoint k of n, ROIs, close-ups, simulated and wall time."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._live: Any = None
        self._last = 0.0

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.live import Live

            self._live = Live(
                "starting...", console=console(), refresh_per_second=8, transient=True
            )
            self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)

    def __call__(self, runner: MissionRunner) -> None:
        if self._live is None:
            return
        now = time.monotonic()
        if now - self._last < 0.1 and not runner.finished:
            return
        self._last = now
        self._live.update(_status_line(runner))


def _status_line(runner: MissionRunner) -> str:
    st = runner.state
    n = st.n_waypoints
    k = len(st.frames)
    stops = sum(len(p.stops) for p in st.plans.values())
    busy = ", ".join(sorted(st.in_flight)) or "-"
    return (
        f"[bold]waypoint {k} of {n}[/]  "
        f"ROIs {len(st.primary_rois())} (+{len(st.merged_into)} merged)  "
        f"close-ups {len(st.captures)}/{stops}  assessed {len(st.assessments)}  "
        f"sim {_fmt_time(runner.now())}  wall {runner.wall_time_s:.1f} s  [dim]{busy}[/]"
    )


def _summary(runner: MissionRunner) -> None:
    import json

    from rich.table import Table

    c = console()
    from culvert_vision.runfolder import RunLayout

    path = RunLayout(runner.run_dir).findings_json
    doc = json.loads(path.read_text()) if path.exists() else None
    if doc is not None:
        t = Table(title=f"findings ({len(doc['findings'])})", show_lines=False, expand=True)
        for col in ("id", "x (m)", "clock", "label", "close-ups"):
            t.add_column(col, no_wrap=True, min_width=len(col))
        t.add_column("rationale / why not", overflow="ellipsis", no_wrap=True, ratio=1)
        for f in doc["findings"]:
            why = f["rationale"]
            if not f["closeups"]:
                why = next(
                    (
                        w
                        for w in f["warnings"]
                        if w.startswith(("viewpoint infeasible", "not placed"))
                    ),
                    f["warnings"][-1] if f["warnings"] else why,
                )
            t.add_row(
                f["id"] + (f" (+{len(f['merged_from'])})" if f["merged_from"] else ""),
                "-" if f["x_m"] is None else f"{f['x_m']:.2f}",
                f["clock_label"] or "-",
                f["label"] or "-",
                str(len(f["closeups"])),
                why[:70],
            )
        c.print(t)
        s = doc["summary"]
        c.print(
            f"[bold]{s['status']}[/]: {s['waypoints']} of {s['waypoints_planned']} waypoints, "
            f"{s['length_covered_m']:.1f} m covered, {s['closeups']} close-ups, "
            f"{s['assessed']} assessed, {s['merged']} re-sightings merged"
        )
        c.print(
            field_time_line(s)
            + f", findings at {_fmt_time(s['sim_time_s'])} ({s['sim_time_s'] / 60:.1f} min), "
            f"wall time {s['wall_time_s']:.1f} s"
            + ("" if s.get("pipeline", True) else " [dim](no pipelining)[/]")
        )
        for w in s.get("warnings", [])[:8]:
            c.print(f"[yellow]warning:[/] {escape(str(w))}")
        if s["status"] != "completed":
            c.print(f"continue it with: culvert-vision inspect --resume {runner.run_dir}")
    c.print(f"run folder: [bold]{runner.run_dir}[/]")


def _parse_faults(specs: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for s in specs:
        dev, _, n = s.partition(":")
        if not dev or not n.isdigit():
            raise InputError(f"--sim-fault takes DEVICE:CALL (e.g. camera2:3), got {s!r}")
        out[dev] = int(n)
    return out


def run_mission(runner: MissionRunner, *, progress: bool = True) -> MissionRunner:
    with _Progress(progress) as p:
        runner.on_progress = p
        runner.run()
    return runner


# inspect's options: defined here so that the command's signature reads as a list
_SIM_OPTION = typer.Option(
    "smoke", "--sim", help="Simulated scene (smoke, culvert-110, or a YAML)."
)
_PROMPT_OPTION = typer.Option(
    None,
    "--prompt",
    "--proposal-prompt",
    help="Proposal prompt: a versioned prompt name (proposal-v1, proposal-paper) or YAML.",
)
_BOX_FORMAT_OPTION = typer.Option(None, "--box-format", help="Box format the model answers in.")
_MISS_RATE_OPTION = typer.Option(
    0.0, "--oracle-miss-rate", help="sim-oracle: chance to miss a visible defect."
)
_FALSE_ALARM_RATE_OPTION = typer.Option(
    0.0, "--oracle-false-alarm-rate", help="sim-oracle: false alarms per frame."
)
_JITTER_OPTION = typer.Option(
    0.0, "--oracle-jitter", help="sim-oracle: box jitter (fraction of the box)."
)
_LATENCY_OPTION = typer.Option(
    None, "--oracle-latency", help="sim-oracle: modelled latency per call (s)."
)
_SPACING_OPTION = typer.Option(
    None,
    "--waypoint-spacing",
    help="Metres between waypoints (default: 2.5 with the offline proposer, else 5).",
)
_LENGTH_OPTION = typer.Option(
    None, "--length", help="Metres to inspect (default: the scene's length)."
)
_NO_PIPELINE_OPTION = typer.Option(
    False, "--no-pipeline", help="The paper's loop: wait for each answer."
)
_NEXT_FRAME_OPTION = typer.Option(
    "auto",
    "--next-frame",
    help="Pipelined: 'peek' walks ahead to the next waypoint for its frame and back; "
    "'auto' peeks when answers are slow; "
    "'sweep' takes several frames, then one pass; "
    "'on-the-way' takes it in passing, --lookahead m early.",
)
_SWEEP_OPTION = typer.Option(
    2, "--sweep-waypoints", help="With --next-frame sweep: waypoints per pass."
)
_LOOKAHEAD_OPTION = typer.Option(
    0.0,
    "--lookahead",
    help="Capture the next frame this many metres before its waypoint (pipelined).",
)
_NO_MERGE_STOPS_OPTION = typer.Option(
    False, "--no-merge-stops", help="One close-up per ROI, even where one frames several."
)
_EXIT_PORTAL_OPTION = typer.Option(
    None,
    "--exit",
    help="Where the robot leaves: 'far' (the far portal) or 'entrance' (survey out, "
    "inspect back); default: the culvert config's, else far.",
)
_MAX_INFLIGHT_OPTION = typer.Option(
    4, "--max-inflight", min=1, help="VLM calls in flight at once (proposals, assessments)."
)
_VLM_RATE_LIMIT_OPTION = typer.Option(
    None,
    "--vlm-rate-limit",
    help="The VLM backend's rate limit, calls per minute (HTTP 429s also back off).",
)
_STOP_FOR_FRAMES_OPTION = typer.Option(
    False,
    "--stop-for-frames",
    help="Stop for every camera-1 frame even where the rig's motion check allows one "
    "taken on the move.",
)
_CAMERA_SCALE_OPTION = typer.Option(
    1.0, "--camera-scale", help="Scale both cameras' resolution (fast tests)."
)
_SIM_FAULT_OPTION = typer.Option(
    [], "--sim-fault", help="Inject a hardware fault: DEVICE:CALL (tests)."
)
_RESUME_OPTION = typer.Option(None, "--resume", help="Continue the interrupted mission in RUN_DIR.")
_REPLAY_OPTION = typer.Option(
    None, "--replay", help="Re-run RUN_DIR's decisions from its recorded answers."
)
_NO_REPORT_OPTION = typer.Option(False, "--no-report", help="Do not write report.html at the end.")
_REVISIT_OPTION = typer.Option(
    None,
    "--revisit",
    help="Revisit RUN_DIR's known defects (an earlier run of this culvert, same rig): "
    "their close-ups first, change measured, new ones still looked for.",
)
_REVISIT_ARCHIVE_OPTION = typer.Option(
    False,
    "--revisit-archive",
    help="Revisit the open tracks of --culvert's latest inspection in the archive (--db).",
)


def inspect_cmd(
    sim: str | None = _SIM_OPTION,
    vlm: str = VlmOption,
    model: str | None = ModelOption,
    base_url: str | None = BaseUrlOption,
    prompt: str | None = _PROMPT_OPTION,
    assessment_prompt: str | None = AssessmentPromptOption,
    box_format: str | None = _BOX_FORMAT_OPTION,
    miss_rate: float = _MISS_RATE_OPTION,
    false_alarm_rate: float = _FALSE_ALARM_RATE_OPTION,
    jitter: float = _JITTER_OPTION,
    latency: float | None = _LATENCY_OPTION,
    spacing: float | None = _SPACING_OPTION,
    length: float | None = _LENGTH_OPTION,
    seed: int = typer.Option(0, "--seed"),
    out: Path = OutOption,
    rig: Path | None = RigOption,
    robot: Path | None = RobotOption,
    no_pipeline: bool = _NO_PIPELINE_OPTION,
    next_frame: str = _NEXT_FRAME_OPTION,
    sweep: int = _SWEEP_OPTION,
    lookahead: float = _LOOKAHEAD_OPTION,
    no_merge_stops: bool = _NO_MERGE_STOPS_OPTION,
    exit_portal: str | None = _EXIT_PORTAL_OPTION,
    max_inflight: int = _MAX_INFLIGHT_OPTION,
    vlm_rate_limit: float | None = _VLM_RATE_LIMIT_OPTION,
    stop_for_frames: bool = _STOP_FOR_FRAMES_OPTION,
    camera_scale: float = _CAMERA_SCALE_OPTION,
    sim_fault: list[str] = _SIM_FAULT_OPTION,
    resume: Path | None = _RESUME_OPTION,
    replay: Path | None = _REPLAY_OPTION,
    quiet: bool = typer.Option(False, "--quiet", help="No live progress line."),
    no_report: bool = _NO_REPORT_OPTION,
    revisit: Path | None = _REVISIT_OPTION,
    revisit_archive: bool = _REVISIT_ARCHIVE_OPTION,
    culvert: str | None = typer.Option(None, "--culvert", help="Archive culvert id."),
    db: str | None = typer.Option(None, "--db", help="Archive database URL (see archive)."),
    crack_model: str | None = CrackModelOption,
) -> None:
    """Run an inspection mission: see, decide, move, re-image, report (paper III)."""
    from culvert_vision.app import launch
    from culvert_vision.condition.crackmodel import crack_segmenter

    with user_errors():
        crack_segmenter(crack_model)  # a bad model file fails now, not after the mission

    tracks, source = None, ""
    if revisit_archive:
        revisit, tracks, source = _archive_source(revisit, culvert, db, out)
    with user_errors():  # each option is checked as it is made
        opts = launch.LaunchOptions(
            robot=launch.RobotOptions(
                scene=sim, profile=path_str(robot), rig=path_str(rig), camera_scale=camera_scale
            ),
            vlm=launch.VlmOptions(
                **vlm_launch(vlm, model, base_url, prompt, assessment_prompt),
                box_format=box_format,
                oracle_miss_rate=miss_rate,
                oracle_false_alarm_rate=false_alarm_rate,
                oracle_jitter=jitter,
                oracle_latency_s=latency,
                max_in_flight=max_inflight,
                rate_limit_per_min=vlm_rate_limit,
            ),
            mission=launch.MissionOptions(
                waypoint_spacing_m=spacing,
                length_m=length,
                seed=seed,
                pipeline=not no_pipeline,
                lookahead_m=lookahead,
                next_frame=next_frame,
                sweep_waypoints=sweep,
                merge_stops=not no_merge_stops,
                exit=exit_portal,
                frames_on_the_move=False if stop_for_frames else None,
                revisit=path_str(revisit),
                revisit_tracks=tracks,
                revisit_label=source,
            ),
        )
    with user_errors(FileExistsError):
        runner = _open_runner(opts, sim_fault, out, resume=resume, replay=replay)
    fly(runner, progress=not quiet, report=not no_report, crack_model=crack_model)


def _archive_source(
    revisit: Path | None, culvert: str | None, db: str | None, out: Path
) -> tuple[Path, dict[str, str], str]:
    """The archived inspection to revisit, written out under OUT/.revisit-archive/."""
    if revisit is not None:
        raise InputError("use either --revisit RUN_DIR or --revisit-archive, not both")
    if not culvert:
        raise InputError("--revisit-archive needs --culvert ID (the archive's culvert id)")
    from culvert_vision.archive.errors import ArchiveError
    from culvert_vision.archive.revisit import revisit_source

    with user_errors(ArchiveError):
        folder, tracks, label = revisit_source(db, culvert, out / ".revisit-archive")
    console().print(f"revisiting {label}: {len(tracks)} open tracks")
    return folder, tracks, label


def _open_runner(
    opts: LaunchOptions,
    sim_fault: list[str],
    out: Path,
    *,
    resume: Path | None,
    replay: Path | None,
) -> MissionRunner:
    """A new, resumed or replayed mission, set up and past its pre-flight."""
    from culvert_vision.app import launch

    if resume is not None and replay is not None:
        raise InputError("use either --resume or --replay, not both")
    if resume is not None:
        runner = launch.resume(resume, robot=opts.robot.profile)  # --robot: a corrected profile
        console().print(
            f"resuming {resume}: {len(runner.state.frames)} frames, "
            f"{len(runner.state.captures)} close-ups already done"
        )
        return runner
    if replay is not None:
        console().print(f"replaying the recorded answers of {replay}")
        return launch.replay(replay, out)
    return launch.start(opts.replace(sim_faults=_parse_faults(sim_fault)), out)


def fly(
    runner: MissionRunner, *, progress: bool, report: bool, crack_model: str | None = None
) -> None:
    """Run the mission, print its summary, write the report; exit 3 if it did not finish."""
    run_mission(runner, progress=progress)
    _summary(runner)
    if runner.state.phase != "done":
        raise typer.Exit(EXIT_INTERRUPTED)
    if runner.config.revisit is not None:
        _write_changes(runner)
    if report:
        _write_report(runner, crack_model)


def demo_cmd(
    out: Path = OutOption,
    quiet: bool = typer.Option(False, "--quiet", help="No live progress line."),
    vlm: str = VlmOption,
    model: str | None = ModelOption,
    base_url: str | None = BaseUrlOption,
    proposal_prompt: str | None = ProposalPromptOption,
    assessment_prompt: str | None = AssessmentPromptOption,
) -> None:
    """A full simulated mission in the 66 m culvert-110 with the default (offline)
    proposer, then its report."""
    from culvert_vision.app import launch

    with user_errors():
        opts = launch.LaunchOptions(
            robot=launch.RobotOptions(scene="culvert-110"),
            vlm=launch.VlmOptions(
                **vlm_launch(vlm, model, base_url, proposal_prompt, assessment_prompt)
            ),
        )
        runner = launch.start(opts, out)
    fly(runner, progress=not quiet, report=True)


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("inspect")(inspect_cmd)
    app.command("demo")(demo_cmd)


def _write_changes(runner: MissionRunner) -> None:
    """changes.json of a revisit, and its summary line."""
    from culvert_vision.report.changes import build_changes
    from culvert_vision.runfolder.changes import write_changes

    doc = build_changes(runner.run_dir)
    write_changes(runner.run_dir, doc)
    reg = doc["registration"] or {}
    counts = ", ".join(f"{n} {s}" for s, n in sorted(doc["summary"].items()))
    unc = reg.get("offset_unc_m")
    console().print(
        f"changes since {doc['revisited']['date']}: {counts}; odometry offset "
        f"{reg.get('offset_m', 0.0):+.3f} m"
        + (f" +- {unc:.3f}" if unc is not None else " (unregistered)")
        + f", scale error {100 * reg.get('scale_error', 0.0):+.2f} %"
    )


def _write_report(runner: MissionRunner, crack_model: str | None = None) -> None:
    from culvert_vision.report import write_report

    with user_errors():
        path = write_report(runner.run_dir, crack_model=crack_model)
    console().print(f"report: [bold]{path}[/]")
