"""Review sheets and the reviewer scores of the paper's Table I."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from culvert_vision.cli.main import build_app
from culvert_vision.report.findings import load_findings
from culvert_vision.report.review import (
    SHEET_COLUMNS,
    Answer,
    ReviewSheetError,
    SceneScore,
    group_means,
    scene_scores,
    score_sheets,
    sheet_rows,
)

# Table I of the paper (culvert-inspection-paper.tex, tab:results): per-scene RAR, CC and DDS
# for the non-author evaluators (NAE, 8 reviewers) and the subject-matter experts (SME, 2).
# Scenes 1-5 are "ROI + Description", scenes 6-8 "ROI only" (DDS N/A).
TABLE_I: dict[str, list[tuple[int, float, float, float | None]]] = {
    "NAE": [
        (1, 0.958, 0.5, 2.5),
        (2, 0.813, 0.625, 2.375),
        (3, 0.708, 0.625, 2.625),
        (4, 0.75, 0.625, 2.5),
        (5, 0.833, 0.72, 2.875),
        (6, 0.687, 0.625, None),
        (7, 0.5, 0.625, None),
        (8, 0.708, 0.5, None),
    ],
    "SME": [
        (1, 0.667, 1.0, 2.5),
        (2, 1.0, 1.0, 2.5),
        (3, 0.833, 1.0, 2.5),
        (4, 0.5, 1.0, 2.0),
        (5, 0.5, 1.0, 2.5),
        (6, 0.75, 0.5, None),
        (7, 0.667, 1.0, None),
        (8, 0.0, 1.0, None),
    ],
}


def _table_scores() -> list[SceneScore]:
    return [
        SceneScore(g, str(s), rar, cc, dds)
        for g, rows in TABLE_I.items()
        for s, rar, cc, dds in rows
    ]


def test_table_i_means_from_its_per_scene_values() -> None:
    m = group_means(_table_scores())
    # The paper's stated means, to its precision (it truncates: 0.7446 -> 74.4 %).
    assert m["NAE"]["rar"] == pytest.approx(0.7446, abs=5e-5)  # stated 74.4 %
    assert m["NAE"]["dds"] == pytest.approx(2.575)
    assert m["SME"]["rar"] == pytest.approx(0.6146, abs=5e-5)  # stated 61.4 %
    assert m["SME"]["cc"] == pytest.approx(0.9375)
    assert m["SME"]["dds"] == pytest.approx(2.4)
    # The paper states NAE CC = 60.4 %, but its own per-scene values average to 60.56 %
    # (4.845 / 8). We assert what the table gives, not the stated figure.
    assert m["NAE"]["cc"] == pytest.approx(0.605625)
    assert m["NAE"]["cc"] != pytest.approx(0.604, abs=1e-3)
    # DDS covers the 5 description scenes only.
    assert m["NAE"]["dds_scenes"] == m["SME"]["dds_scenes"] == 5


def test_table_i_overall_figures_are_the_mean_of_the_groups() -> None:
    m = group_means(_table_scores())
    # Section IV-B: "67.96 % RAR" and "2.48 DDS" are the means of the NAE and SME figures.
    assert (m["NAE"]["rar"] + m["SME"]["rar"]) / 2 == pytest.approx(0.6796, abs=5e-5)
    assert (m["NAE"]["dds"] + m["SME"]["dds"]) / 2 == pytest.approx(2.4875)


def test_review_score_cli_reproduces_table_i_from_a_summary_sheet(tmp_path: Path) -> None:
    p = tmp_path / "table-i.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["group", "scene", "rar", "cc", "dds"])
        for g, rows in TABLE_I.items():
            for s, rar, cc, dds in rows:
                w.writerow([g, s, rar, cc, "N/A" if dds is None else f"{dds}/3"])
    res = CliRunner().invoke(build_app(), ["review-score", str(p), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["per_group"]["NAE"]["rar"] == pytest.approx(0.744625)
    assert out["per_group"]["NAE"]["cc"] == pytest.approx(0.605625)
    assert out["per_group"]["SME"]["cc"] == pytest.approx(0.9375)
    assert out["overall"]["dds"] == pytest.approx(2.4875)


# Per-reviewer answers that realise Table I: ROIs per scene (the same images for both groups),
# then per group and scene the number of "agree" answers, of "nothing missed" answers and the
# description scores. Every cell is a fraction of 8 NAEs / 2 SMEs, except NAE CC of scene 5
# (0.72 is not k/8; we use 6/8 there and check that cell apart).
ROIS = {1: 3, 2: 2, 3: 3, 4: 3, 5: 3, 6: 2, 7: 3, 8: 3}
AGREE = {
    "NAE": {1: 23, 2: 13, 3: 17, 4: 18, 5: 20, 6: 11, 7: 12, 8: 17},
    "SME": {1: 4, 2: 4, 3: 5, 4: 3, 5: 3, 6: 3, 7: 4, 8: 0},
}
NOTHING_MISSED = {
    "NAE": {1: 4, 2: 5, 3: 5, 4: 5, 5: 6, 6: 5, 7: 5, 8: 4},
    "SME": {1: 2, 2: 2, 3: 2, 4: 2, 5: 2, 6: 1, 7: 2, 8: 2},
}
DDS = {  # one description per scene; scores of the reviewers in order
    "NAE": {1: [3, 3, 3, 3, 2, 2, 2, 2], 2: [3, 3, 3, 2, 2, 2, 2, 2], 3: [3, 3, 3, 3, 3, 2, 2, 2],
            4: [3, 3, 3, 3, 2, 2, 2, 2], 5: [3, 3, 3, 3, 3, 3, 3, 2]},
    "SME": {1: [3, 2], 2: [3, 2], 3: [3, 2], 4: [2, 2], 5: [3, 2]},
}  # fmt: skip
N_REVIEWERS = {"NAE": 8, "SME": 2}


def _write_reviewer_sheets(tmp_path: Path) -> list[Path]:
    paths = []
    for g, n in N_REVIEWERS.items():
        for r in range(n):
            p = tmp_path / f"{g}-{r}.csv"
            with p.open("w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(SHEET_COLUMNS))
                w.writeheader()
                for s, k in ROIS.items():
                    base = {"reviewer": f"{g}{r}", "group": g, "mission": "paper", "scene": str(s)}
                    for i in range(k):
                        # Spread the "agree" answers over reviewers and ROIs, row-major.
                        agree = r * k + i < AGREE[g][s]
                        w.writerow(
                            {
                                **base,
                                "item": "roi",
                                "roi_id": f"S{s}-R{i}",
                                "answer": "yes" if agree else "no",
                            }
                        )
                    missed = "no" if r < NOTHING_MISSED[g][s] else "yes"
                    w.writerow({**base, "item": "scene", "answer": missed})
                    if s in DDS[g]:
                        w.writerow(
                            {
                                **base,
                                "item": "description",
                                "roi_id": f"S{s}-R0",
                                "answer": str(DDS[g][s][r]),
                            }
                        )
            paths.append(p)
    return paths


def test_reviewer_sheets_reproduce_table_i_per_scene(tmp_path: Path) -> None:
    out = score_sheets(_write_reviewer_sheets(tmp_path))
    got = {(s["group"], s["scene"]): s for s in out["per_scene"]}
    for g, rows in TABLE_I.items():
        for s, rar, cc, dds in rows:
            cell = got[(g, f"paper/{s}")]
            assert cell["rar"] == pytest.approx(rar, abs=6e-4), (g, s)  # table rounds to 3 places
            if (g, s) != ("NAE", 5):
                assert cell["cc"] == pytest.approx(cc, abs=6e-4), (g, s)
            assert (cell["dds"] is None) == (dds is None)
            if dds is not None:
                assert cell["dds"] == pytest.approx(dds), (g, s)
    assert got[("NAE", "paper/5")]["cc"] == pytest.approx(6 / 8)
    assert out["per_group"]["SME"]["cc"] == pytest.approx(0.9375)
    assert out["per_group"]["NAE"]["dds"] == pytest.approx(2.575)
    assert out["per_group"]["SME"]["dds"] == pytest.approx(2.4)
    assert set(out["per_reviewer"]) == {f"NAE{r}" for r in range(8)} | {"SME0", "SME1"}
    assert out["unanswered"] == 0


def test_scene_scores_leave_unanswered_questions_out() -> None:
    ans = [
        Answer("a", "NAE", "s1", "roi", "r1", 1.0),
        Answer("a", "NAE", "s1", "roi", "r2", None),
        Answer("a", "NAE", "s1", "scene", "", 1.0),  # yes, something was missed
        Answer("b", "NAE", "s1", "scene", "", 0.0),
    ]
    (s,) = scene_scores(ans)
    assert s.rar == 1.0 and s.cc == 0.5 and s.dds is None


def test_review_sheet_from_a_run_and_back(noisy_run: Path, tmp_path: Path) -> None:
    ff = load_findings(noisy_run)
    rows = sheet_rows(ff)
    assert sum(r["item"] == "roi" for r in rows) == len(ff.findings)
    n_desc = sum(
        f.label in ("Confirmed", "Partially Confirmed") and bool(f.description) for f in ff.findings
    )
    assert sum(r["item"] == "description" for r in rows) == n_desc
    sheet = tmp_path / "sheet.csv"
    form = tmp_path / "form.html"
    res = CliRunner().invoke(
        build_app(),
        [
            "review-sheet",
            str(noisy_run),
            "--out",
            str(sheet),
            "--html",
            str(form),
            "--group",
            "SME",
        ],
    )
    assert res.exit_code == 0, res.output
    html = form.read_text()
    assert "<script>document.title" not in html  # the hostile rationale is escaped here too
    assert html.count('class="q"') == len(rows)
    # A reviewer fills it in: agrees with everything, nothing missed, all descriptions 3.
    lines = list(csv.DictReader(sheet.open()))
    for r in lines:
        r["answer"] = {"roi": "yes", "scene": "no", "description": "3"}[r["item"]]
    with sheet.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(SHEET_COLUMNS))
        w.writeheader()
        w.writerows(lines)
    out = score_sheets([sheet])
    assert out["per_group"]["SME"]["rar"] == 1.0
    assert out["per_group"]["SME"]["cc"] == 1.0
    assert out["per_group"]["SME"]["dds"] == (3.0 if n_desc else None)


def test_bad_sheets_say_where_and_how_to_fix(tmp_path: Path) -> None:
    p = tmp_path / "s.csv"
    p.write_text("reviewer,group,scene,item,answer\nann,,1,roi,yes\n")
    with pytest.raises(ReviewSheetError, match="row 2: the reviewer group is empty"):
        score_sheets([p])
    p.write_text("reviewer,group,scene,item,answer\nann,NAE,1,roi,maybe\n")
    with pytest.raises(ReviewSheetError, match="must be yes or no"):
        score_sheets([p])
    p.write_text("reviewer,group,scene,item,answer\nann,NAE,1,description,5\n")
    with pytest.raises(ReviewSheetError, match="between 1 and 3"):
        score_sheets([p])
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ReviewSheetError, match="not a review sheet"):
        score_sheets([p])
    res = CliRunner().invoke(build_app(), ["review-score", str(p)])
    assert res.exit_code == 2
