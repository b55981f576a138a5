"""CLI commands of the report area: report, evaluate, review-sheet, review-score, findings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
from rich.markup import escape

from culvert_vision.cli.common import (
    CrackModelOption,
    console,
    print_json,
    print_warning,
    user_errors,
    warn_if_damaged,
)
from culvert_vision.config.inputs import check_output_file


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def _num(v: float | None, nd: int = 2) -> str:
    return "–" if v is None else f"{v:.{nd}f}"


def report_cmd(
    run_dir: Path = typer.Argument(..., help="run folder (runs/<mission-id>/)"),
    pdf: bool = typer.Option(
        False, "--pdf", help="also print report.pdf, the print layout (needs chromium)"
    ),
    paper: str = typer.Option(
        "letter", "--paper", help="report.pdf's paper: letter or a4", case_sensitive=False
    ),
    condition_config: str | None = typer.Option(
        None, "--condition-config", help="condition codes/thresholds: a shipped name or YAML"
    ),
    culvert: Path | None = typer.Option(
        None, "--culvert", help="culvert description (scene-style YAML: sections, site)"
    ),
    crack_model: str | None = CrackModelOption,
) -> None:
    """Write the run's self-contained report.html (and findings.csv, optionally a PDF), with
    condition states, codes and the suggested rating (condition.json, condition_elements.csv,
    findings.geojson)."""
    import warnings

    from culvert_vision.condition.crackmodel import crack_segmenter
    from culvert_vision.errors import UserError
    from culvert_vision.report.findings import FindingsError
    from culvert_vision.report.printing import PAPERS
    from culvert_vision.report.render import write_report

    paper = paper.lower()
    warn_if_damaged(run_dir)
    with user_errors(FindingsError), warnings.catch_warnings(record=True) as caught:
        if paper not in PAPERS:
            raise UserError(f"--paper {paper!r}: choose one of {', '.join(PAPERS)}")
        warnings.simplefilter("always")
        crack_segmenter(crack_model)  # a bad model file is named first, whatever the run
        path = write_report(
            run_dir,
            pdf=pdf,
            paper=paper,
            condition_config=condition_config,
            culvert=culvert,
            warn=print_warning,
            crack_model=crack_model,
        )
    c = console()
    c.print(f"report: {path}")
    c.print(f"findings table: {path.with_name('findings.csv')}")
    pdf_path = path.with_suffix(".pdf")
    if pdf and pdf_path.is_file() and pdf_path.stat().st_mtime >= path.stat().st_mtime:
        c.print(f"pdf: {pdf_path} ({paper})")
    for w in caught:
        c.print(f"[yellow]{escape(str(w.message))}[/]")


def evaluate_cmd(
    run_dir: Path = typer.Argument(..., help="simulator run folder with truth.json"),
    as_json: bool = typer.Option(False, "--json", help="print every figure as JSON"),
) -> None:
    """Score a simulator run against its ground truth (truth.json).

    Recall, precision, per kind, localisation error, assessment accuracy, close-up quality.
    """
    from culvert_vision.report.evaluation import EvaluationError, evaluate_run
    from culvert_vision.report.findings import FindingsError

    warn_if_damaged(run_dir)
    with user_errors(FindingsError, EvaluationError):
        ev = evaluate_run(run_dir)
    if (Path(run_dir) / "changes.json").is_file():  # a revisit: its change calls too
        from culvert_vision.report.changes import evaluate_changes

        with user_errors(ValueError, KeyError, OSError):
            ev["changes"] = evaluate_changes(run_dir)
    if as_json:
        print_json(ev)
        return
    from rich.table import Table

    c = console()
    c.print(f"[bold]{ev.get('scene')}[/] · mission {ev.get('mission_id')}")
    c.print(
        f"recall {_pct(ev['recall'])} ({ev['detected']}/{ev['defects']} defects) · "
        f"precision {_pct(ev['precision'])} "
        f"({ev['true_positives']}/{ev['proposals']} proposals) · "
        f"false alarms {ev['false_alarms']}"
    )
    loc = ev["localisation_error_m"]
    c.print(
        f"localisation error: median {_num(loc['median'])} m, "
        f"max {_num(loc['max'])} m (n = {loc['n']})"
    )
    a = ev["assessment"]
    c.print(
        f"assessment accuracy {_pct(a['accuracy'])} (on defects {_pct(a['on_defects'])}, "
        f"on false alarms {_pct(a['on_false_alarms'])}, unassessed {a['unassessed']})"
    )
    q = ev.get("closeup_quality")
    if q:
        c.print(
            f"close-ups: ROI in frame {_pct(q['roi_in_frame']['mean'])} (mean), range "
            f"{_num(q['range_m']['median'])} m, "
            f"obliquity {_num(q['obliquity_deg']['median'], 1)}° "
            f"(medians), {_num(q['gsd_mm_px']['median'], 2)} mm/px"
        )
    t = Table("kind", "defects", "detected", "recall", "proposals", "precision")
    for k, v in ev["per_kind"].items():
        t.add_row(
            k,
            str(v["defects"]),
            str(v["detected"]),
            _pct(v["recall"]),
            str(v["proposals"]),
            _pct(v["precision"]),
        )
    c.print(t)
    if ev["missed_defects"]:
        c.print(f"missed: {', '.join(ev['missed_defects'])}")
    from culvert_vision.condition.evaluate import evaluation_text

    cond = ev.get("condition") or {}
    for line in evaluation_text(cond) if "defects" in cond else [str(cond.get("error", ""))]:
        c.print(line, markup=False, highlight=False, soft_wrap=True)
    if "changes" in ev:
        _print_changes(ev["changes"])


def _print_changes(ch: dict[str, Any]) -> None:
    """The revisit's change calls against the aged truth."""
    c = console()
    err = ch["offset_error_m"]
    c.print(
        f"revisit: change calls {ch['calls_right']}/{ch['known']} right, "
        f"{ch['revisited']}/{ch['known']} revisited; odometry offset found "
        f"{_num(ch['offset_found_m'])} m (true {_num(ch['offset_true_m'])}, error {_num(err)})"
        f"; new defects found {len(ch['new_found'])}/{len(ch['new_true'])}"
    )
    for r in ch["rows"]:
        mark = "ok" if r["right"] else "WRONG"
        c.print(f"  {r['previous_finding']} ({r['truth']}): {r['call']} (true {r['true']}) {mark}")
    for w in ch["widening"]:
        c.print(
            f"  widening {w['truth']}: {w['widening_measured_mm']:+.2f} mm measured, "
            f"{w['widening_true_mm']:+.2f} mm true"
        )


def review_sheet_cmd(
    run_dir: Path = typer.Argument(..., help="run folder"),
    out: Path = typer.Option(Path("review-sheet.csv"), "--out", help="CSV sheet to write"),
    html: Path | None = typer.Option(None, "--html", help="also write an HTML form that saves CSV"),
    reviewer: str = typer.Option("", "--reviewer", help="pre-fill the reviewer column"),
    group: str = typer.Option("", "--group", help="pre-fill the group column (e.g. NAE, SME)"),
) -> None:
    """Write a blank review sheet (CSV, optionally an HTML form) for reviewers.

    Per ROI: agreement with the reasoning; per scene: were significant defects missed; per
    description: a 1-3 score. Score the filled-in sheets with review-score.
    """
    from culvert_vision.report.findings import FindingsError
    from culvert_vision.report.review import write_review_sheet
    from culvert_vision.report.review_form import write_review_form
    from culvert_vision.runfolder import read_run

    with user_errors(FindingsError):
        run = read_run(run_dir)
        write_review_sheet(run.findings, out, reviewer=reviewer, group=group)
        if html is not None:
            write_review_form(run, html)
    c = console()
    c.print(f"review sheet: {out}")
    if html is not None:
        c.print(f"review form: {html}")


def review_score_cmd(
    sheets: list[Path] = typer.Argument(
        ..., help="filled-in review sheets (CSV), one per reviewer"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the scores as JSON"),
    group: str | None = typer.Option(None, "--group", help="group for sheets without one"),
) -> None:
    """RAR, CC and DDS per scene, per reviewer group and overall (the paper's Table I)."""
    from rich.table import Table

    from culvert_vision.report.review import ReviewSheetError, score_sheets

    with user_errors(ReviewSheetError):
        res = score_sheets(sheets, group=group)
    if as_json:
        print_json(res)
        return
    c = console()
    t = Table("group", "scene", "RAR", "CC", "DDS")
    for s in res["per_scene"]:
        t.add_row(s["group"], s["scene"], _num(s["rar"], 3), _num(s["cc"], 3), _num(s["dds"], 3))
    c.print(t)
    g = Table("group", "scenes", "mean RAR", "mean CC", "mean DDS (1-3)")
    for name, v in res["per_group"].items():
        g.add_row(name, str(v["scenes"]), _pct(v["rar"]), _pct(v["cc"]), _num(v["dds"], 3))
    o = res["overall"]
    g.add_row("overall", "", _pct(o["rar"]), _pct(o["cc"]), _num(o["dds"], 3))
    c.print(g)
    if res["unanswered"]:
        c.print(f"[yellow]{res['unanswered']} question(s) unanswered, left out of the scores[/]")


def schema_cmd(out: Path | None = typer.Option(None, "--out", help="write to a file")) -> None:
    """Print the JSON schema of findings.json."""
    from culvert_vision.report.findings import findings_schema

    text = json.dumps(findings_schema(), indent=2) + "\n"
    if out is None:
        typer.echo(text, nl=False)
        return
    with user_errors():
        check_output_file(out, "--out")
    out.write_text(text, encoding="utf-8")


def validate_cmd(
    run_dir: Path = typer.Argument(..., help="run folder or findings.json"),
) -> None:
    """Check a run's findings.json against the contract; exit 2 with every problem if not."""
    from culvert_vision.report.findings import FindingsError, load_findings

    with user_errors(FindingsError):
        ff = load_findings(run_dir)
    console().print(f"ok: {len(ff.findings)} finding(s), status {ff.summary.status}")


def csv_cmd(
    run_dir: Path = typer.Argument(..., help="run folder"),
    out: Path | None = typer.Option(None, "--out", help="default: RUN_DIR/findings.csv"),
) -> None:
    """Export the findings as CSV for spreadsheets."""
    from culvert_vision.report.findings import FindingsError, load_findings, write_findings_csv

    with user_errors(FindingsError):
        ff = load_findings(run_dir)
        if out is not None:
            check_output_file(out, "--out")
        path = write_findings_csv(
            sorted(ff.findings, key=lambda f: f.sort_key),
            out or Path(run_dir) / "findings.csv",
        )
    console().print(f"findings table: {path}")


def history_cmd(
    run_dirs: list[Path] = typer.Argument(
        ..., help="two or more run folders of one culvert (sorted by mission start time)"
    ),
    as_json: bool = typer.Option(False, "--json", help="print tracks, offsets, counts as JSON"),
    out: Path | None = typer.Option(None, "--out", help="write a self-contained HTML page"),
    as_given: bool = typer.Option(
        False, "--as-given", help="keep the order given instead of sorting by start time"
    ),
    max_offset: float = typer.Option(
        2.0, "--max-offset", help="largest odometry offset between runs searched (m)"
    ),
    growth: float = typer.Option(
        2.0,
        "--growth",
        help="area or extent factor above which a defect is 'grown' (below 1/x: shrunk)",
    ),
    coverage: float = typer.Option(
        0.5, "--coverage", help="share of a patch a later image must cover to call it resolved"
    ),
    any_culvert: bool = typer.Option(
        False, "--any-culvert", help="compare runs even if they name different scenes"
    ),
    no_offset: bool = typer.Option(
        False, "--no-offset", help="take each run's x as recorded (no offset estimated)"
    ),
    no_images: bool = typer.Option(
        False, "--no-images", help="HTML without close-up thumbnails (smaller file)"
    ),
) -> None:
    """Track defects across repeat inspections of one culvert.

    Findings are matched by wall-patch overlap once each run's odometry offset is removed.
    Per run: new, persisting, grown, shrunk, resolved (imaged, not found), not revisited.
    Label changes are listed.
    """
    from culvert_vision.report.findings import FindingsError
    from culvert_vision.report.history import HistoryConfig
    from culvert_vision.report.history_html import write_history_html
    from culvert_vision.report.history_io import history_of_runs

    warn_if_damaged(*run_dirs)
    with user_errors(FindingsError):
        cfg = HistoryConfig(
            max_offset_m=max_offset,
            growth_ratio=growth,
            coverage_min=coverage,
            estimate_offsets=not no_offset,
        )
        h = history_of_runs(run_dirs, cfg, reorder=not as_given, any_culvert=any_culvert)
        if out is not None:
            write_history_html(h, out, images=not no_images)
    d = h.to_json()
    if as_json:
        print_json(d)
        return
    from rich.table import Table

    c = console()
    for r in d["runs"]:
        o = r["offset"]
        c.print(
            f"run {r['index'] + 1}: {escape(r['mission_id'])} · {r['findings']} finding(s) · "
            f"x offset {o['offset_m']:+.3f} m ({escape(o['method'])})"
        )
    t = Table("track", "x (m)", "clock", "kind", *[f"run {k + 1}" for k in range(len(d["runs"]))])
    for tr in d["tracks"]:
        cells = {e["run"]: e["status"].replace("_", " ") for e in tr["entries"]}
        t.add_row(
            tr["id"],
            _num(tr["x_ref_m"]),
            escape(str(tr["clock_label"] or "")),
            escape(str(tr["kind"] or "")),
            *[cells.get(k, "") for k in range(len(d["runs"]))],
        )
    c.print(t)
    last = d["counts"]["latest"]
    c.print(", ".join(f"{n} {s.replace('_', ' ')}" for s, n in last.items() if n) or "no tracks")
    for tr in d["tracks"]:
        for ch in tr["label_changes"]:
            c.print(
                f"{tr['id']}: label {escape(str(ch['from']))} -> {escape(str(ch['to']))} "
                f"in run {ch['run'] + 1}"
            )
    for n in d["notes"]:
        c.print(f"[yellow]{escape(n)}[/]")
    if out is not None:
        c.print(f"history page: {out}")


def register(app: typer.Typer) -> None:
    """Add this area's commands to the app."""
    app.command("report")(report_cmd)
    app.command("evaluate")(evaluate_cmd)
    app.command("review-sheet")(review_sheet_cmd)
    app.command("review-score")(review_score_cmd)
    findings_app = typer.Typer(
        help="The findings record: schema, validation, CSV.", no_args_is_help=True
    )
    app.add_typer(findings_app, name="findings")
    findings_app.command("schema")(schema_cmd)
    findings_app.command("validate")(validate_cmd)
    findings_app.command("csv")(csv_cmd)
    app.command("history")(history_cmd)
