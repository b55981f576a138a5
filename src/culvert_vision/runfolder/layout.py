"""Where things are in a run folder, and the schema ids of its documents: one place for each.

``runs/<mission-id>/`` holds::

    mission.json        what was flown: config, runner options, rig (exact), versions, VLM
    journal.jsonl       append-only, fsync'd; one event a line
    truth.json          the simulator's ground truth (simulator runs only)
    frames/W03.png      camera-1 frames (+ .depth.png in mm, + .truth.npz in a simulator)
    closeups/S03-1.png  camera-2 close-ups (+ .truth.npz in a simulator)
    findings.json       one finding per ROI, validated against ``findings.schema.json``
    findings.csv        the same as a spreadsheet table (written by the report)
    coverage.json       per camera the unrolled wall grid, the finest mm/px per cell, shares
    report.html         the self-contained report (+ report.pdf with ``report --pdf``)
    condition.json      the condition coding (written by the report), with
    condition_elements.csv  the AASHTO element table and
    findings.geojson    the findings on the map (where the culvert has a site)
    mission.mcap        the mission for Foxglove (``export mcap``)
    orphans/            files of a killed attempt that were never journaled (moved, not lost)
    manual/             operator close-ups taken through ROS 2 outside the plan (+ .json)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

MISSION_SCHEMA = "culvert-vision/mission/1"
FINDINGS_SCHEMA = "culvert-vision/findings/1"
RIG_SCHEMA = "culvert-vision/rig/1"
COVERAGE_SCHEMA = "culvert-vision/coverage/1"

MISSION_JSON = "mission.json"
JOURNAL = "journal.jsonl"
TRUTH_JSON = "truth.json"
FINDINGS_JSON = "findings.json"
FINDINGS_INVALID_JSON = "findings.invalid.json"
FINDINGS_CSV = "findings.csv"
COVERAGE_JSON = "coverage.json"
REPORT_HTML = "report.html"
FRAMES_DIR = "frames"
CLOSEUPS_DIR = "closeups"
ORPHANS_DIR = "orphans"
MANUAL_DIR = "manual"
REPORT_PDF = "report.pdf"
CONDITION_JSON = "condition.json"
CONDITION_ELEMENTS_CSV = "condition_elements.csv"
FINDINGS_GEOJSON = "findings.geojson"
HISTORY_HTML = "history.html"
MISSION_MCAP = "mission.mcap"

#: Files the report (re)writes from the mission's records: not part of the record itself (the
#: archive does not keep them; a re-run ``report`` may change them without changing the run).
DERIVED_FILES = frozenset(
    {
        REPORT_HTML,
        REPORT_PDF,
        FINDINGS_CSV,
        HISTORY_HTML,
        CONDITION_JSON,
        CONDITION_ELEMENTS_CSV,
        FINDINGS_GEOJSON,
        MISSION_MCAP,
    }
)
#: The derived files of the condition coding: rewritten together, or removed together.
CONDITION_FILES = (CONDITION_JSON, CONDITION_ELEMENTS_CSV, FINDINGS_GEOJSON)
#: Every kind of file this project writes into a run folder, by extension: the mission's
#: records (.json, .jsonl, .png, .npz), the derived files above, the review sheet (.csv,
#: .html), what a robot or the operator adds (.jpg close-ups, .npy/.yaml/.txt notes). The
#: archive's push server accepts exactly these (``archive.services.staging``).
RUN_FILE_SUFFIXES = frozenset(
    {".json", ".jsonl", ".png", ".jpg", ".jpeg", ".npy", ".npz", ".yaml", ".yml", ".txt"}
    | {"." + name.rsplit(".", 1)[1] for name in DERIVED_FILES}
)


def frame_name(waypoint: int) -> str:
    """The stem of waypoint ``waypoint``'s files: ``W03``."""
    return f"W{waypoint:02d}"


@dataclass(frozen=True)
class RunLayout:
    """The paths of one run folder. Relative paths (``frame_rel``...) are what the journal and
    ``findings.json`` record, so a run folder can be moved or copied whole."""

    root: Path

    @property
    def mission_json(self) -> Path:
        return self.root / MISSION_JSON

    @property
    def journal(self) -> Path:
        return self.root / JOURNAL

    @property
    def truth_json(self) -> Path:
        return self.root / TRUTH_JSON

    @property
    def findings_json(self) -> Path:
        return self.root / FINDINGS_JSON

    @property
    def findings_csv(self) -> Path:
        return self.root / FINDINGS_CSV

    @property
    def report_html(self) -> Path:
        return self.root / REPORT_HTML

    @property
    def frames(self) -> Path:
        return self.root / FRAMES_DIR

    @property
    def closeups(self) -> Path:
        return self.root / CLOSEUPS_DIR

    @staticmethod
    def frame_rel(waypoint: int, part: str = "png") -> str:
        """``frames/W03.png``; ``part`` "depth.png" or "truth.npz" for the companions."""
        return f"{FRAMES_DIR}/{frame_name(waypoint)}.{part}"

    @staticmethod
    def closeup_rel(stop_id: str, part: str = "png") -> str:
        """``closeups/S03-1.png``; ``part`` "truth.npz" for the simulator's truth."""
        return f"{CLOSEUPS_DIR}/{stop_id}.{part}"

    @staticmethod
    def truth_rel(image_rel: str) -> str:
        """The simulator's truth beside an image: ``closeups/S03-1.png`` ->
        ``closeups/S03-1.truth.npz``."""
        stem = image_rel[: -len(".png")] if image_rel.endswith(".png") else image_rel
        return f"{stem}.truth.npz"

    def resolve(self, rel: str) -> Path | None:
        """A relative path from the journal or findings.json inside this folder, or None when
        it points outside (a crafted ``../`` must not make the report read other files)."""
        p = (self.root / rel).resolve()
        try:
            p.relative_to(self.root.resolve())
        except ValueError:
            return None
        return p
