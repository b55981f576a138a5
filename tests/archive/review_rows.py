"""Inspections, findings and reviewers written as rows (no run folders): what the tests of the
review sums and the review sheet download need, fast, on SQLite and PostgreSQL."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from culvert_vision.archive import models as m

GROUPS = ("NAE", "SME", None)


def add_culvert(s: Session) -> None:
    s.add(m.Culvert(id="c1", name="one", length_m=30.0, diameter_m=1.2))


def add_inspection(
    s: Session, rng: np.random.Generator, k: int, texts: tuple[str, ...] = ("a crack",)
) -> int:
    """An inspection of 2-4 scenes with 1-4 findings each; rationales and descriptions drawn
    from ``texts``."""
    insp = m.Inspection(
        culvert_id="c1",
        mission_id=f"mission-{k:03d}",
        run_name=f"run-{k}",
        seq=k,
        manifest_sha256=f"{k:064x}",
        radius_m=0.6,
    )
    s.add(insp)
    s.flush()
    for w in range(int(rng.integers(2, 5))):
        for r in range(int(rng.integers(1, 5))):
            s.add(
                m.Finding(
                    inspection_id=insp.id,
                    finding_key=f"W{w:02d}-R{r}",
                    scene=f"W{w:02d}",
                    kind="crack",
                    x_m=float(rng.uniform(-2, 30)) if rng.random() < 0.9 else None,
                    clock=float(rng.uniform(0, 12)) if rng.random() < 0.8 else None,
                    rationale=texts[int(rng.integers(len(texts)))],
                    description=texts[int(rng.integers(len(texts)))]
                    if rng.random() < 0.8
                    else None,
                    data={},
                )
            )
    return insp.id


def add_reviewer(s: Session, rng: np.random.Generator, k: int, name: str | None = None) -> None:
    group = GROUPS[int(rng.integers(len(GROUPS)))]
    s.add(
        m.User(
            username=name or f"r{k:03d}", password_hash="x", role="reviewer", reviewer_group=group
        )
    )
