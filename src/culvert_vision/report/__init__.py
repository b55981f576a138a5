"""Findings, the inspection report, and evaluation against ground truth and reviewers.

- :mod:`~culvert_vision.report.findings`: the ``findings.json`` record (pydantic models, JSON
  schema, validation, CSV export); :mod:`~culvert_vision.report.kinds`: defect kinds by keyword.
- :mod:`~culvert_vision.report.render`: the self-contained ``report.html`` (and PDF).
- :mod:`~culvert_vision.report.evaluation`: recall, precision, localisation, assessment and
  close-up quality against a simulator's ``truth.json``.
- :mod:`~culvert_vision.report.review`: review sheets and the paper's RAR / CC / DDS scores.
"""

from culvert_vision.core.kinds import KEYWORD_KINDS, kind_of_text
from culvert_vision.report.evaluation import evaluate, evaluate_run
from culvert_vision.report.findings import (
    Finding,
    FindingsError,
    FindingsFile,
    findings_schema,
    load_findings,
    write_findings_csv,
)
from culvert_vision.report.render import write_pdf, write_report
from culvert_vision.report.review import score_sheets, write_review_sheet

__all__ = [
    "KEYWORD_KINDS",
    "Finding",
    "FindingsError",
    "FindingsFile",
    "evaluate",
    "evaluate_run",
    "findings_schema",
    "kind_of_text",
    "load_findings",
    "score_sheets",
    "write_findings_csv",
    "write_pdf",
    "write_report",
    "write_review_sheet",
]
