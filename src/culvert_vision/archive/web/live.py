"""An inspection's run report, live from the archive: the run's text files read back from the
blob store, the report's own stages and templates, and images linked to the app's signed-in
``/images/<sha256>`` route instead of embedded (the page is a few kB, not hundreds)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from culvert_vision.archive.models import Inspection, InspectionFile
from culvert_vision.archive.store import BlobStore
from culvert_vision.report.render import ReportImages
from culvert_vision.runfolder import RunFolder, read_run

#: The run's files the report reads besides its images.
TEXT_FILES = ("findings.json", "mission.json", "truth.json", "journal.jsonl")


def image_url(sha256: str) -> str:
    return f"/images/{sha256}"


class ArchiveImages(ReportImages):
    """The report's images as links to stored blobs; a path is looked up among the
    inspection's files, never on a disk, so a path in findings.json cannot reach elsewhere."""

    def __init__(self, run: RunFolder, files: dict[str, InspectionFile]) -> None:
        super().__init__(run)
        self.files = files

    def _file(self, rel: str | None, problems: list[str]) -> InspectionFile | None:
        if not rel:
            return None
        f = self.files.get(rel)
        if f is None:
            problems.append(f"image {rel} is not in the archived run")
        return f

    def frame_ref(self, rel: str | None, problems: list[str]) -> tuple[str, int, int] | None:
        if rel in self.frames:
            sid, w, h, _ = self.frames[rel]
            return sid, w, h
        f = self._file(rel, problems)
        if f is None or rel is None:
            return None
        # Boxes are normalised, so any size with the frame's aspect ratio serves the overlay.
        w, h = f.blob.width or 1280, f.blob.height or 720
        sid = f"frame-{len(self.frames) + 1}"
        self.frames[rel] = (sid, w, h, image_url(f.sha256))
        return sid, w, h

    def closeup(self, rel: str, sha: str | None, problems: list[str]) -> str | None:
        f = self._file(rel, problems)
        if f is None:
            return None
        if sha and sha.lower() != f.sha256:
            problems.append(f"close-up {rel}: sha256 differs from findings.json (file changed?)")
        return image_url(f.sha256)


def run_folder_of(insp: Inspection, store: BlobStore, workdir: Path) -> RunFolder:
    """The inspection's run folder as the report reads it: its text files written back under
    ``workdir/<run name>/`` and read with :func:`read_run` (images stay in the store)."""
    root = workdir / (Path(insp.run_name).name or "run")
    root.mkdir(parents=True, exist_ok=True)
    for f in insp.files:
        if f.path in TEXT_FILES:
            (root / f.path).write_bytes(store.read_checked(f.blob))
    return read_run(root)


def live_report(
    inspection: Inspection, store: BlobStore, env: Any, template: str, **context: Any
) -> str:
    """The inspection's report page rendered with ``template`` (which extends the report's)."""
    from culvert_vision.report.render import render_report

    files = {f.path: f for f in inspection.files}
    with tempfile.TemporaryDirectory(prefix="cv-live-") as tmp:
        run = run_folder_of(inspection, store, Path(tmp))
        evaluation = None
        if run.truth is not None:
            from culvert_vision.report.evaluation import evaluate_run

            try:
                evaluation = evaluate_run(run.path)
            except (ValueError, KeyError, TypeError) as exc:
                run.notes.append(f"evaluation against truth.json failed: {exc}")
        return render_report(
            run,
            evaluation,
            env=env,
            images=ArchiveImages(run, files),
            template=template,
            **context,
        )
