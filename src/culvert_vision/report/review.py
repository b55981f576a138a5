"""Evaluation against reviewers, as in the paper's Table I: review sheets generated from a run,
and the three scores computed from the filled-in sheets.

- RAR, reasoning-agreement rate: fraction of proposed ROIs whose reasoning a reviewer agreed
  with (per scene: over the group's reviewers and the scene's ROIs);
- CC, coverage confidence: fraction of scenes for which a reviewer believed no significant
  defect was missed (per scene: fraction of the group's reviewers);
- DDS, defect-description score: the reviewers' 1-3 rating of the one-line descriptions
  (per scene: mean over the group's reviewers and the scene's descriptions).

A *scene* is one camera-1 proposal frame (a waypoint) with its ROIs. A group's mean is the mean
over the scenes where the score is defined (the paper's DDS covers 5 of its 8 scenes), and the
overall figure is the mean of the group means (the paper's 67.96 % RAR and 2.48 DDS).

Sheet (one CSV per reviewer, long format, one question a row)::

    reviewer,group,mission,scene,item,roi_id,x_m,clock,text,answer

``item`` is ``roi`` (answer yes/no, or partially for half: do you agree with ``text``?), ``scene``
(answer yes/no: were significant defects missed in this scene?) or ``description`` (answer 1-3:
quality of the description in ``text``). A summary sheet (``group,scene,rar,cc,dds``: per-scene
values as a paper's table gives them) is also accepted, so a published table can be re-scored.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from culvert_vision.errors import UserError
from culvert_vision.report.findings import Finding, FindingsFile, _csv_safe
from culvert_vision.runfolder.findings import POSITIVE_LABELS

SHEET_COLUMNS = (
    "reviewer",
    "group",
    "mission",
    "scene",
    "item",
    "roi_id",
    "x_m",
    "clock",
    "text",
    "answer",
)
SUMMARY_COLUMNS = ("group", "scene", "rar", "cc", "dds")
ITEMS = ("roi", "scene", "description")

_YES = {"yes", "y", "true", "1", "agree", "agreed", "x"}
_NO = {"no", "n", "false", "0", "disagree", "disagreed"}
# The archive's review form has a middle answer (Partially Confirmed): half an agreement.
_PARTLY = {"partially", "partly", "partial", "0.5"}


class ReviewSheetError(UserError, ValueError):
    """A review sheet cannot be scored; the message names file, row and the fix."""


# -- generating sheets -----------------------------------------------------------------------
def scene_of(f: Finding) -> str:
    """The scene (proposal frame) a finding belongs to."""
    if f.waypoint is not None:
        return f"W{f.waypoint:02d}"
    if f.frame:
        return Path(f.frame).stem
    return f.id.split("-")[0]


def sheet_rows(ff: FindingsFile, reviewer: str = "", group: str = "") -> list[dict[str, str]]:
    """Rows of a blank review sheet for a run: per scene its ROIs, the coverage question, then
    the descriptions of the assessed findings."""
    mission = ff.mission_id or ""
    scenes: dict[str, list[Finding]] = defaultdict(list)
    for f in sorted(ff.findings, key=lambda f: f.sort_key):
        scenes[scene_of(f)].append(f)
    rows: list[dict[str, str]] = []

    def row(scene: str, item: str, f: Finding | None, text: str) -> dict[str, str]:
        return {
            "reviewer": reviewer,
            "group": group,
            "mission": mission,
            "scene": scene,
            "item": item,
            "roi_id": f.id if f else "",
            "x_m": f"{f.x_m:.2f}" if f and f.x_m is not None else "",
            "clock": f.clock_text if f and f.clock is not None else "",
            "text": text,
            "answer": "",
        }

    for scene, fl in scenes.items():
        for f in fl:
            rows.append(row(scene, "roi", f, f.rationale))
        rows.append(
            row(scene, "scene", None, "Were significant defects missed in this scene? (yes/no)")
        )
        for f in fl:
            if f.label in POSITIVE_LABELS and f.description:
                rows.append(row(scene, "description", f, f.description))
    return rows


def write_review_sheet(
    ff: FindingsFile, path: str | Path, reviewer: str = "", group: str = ""
) -> Path:
    """Write a blank review sheet (CSV) for a run."""
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(SHEET_COLUMNS))
        w.writeheader()
        for r in sheet_rows(ff, reviewer, group):
            w.writerow({k: _csv_safe(v) for k, v in r.items()})
    return p


# -- reading answers --------------------------------------------------------------------------
@dataclass(frozen=True)
class Answer:
    reviewer: str
    group: str
    scene: str  # "mission/scene" when a mission is named, so runs do not collide
    item: str
    roi_id: str
    value: float | None  # 1/0 for yes/no, 1-3 for descriptions, None when unanswered


@dataclass(frozen=True)
class SceneScore:
    group: str
    scene: str
    rar: float | None
    cc: float | None
    dds: float | None


def _parse_answer(item: str, raw: str, where: str) -> float | None:
    a = raw.strip().lower()
    if not a:
        return None
    if item == "description":
        a = a.split("/")[0].strip()  # "2/3" style
        try:
            v = float(a)
        except ValueError:
            raise ReviewSheetError(
                f"{where}: description score {raw!r} must be 1, 2 or 3"
            ) from None
        if not 1.0 <= v <= 3.0:
            raise ReviewSheetError(f"{where}: description score {raw!r} must be between 1 and 3")
        return v
    if a in _YES:
        return 1.0
    if a in _NO:
        return 0.0
    if item == "roi" and a in _PARTLY:
        return 0.5
    raise ReviewSheetError(f"{where}: answer {raw!r} must be yes or no")


def read_sheet(path: str | Path, *, group: str | None = None) -> list[Answer] | list[SceneScore]:
    """Answers of one reviewer sheet, or the per-scene scores of a summary sheet."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ReviewSheetError(f"{p}: cannot read ({exc})") from None
    reader = csv.DictReader(text.splitlines())
    cols = [c.strip().lower() for c in (reader.fieldnames or [])]
    if set(SUMMARY_COLUMNS) <= set(cols) and "item" not in cols:
        return _read_summary(p, reader)
    missing = [c for c in ("scene", "item", "answer") if c not in cols]
    if missing:
        raise ReviewSheetError(
            f"{p}: not a review sheet (missing column(s) {', '.join(missing)}); expected "
            f"{','.join(SHEET_COLUMNS)} or a summary {','.join(SUMMARY_COLUMNS)}"
        )
    out: list[Answer] = []
    for n, raw in enumerate(reader, 2):
        r = {(k or "").strip().lower(): (v or "") for k, v in raw.items()}
        where = f"{p}: row {n}"
        item = r["item"].strip().lower()
        if item not in ITEMS:
            raise ReviewSheetError(f"{where}: item {r['item']!r} must be one of {', '.join(ITEMS)}")
        g = (group or r.get("group", "")).strip()
        if not g:
            raise ReviewSheetError(
                f"{where}: the reviewer group is empty; fill the group column (e.g. NAE, SME) or "
                "pass --group"
            )
        reviewer = r.get("reviewer", "").strip() or p.stem
        mission = r.get("mission", "").strip()
        scene = r["scene"].strip()
        out.append(
            Answer(
                reviewer=reviewer,
                group=g,
                scene=f"{mission}/{scene}" if mission else scene,
                item=item,
                roi_id=r.get("roi_id", "").strip(),
                value=_parse_answer(item, r["answer"], where),
            )
        )
    return out


def _num_cell(v: str, where: str) -> float | None:
    s = (v or "").strip().lower()
    if s in ("", "n/a", "na", "-", "–", "none"):
        return None
    s = s.split("/")[0].strip().rstrip("%")
    try:
        x = float(s)
    except ValueError:
        raise ReviewSheetError(f"{where}: {v!r} is not a number") from None
    return x / 100.0 if (v.strip().endswith("%")) else x


def _read_summary(p: Path, reader: csv.DictReader[str]) -> list[SceneScore]:
    out = []
    for n, raw in enumerate(reader, 2):
        r = {(k or "").strip().lower(): (v or "") for k, v in raw.items()}
        where = f"{p}: row {n}"
        out.append(
            SceneScore(
                group=r["group"].strip(),
                scene=r["scene"].strip(),
                rar=_num_cell(r["rar"], where),
                cc=_num_cell(r["cc"], where),
                dds=_num_cell(r["dds"], where),
            )
        )
    return out


# -- scores -----------------------------------------------------------------------------------
def _mean(v: Sequence[float]) -> float | None:
    return sum(v) / len(v) if v else None


@dataclass
class SceneSums:
    """Sums and counts of one (group, scene)'s answers, of which its scores are the means (so
    a database can add them up and hand over only these)."""

    agreed: float = 0.0  # roi answers: 1 agree, 0.5 partially, 0 not
    rois: int = 0
    missed: float = 0.0  # scene answers: 1 when significant defects were missed
    scenes: int = 0
    score: float = 0.0  # description scores, 1-3
    descriptions: int = 0

    def add(self, item: str, value: float) -> None:
        if item == "roi":
            self.agreed, self.rois = self.agreed + value, self.rois + 1
        elif item == "scene":
            self.missed, self.scenes = self.missed + value, self.scenes + 1
        else:
            self.score, self.descriptions = self.score + value, self.descriptions + 1

    def scores(self, group: str, scene: str) -> SceneScore:
        """RAR = agreed / ROI answers; CC = share saying nothing significant was missed;
        DDS = mean description score (None where the scene has no such answer)."""
        return SceneScore(
            group,
            scene,
            self.agreed / self.rois if self.rois else None,
            1.0 - self.missed / self.scenes if self.scenes else None,
            self.score / self.descriptions if self.descriptions else None,
        )


def scene_scores(answers: Iterable[Answer]) -> list[SceneScore]:
    """Per (group, scene) RAR, CC and DDS from answers (unanswered questions are left out)."""
    acc: dict[tuple[str, str], SceneSums] = {}
    for a in answers:
        sums = acc.setdefault((a.group, a.scene), SceneSums())
        if a.value is not None:
            sums.add(a.item, a.value)
    return [sums.scores(g, sc) for (g, sc), sums in acc.items()]


def group_means(scores: Iterable[SceneScore]) -> dict[str, dict[str, Any]]:
    """Per group: the mean over scenes of each score (scenes where it is defined)."""
    by: dict[str, list[SceneScore]] = defaultdict(list)
    for s in scores:
        by[s.group].append(s)
    out: dict[str, dict[str, Any]] = {}
    for g, ss in by.items():
        out[g] = {
            "scenes": len(ss),
            "rar": _mean([s.rar for s in ss if s.rar is not None]),
            "cc": _mean([s.cc for s in ss if s.cc is not None]),
            "dds": _mean([s.dds for s in ss if s.dds is not None]),
            "dds_scenes": sum(s.dds is not None for s in ss),
        }
    return out


def reviewer_row(groups: Iterable[str], scores: Iterable[SceneScore]) -> dict[str, Any]:
    """One reviewer's means over the scenes they answered (their scene scores pooled)."""
    pooled = group_means(replace(sc, group="_") for sc in scores).get("_")
    empty = {"scenes": 0, "rar": None, "cc": None, "dds": None, "dds_scenes": 0}
    return {"group": ",".join(sorted(set(groups))), **(pooled or empty)}


def reviewer_means(answers: Iterable[Answer]) -> dict[str, dict[str, Any]]:
    """Per reviewer: the same scores over the scenes that reviewer answered."""
    by: dict[str, list[Answer]] = defaultdict(list)
    for a in answers:
        by[a.reviewer].append(a)
    return {
        r: reviewer_row((a.group for a in ans), scene_scores(replace(a, group="_") for a in ans))
        for r, ans in by.items()
    }


def summarise(
    per_scene: Sequence[SceneScore],
    per_reviewer: dict[str, dict[str, Any]],
    answers: int,
    unanswered: int = 0,
) -> dict[str, Any]:
    """The scores' report: per scene, per group (mean over its scenes), per reviewer and
    overall (the mean of the group means, as the paper's 67.96 % RAR)."""
    groups = group_means(per_scene)

    def overall(key: str) -> float | None:
        return _mean([v[key] for v in groups.values() if v[key] is not None])

    return {
        "per_scene": [sc.__dict__ for sc in per_scene],
        "per_group": groups,
        "per_reviewer": per_reviewer,
        "overall": {"rar": overall("rar"), "cc": overall("cc"), "dds": overall("dds")},
        "answers": answers,
        "unanswered": unanswered,
    }


def score_answers(
    answers: Sequence[Answer], summaries: Sequence[SceneScore] = ()
) -> dict[str, Any]:
    """RAR, CC and DDS per scene, per group, per reviewer and overall (mean of the group
    means) from answers (a sheet's, or the archive's stored reviews) and per-scene scores."""
    return summarise(
        scene_scores(answers) + list(summaries),
        reviewer_means(answers) if answers else {},
        len(answers),
        sum(a.value is None for a in answers),
    )


def score_sheets(paths: Sequence[str | Path], *, group: str | None = None) -> dict[str, Any]:
    """Score review sheets (reviewer sheets and/or summary sheets): per scene, per group,
    per reviewer and overall (mean of the group means)."""
    if not paths:
        raise ReviewSheetError("no sheets given; pass one CSV per reviewer")
    answers: list[Answer] = []
    summaries: list[SceneScore] = []
    for p in paths:
        got = read_sheet(p, group=group)
        if got and isinstance(got[0], SceneScore):
            summaries.extend(s for s in got if isinstance(s, SceneScore))
        else:
            answers.extend(a for a in got if isinstance(a, Answer))
    return score_answers(answers, summaries)


def fmt_pct(v: float | None) -> str:
    return "N/A" if v is None or not math.isfinite(v) else f"{100 * v:.1f}%"
