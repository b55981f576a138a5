"""The archive's tables: SQLAlchemy 2 typed ORM models, the same for SQLite and PostgreSQL.

One culvert has many inspections (one per imported run folder, immutable once imported); an
inspection has its files (every file of the run folder with its sha256, the content in the
blob store), its camera-1 frames, camera-2 close-ups and findings. Defect tracks follow wall
patches of one culvert through its inspections (``report/history.py``'s matching, stepped one
inspection at a time), one track entry per track and inspection. Reviews are a reviewer's
verdict on one finding and answers per scene (proposal frame). Users, sessions and API tokens
are the web app's (fields agreed with archive-web).

Times are stored in UTC and read back timezone-aware (:class:`UTCDateTime`), also on SQLite.
Positions follow the run's own conventions: ``x_m`` along the culvert in the run's odometry,
``x_ref_m`` in the culvert's reference x (its first inspection's), angles from the crown
clockwise looking along +x, clock in hours (12 at the crown).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: Constraint names fixed by convention, so migrations name them the same on every backend.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

ROLES = ("admin", "inspector", "reviewer")
VERDICTS = ("Confirmed", "Partially Confirmed", "Not Confirmed")
SHA256_LEN = 64


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """An aware datetime stored as UTC; SQLite (which keeps no zone) reads back aware too."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: pass an aware datetime (UTC)")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {  # noqa: RUF012 (SQLAlchemy reads this class attribute)
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        list[Any]: JSON(),
    }


# -- key-value settings of one archive (where the blob store lives, ...) ---------------------
class ArchiveSetting(Base):
    __tablename__ = "archive_settings"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


# -- culverts --------------------------------------------------------------------------------
class Culvert(Base):
    """A structure an owner inspects. ``id`` is the short name users type (``culvert-110``)."""

    __tablename__ = "culverts"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    owner: Mapped[str | None] = mapped_column(String(200))
    #: The owner's asset id (e.g. a canal corporation's structure number).
    asset_id: Mapped[str | None] = mapped_column(String(100), index=True)
    description: Mapped[str] = mapped_column(Text, default="")
    length_m: Mapped[float] = mapped_column(Float)
    diameter_m: Mapped[float] = mapped_column(Float)
    #: WGS 84 coordinates of the entrance portal (x = 0) and of the exit portal, degrees.
    inlet_lat_deg: Mapped[float | None] = mapped_column(Float)
    inlet_lon_deg: Mapped[float | None] = mapped_column(Float)
    outlet_lat_deg: Mapped[float | None] = mapped_column(Float)
    outlet_lon_deg: Mapped[float | None] = mapped_column(Float)
    #: Bearing of the culvert's +x (entrance to exit), degrees clockwise from true north.
    azimuth_deg: Mapped[float | None] = mapped_column(Float)
    #: The simulator scene the culvert was registered from, if any (runs name their scene).
    scene: Mapped[str | None] = mapped_column(String(100))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    sections: Mapped[list[CulvertSection]] = relationship(
        back_populates="culvert",
        cascade="all, delete-orphan",
        order_by="CulvertSection.x_start_m",
    )
    inspections: Mapped[list[Inspection]] = relationship(
        back_populates="culvert", order_by="Inspection.seq"
    )


class CulvertSection(Base):
    """A length of one material (``corrugated_metal`` from 0 to 14 m, ...)."""

    __tablename__ = "culvert_sections"
    __table_args__ = (UniqueConstraint("culvert_id", "x_start_m"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    culvert_id: Mapped[str] = mapped_column(ForeignKey("culverts.id", ondelete="CASCADE"))
    x_start_m: Mapped[float] = mapped_column(Float)
    x_end_m: Mapped[float] = mapped_column(Float)
    material: Mapped[str] = mapped_column(String(64))
    note: Mapped[str] = mapped_column(Text, default="")

    culvert: Mapped[Culvert] = relationship(back_populates="sections")


# -- users and the web app's sessions and tokens ---------------------------------------------
class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(100), unique=True)
    display_name: Mapped[str | None] = mapped_column(String(200))
    email: Mapped[str | None] = mapped_column(String(200))
    password_hash: Mapped[str] = mapped_column(String(255))
    #: One of :data:`ROLES`.
    role: Mapped[str] = mapped_column(String(20))
    #: Reviewer group for the review metrics (the paper's NAE, SME).
    reviewer_group: Mapped[str | None] = mapped_column(String(50))
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class AuthSession(Base):
    __tablename__ = "auth_sessions"

    #: sha256 hex of the cookie's session id (the cookie itself is never stored).
    id: Mapped[str] = mapped_column(String(SHA256_LEN), primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    csrf_token: Mapped[str] = mapped_column(String(100))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(index=True)


class ApiToken(Base):
    """A robot's token for ``archive push`` (only its sha256 is kept)."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100))
    token_hash: Mapped[str] = mapped_column(String(SHA256_LEN), unique=True)
    prefix: Mapped[str] = mapped_column(String(8))
    role: Mapped[str] = mapped_column(String(20), default="robot")
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_used_at: Mapped[datetime | None]
    revoked_at: Mapped[datetime | None]


class AuditEntry(Base):
    """One change an admin made to accounts or tokens (who, what, when); never updated.
    ``actor_name`` keeps the name when the actor's account is gone; ``detail`` says what
    changed (never a password or a token secret)."""

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    actor_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    actor_name: Mapped[str] = mapped_column(String(100))
    #: ``user.create``, ``user.role``, ``user.disable``, ``token.revoke``, ...
    action: Mapped[str] = mapped_column(String(50))
    #: What it was done to: ``user:rev1``, ``token:3``.
    target: Mapped[str] = mapped_column(String(200))
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


# -- the content-addressed store -------------------------------------------------------------
class Blob(Base):
    """One stored file content, keyed by the sha256 of the original bytes (what the journal and
    findings.json record). Images are kept re-encoded losslessly when that is smaller
    (``encoding``), with the sha256 of their decoded pixels to prove it."""

    __tablename__ = "blobs"

    sha256: Mapped[str] = mapped_column(String(SHA256_LEN), primary_key=True)
    #: Path of the stored file, relative to the store's root.
    stored_path: Mapped[str] = mapped_column(String(200))
    #: ``raw``, ``png`` (re-encoded, maximum compression), ``webp-lossless``, ``gzip``.
    encoding: Mapped[str] = mapped_column(String(20))
    media_type: Mapped[str] = mapped_column(String(100))
    size_bytes: Mapped[int] = mapped_column(Integer)
    stored_bytes: Mapped[int] = mapped_column(Integer)
    width: Mapped[int | None] = mapped_column(Integer)
    height: Mapped[int | None] = mapped_column(Integer)
    pixels_sha256: Mapped[str | None] = mapped_column(String(SHA256_LEN))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


# -- inspections -----------------------------------------------------------------------------
class Inspection(Base):
    """One imported run folder. Never changed after import (a changed run is refused)."""

    __tablename__ = "inspections"
    __table_args__ = (Index("ix_inspections_culvert_seq", "culvert_id", "seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    culvert_id: Mapped[str] = mapped_column(ForeignKey("culverts.id", ondelete="RESTRICT"))
    mission_id: Mapped[str] = mapped_column(String(200), unique=True)
    #: The run folder's name when it was imported.
    run_name: Mapped[str] = mapped_column(String(200))
    #: Position among the culvert's inspections by start time (0 = the reference run).
    seq: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime | None]
    imported_at: Mapped[datetime] = mapped_column(default=utcnow)
    imported_by: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"))
    #: sha256 over the sorted (path, sha256) list of the run's files: its identity.
    manifest_sha256: Mapped[str] = mapped_column(String(SHA256_LEN))
    status: Mapped[str] = mapped_column(String(32), default="completed")
    scene: Mapped[str | None] = mapped_column(String(100))
    length_covered_m: Mapped[float | None] = mapped_column(Float)
    #: The culvert circle the tracking used (and where it came from).
    radius_m: Mapped[float] = mapped_column(Float)
    center_y_m: Mapped[float] = mapped_column(Float, default=0.0)
    center_z_m: Mapped[float] = mapped_column(Float, default=0.0)
    circle_source: Mapped[str] = mapped_column(String(200), default="")
    #: x of this run against the culvert's reference x (x_run = x_ref + offset_m).
    offset_m: Mapped[float] = mapped_column(Float, default=0.0)
    offset: Mapped[dict[str, Any]] = mapped_column(default=dict)
    n_findings: Mapped[int] = mapped_column(Integer, default=0)
    n_frames: Mapped[int] = mapped_column(Integer, default=0)
    n_closeups: Mapped[int] = mapped_column(Integer, default=0)
    #: Bytes of the run folder's files, and bytes this import added to the blob store.
    run_bytes: Mapped[int] = mapped_column(Integer, default=0)
    store_bytes_added: Mapped[int] = mapped_column(Integer, default=0)
    mission: Mapped[dict[str, Any]] = mapped_column(default=dict)
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)
    #: Notes of the reading and the tracking (what was missing or odd).
    notes: Mapped[list[Any]] = mapped_column(default=list)
    #: Per-status track counts of this inspection ({"new": 1, "grown": 2, ...}).
    track_counts: Mapped[dict[str, Any]] = mapped_column(default=dict)

    culvert: Mapped[Culvert] = relationship(back_populates="inspections")
    files: Mapped[list[InspectionFile]] = relationship(
        back_populates="inspection", cascade="all, delete-orphan", order_by="InspectionFile.path"
    )
    findings: Mapped[list[Finding]] = relationship(
        back_populates="inspection", cascade="all, delete-orphan", order_by="Finding.x_m"
    )
    frames: Mapped[list[Frame]] = relationship(
        back_populates="inspection", cascade="all, delete-orphan", order_by="Frame.path"
    )
    closeups: Mapped[list[Closeup]] = relationship(
        back_populates="inspection", cascade="all, delete-orphan", order_by="Closeup.path"
    )


class InspectionFile(Base):
    """Every file of the run folder as imported (derived outputs such as report.html aside)."""

    __tablename__ = "inspection_files"
    __table_args__ = (UniqueConstraint("inspection_id", "path"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id", ondelete="CASCADE"))
    path: Mapped[str] = mapped_column(String(500))
    sha256: Mapped[str] = mapped_column(ForeignKey("blobs.sha256"), index=True)
    size_bytes: Mapped[int] = mapped_column(Integer)

    inspection: Mapped[Inspection] = relationship(back_populates="files")
    blob: Mapped[Blob] = relationship()


class Frame(Base):
    """A camera-1 frame with the pose it was taken at (``T_S_C``, 4x4 row-major in the run's
    CCF) and its camera (``width``, ``height``, ``fx``, ``fy``, ``cx``, ``cy``)."""

    __tablename__ = "frames"
    __table_args__ = (UniqueConstraint("inspection_id", "path"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id", ondelete="CASCADE"))
    path: Mapped[str] = mapped_column(String(500))
    sha256: Mapped[str | None] = mapped_column(ForeignKey("blobs.sha256"), index=True)
    waypoint: Mapped[int | None] = mapped_column(Integer)
    x_m: Mapped[float | None] = mapped_column(Float)
    #: Whether a proposer answered on it (only then it counts as having looked at the wall).
    answered: Mapped[bool] = mapped_column(Boolean, default=True)
    T_S_C: Mapped[list[Any] | None] = mapped_column(JSON)
    camera: Mapped[dict[str, Any] | None] = mapped_column(JSON)

    inspection: Mapped[Inspection] = relationship(back_populates="frames")


class Closeup(Base):
    """A camera-2 close-up; the findings it shows are in :class:`FindingCloseup`."""

    __tablename__ = "closeups"
    __table_args__ = (UniqueConstraint("inspection_id", "path"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id", ondelete="CASCADE"))
    path: Mapped[str] = mapped_column(String(500))
    sha256: Mapped[str | None] = mapped_column(ForeignKey("blobs.sha256"), index=True)
    pan_deg: Mapped[float | None] = mapped_column(Float)
    tilt_deg: Mapped[float | None] = mapped_column(Float)
    x_m: Mapped[float | None] = mapped_column(Float)
    T_S_C: Mapped[list[Any] | None] = mapped_column(JSON)
    camera: Mapped[dict[str, Any] | None] = mapped_column(JSON)

    inspection: Mapped[Inspection] = relationship(back_populates="closeups")


class Finding(Base):
    """One finding of an inspection; ``data`` is its findings.json entry, complete."""

    __tablename__ = "findings"
    __table_args__ = (
        UniqueConstraint("inspection_id", "finding_key"),
        # Revision 0003: the reviewer metrics read a finding's scene without its wide row.
        Index("ix_findings_id_scene", "id", "inspection_id", "scene"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id", ondelete="CASCADE"))
    #: The finding's id in findings.json (``W03-R2``).
    finding_key: Mapped[str] = mapped_column(String(100))
    #: The review scene (proposal frame, ``W03``) it belongs to.
    scene: Mapped[str] = mapped_column(String(100))
    waypoint: Mapped[int | None] = mapped_column(Integer)
    label: Mapped[str | None] = mapped_column(String(32))
    kind: Mapped[str] = mapped_column(String(32), index=True)
    description: Mapped[str | None] = mapped_column(Text)
    rationale: Mapped[str] = mapped_column(Text, default="")
    confidence: Mapped[float | None] = mapped_column(Float)
    x_m: Mapped[float | None] = mapped_column(Float)
    clock: Mapped[float | None] = mapped_column(Float)
    clock_label: Mapped[str | None] = mapped_column(String(32))
    x_min_m: Mapped[float | None] = mapped_column(Float)
    x_max_m: Mapped[float | None] = mapped_column(Float)
    angle_start_rad: Mapped[float | None] = mapped_column(Float)
    angle_end_rad: Mapped[float | None] = mapped_column(Float)
    size_along_m: Mapped[float | None] = mapped_column(Float)
    size_around_m: Mapped[float | None] = mapped_column(Float)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)

    inspection: Mapped[Inspection] = relationship(back_populates="findings")
    closeups: Mapped[list[Closeup]] = relationship(secondary="finding_closeups")


class FindingCloseup(Base):
    __tablename__ = "finding_closeups"

    finding_id: Mapped[int] = mapped_column(
        ForeignKey("findings.id", ondelete="CASCADE"), primary_key=True
    )
    closeup_id: Mapped[int] = mapped_column(
        ForeignKey("closeups.id", ondelete="CASCADE"), primary_key=True
    )


# -- defect tracks ---------------------------------------------------------------------------
class Track(Base):
    """A wall patch of one culvert followed through its inspections. The patch is the latest
    seen one, in the culvert's reference x; ``status`` is that of the latest inspection."""

    __tablename__ = "tracks"
    __table_args__ = (UniqueConstraint("culvert_id", "track_key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    culvert_id: Mapped[str] = mapped_column(ForeignKey("culverts.id", ondelete="CASCADE"))
    #: ``T01``, ``T02``, ... in order of appearance.
    track_key: Mapped[str] = mapped_column(String(16))
    first_seq: Mapped[int] = mapped_column(Integer)
    last_seen_seq: Mapped[int | None] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(20))
    kind: Mapped[str | None] = mapped_column(String(32))
    label: Mapped[str | None] = mapped_column(String(32))
    x_min_m: Mapped[float] = mapped_column(Float)
    x_max_m: Mapped[float] = mapped_column(Float)
    angle_start_rad: Mapped[float] = mapped_column(Float)
    angle_end_rad: Mapped[float] = mapped_column(Float)
    clock: Mapped[float | None] = mapped_column(Float)
    ever_confirmed: Mapped[bool] = mapped_column(Boolean, default=False)
    area_growth_since_first: Mapped[float | None] = mapped_column(Float)

    entries: Mapped[list[TrackEntry]] = relationship(
        back_populates="track", cascade="all, delete-orphan", order_by="TrackEntry.seq"
    )


class TrackEntry(Base):
    """A track in one inspection (``report.history.TrackEntry``; ``data`` is its JSON)."""

    __tablename__ = "track_entries"
    __table_args__ = (
        UniqueConstraint("track_id", "inspection_id"),
        # Revision 0002: an inspection's tracks (its wall map, the rewind of an out-of-order
        # import, ON DELETE CASCADE on PostgreSQL) and a finding's track, without a scan.
        Index("ix_track_entries_inspection_id", "inspection_id"),
        Index("ix_track_entries_finding_id", "finding_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    track_id: Mapped[int] = mapped_column(ForeignKey("tracks.id", ondelete="CASCADE"))
    inspection_id: Mapped[int] = mapped_column(ForeignKey("inspections.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)
    status: Mapped[str] = mapped_column(String(20))
    finding_id: Mapped[int | None] = mapped_column(ForeignKey("findings.id", ondelete="SET NULL"))
    label: Mapped[str | None] = mapped_column(String(32))
    kind: Mapped[str | None] = mapped_column(String(32))
    x_ref_m: Mapped[float | None] = mapped_column(Float)
    clock: Mapped[float | None] = mapped_column(Float)
    #: The seen patch in the culvert's reference x (None where not seen).
    x_min_m: Mapped[float | None] = mapped_column(Float)
    x_max_m: Mapped[float | None] = mapped_column(Float)
    angle_start_rad: Mapped[float | None] = mapped_column(Float)
    angle_end_rad: Mapped[float | None] = mapped_column(Float)
    area_m2: Mapped[float | None] = mapped_column(Float)
    area_ratio: Mapped[float | None] = mapped_column(Float)
    coverage: Mapped[float | None] = mapped_column(Float)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)

    track: Mapped[Track] = relationship(back_populates="entries")


# -- reviews ---------------------------------------------------------------------------------
class FindingReview(Base):
    """A reviewer's verdict on one finding (one of :data:`VERDICTS`) and the 1-3 score of its
    description (the paper's RAR and DDS)."""

    __tablename__ = "finding_reviews"
    __table_args__ = (
        UniqueConstraint("reviewer_id", "finding_id"),
        # Revision 0003: the reviewer metrics sum verdicts and scores from this index alone.
        Index(
            "ix_finding_reviews_metrics",
            "finding_id",
            "reviewer_id",
            "verdict",
            "description_score",
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    finding_id: Mapped[int] = mapped_column(
        ForeignKey("findings.id", ondelete="CASCADE"), index=True
    )
    reviewer_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    verdict: Mapped[str] = mapped_column(String(32))
    description_score: Mapped[int | None] = mapped_column(Integer)
    comment: Mapped[str] = mapped_column(Text, default="")
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class SceneReview(Base):
    """A reviewer's answer to "significant defects missed?" for one scene of an inspection
    (the paper's CC)."""

    __tablename__ = "scene_reviews"
    __table_args__ = (
        UniqueConstraint("reviewer_id", "inspection_id", "scene"),
        # Revision 0003: the reviewer metrics read the scene answers from this index alone.
        Index("ix_scene_reviews_metrics", "reviewer_id", "inspection_id", "scene", "missed"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    inspection_id: Mapped[int] = mapped_column(
        ForeignKey("inspections.id", ondelete="CASCADE"), index=True
    )
    scene: Mapped[str] = mapped_column(String(100))
    reviewer_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    missed: Mapped[bool] = mapped_column(Boolean)
    comment: Mapped[str] = mapped_column(Text, default="")
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


#: The sums' foreign keys are checked at commit (revision 0004 says why).
DEFERRED: dict[str, Any] = {"deferrable": True, "initially": "DEFERRED"}


class ReviewSums(Base):
    """Running sums of one reviewer's answers in one scene of an inspection: the counts and
    sums of which the scene's RAR, CC and DDS are ratios (revision 0004). Kept by database
    triggers on the review tables (and on ``users`` for the group) in the transaction of
    every change; never written by the application. ``agreed_halves`` counts Confirmed 2 and
    Partially Confirmed 1, so every sum is an integer and adds and subtracts exactly."""

    __tablename__ = "review_sums"
    __table_args__ = (
        Index("ix_review_sums_inspection_id", "inspection_id", "scene"),
        # The reviewers' means add up their rows by counts, from this index alone.
        Index(
            "ix_review_sums_reviewer_counts",
            "reviewer_id",
            "rois",
            "descriptions",
            "agreed_halves",
            "score_sum",
            "scene_answers",
            "missed",
        ),
    )

    reviewer_id: Mapped[int] = mapped_column(
        ForeignKey("users.id", ondelete="CASCADE", **DEFERRED), primary_key=True
    )
    inspection_id: Mapped[int] = mapped_column(
        ForeignKey("inspections.id", ondelete="CASCADE", **DEFERRED), primary_key=True
    )
    scene: Mapped[str] = mapped_column(String(100), primary_key=True)
    #: The reviewer's group as the metrics name it (``ungrouped`` for none), kept current.
    reviewer_group: Mapped[str] = mapped_column(String(50))
    rois: Mapped[int] = mapped_column(Integer, server_default="0")
    agreed_halves: Mapped[int] = mapped_column(Integer, server_default="0")
    descriptions: Mapped[int] = mapped_column(Integer, server_default="0")
    score_sum: Mapped[int] = mapped_column(Integer, server_default="0")
    scene_answers: Mapped[int] = mapped_column(Integer, server_default="0")
    missed: Mapped[int] = mapped_column(Integer, server_default="0")


class ReviewGroupSums(Base):
    """The same sums per reviewer group and scene (the sum of its reviewers' rows of
    :class:`ReviewSums`, passed on by a trigger on that table): what the per-scene and
    per-group metrics read."""

    __tablename__ = "review_group_sums"
    __table_args__ = (Index("ix_review_group_sums_inspection_id", "inspection_id"),)

    reviewer_group: Mapped[str] = mapped_column(String(50), primary_key=True)
    inspection_id: Mapped[int] = mapped_column(
        ForeignKey("inspections.id", ondelete="CASCADE", **DEFERRED), primary_key=True
    )
    scene: Mapped[str] = mapped_column(String(100), primary_key=True)
    rois: Mapped[int] = mapped_column(Integer, server_default="0")
    agreed_halves: Mapped[int] = mapped_column(Integer, server_default="0")
    descriptions: Mapped[int] = mapped_column(Integer, server_default="0")
    score_sum: Mapped[int] = mapped_column(Integer, server_default="0")
    scene_answers: Mapped[int] = mapped_column(Integer, server_default="0")
    missed: Mapped[int] = mapped_column(Integer, server_default="0")


class ReviewMetricsVersion(Base):
    """One row whose ``version`` the database counts up on every change of
    :class:`ReviewGroupSums` (revision 0006's triggers): the review metrics' fingerprint,
    read in one lookup however many reviews the archive holds."""

    __tablename__ = "review_metrics_version"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(BigInteger, server_default="0")
