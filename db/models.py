"""ORM models (SQLAlchemy 2 typed declarative mapping).

Times are stored as naive UTC and read back as aware UTC (:class:`UTCDateTime`), so
that SQLite and PostgreSQL compare them the same way. Schema changes go through an
Alembic migration in ``db/migrations/versions`` (one per change).
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "Base",
    "UTCDateTime",
    "utcnow",
    "JobStatus",
    "Job",
    "JobInput",
    "JobResult",
    "JobAttempt",
    "WorkerHeartbeat",
    "CHSSource",
    "CHSState",
]


def utcnow() -> dt.datetime:
    """The current time, aware, in UTC."""
    return dt.datetime.now(dt.UTC)


class UTCDateTime(TypeDecorator):
    """A timestamp stored as naive UTC and returned as aware UTC."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetimes are ambiguous; pass an aware UTC time")
        return value.astimezone(dt.UTC).replace(tzinfo=None)

    def process_result_value(self, value, dialect):
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC)


class Base(DeclarativeBase):
    type_annotation_map = {dt.datetime: UTCDateTime, dict[str, Any]: JSON}


class JobStatus(enum.StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def terminal(self) -> bool:
        return self in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


class Job(Base):
    """A job and its place in the queue (the table *is* the queue)."""

    __tablename__ = "jobs"
    __table_args__ = (
        UniqueConstraint("client_key_hash", "idempotency_key", name="uq_jobs_idempotency"),
        Index("ix_jobs_claim", "status", "run_after"),
        Index("ix_jobs_tenant_created", "tenant", "created_at"),
        Index("ix_jobs_tenant_status", "tenant", "status"),
        Index("ix_jobs_tenant_started", "tenant", "started_at"),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED)
    stage: Mapped[str | None] = mapped_column(String(32))
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    run_after: Mapped[dt.datetime] = mapped_column(default=utcnow)
    lease_owner: Mapped[str | None] = mapped_column(String(128))
    lease_expires_at: Mapped[dt.datetime | None]
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    options: Mapped[dict[str, Any]] = mapped_column(default=dict)
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    camera: Mapped[dict[str, Any] | None]
    timings: Mapped[dict[str, Any]] = mapped_column(default=dict)
    error_code: Mapped[str | None] = mapped_column(String(64))
    error_message: Mapped[str | None] = mapped_column(Text)
    callback_url: Mapped[str | None] = mapped_column(Text)
    client_key_hash: Mapped[str] = mapped_column(String(64))
    #: The owner: every read, download, cancel and reference checks it (404 otherwise).
    tenant: Mapped[str] = mapped_column(String(64), default="")
    idempotency_key: Mapped[str | None] = mapped_column(String(255))
    request_hash: Mapped[str | None] = mapped_column(String(64))
    chs_version: Mapped[int | None]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    started_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)

    inputs: Mapped[list[JobInput]] = relationship(
        back_populates="job", cascade="all, delete-orphan", passive_deletes=True
    )


class JobInput(Base):
    """An accepted upload (portrait, trimap, mask), kept until its job ends."""

    __tablename__ = "job_inputs"

    job_id: Mapped[str] = mapped_column(
        ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True
    )
    name: Mapped[str] = mapped_column(String(16), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    job: Mapped[Job] = relationship(back_populates="inputs")


class JobResult(Base):
    """A job's result, stored once: strands (npz) + HSD (JSON); formats are derived."""

    __tablename__ = "job_results"

    job_id: Mapped[str] = mapped_column(
        ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True
    )
    strands_npz: Mapped[bytes] = mapped_column(LargeBinary)
    hsd_json: Mapped[str] = mapped_column(Text)
    camera: Mapped[dict[str, Any] | None]
    n_strands: Mapped[int]
    n_points: Mapped[int]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class JobAttempt(Base):
    """One run of a job by one worker (an audit trail of the queue)."""

    __tablename__ = "job_attempts"
    __table_args__ = (UniqueConstraint("job_id", "attempt", name="uq_job_attempts_attempt"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    attempt: Mapped[int]
    worker_id: Mapped[str] = mapped_column(String(128))
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[dt.datetime | None]
    outcome: Mapped[str | None] = mapped_column(String(16))
    error_code: Mapped[str | None] = mapped_column(String(64))


class WorkerHeartbeat(Base):
    """A worker process's liveness record, refreshed with every heartbeat."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(128), primary_key=True)
    hostname: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int]
    started_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    last_seen: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    current_job: Mapped[str | None] = mapped_column(String(36))
    chs_version: Mapped[int | None]
    jobs_done: Mapped[int] = mapped_column(Integer, default=0)


class CHSSource(Base):
    """The CHS centres of one source (a library hairstyle or an appended HSD), as npz."""

    __tablename__ = "chs_sources"

    name: Mapped[str] = mapped_column(String(255), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    n_centres: Mapped[int]
    arrays_npz: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class CHSState(Base):
    """The CHS index version (one row): bumped on every change of ``chs_sources``."""

    __tablename__ = "chs_state"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[int] = mapped_column(Integer, default=0)
    n_points: Mapped[int | None]
    #: ``struct2hair.library.LIBRARY_VERSION`` of the default library whose hairstyles
    #: the ``library`` sources are; 0 (``chs_store.FROM_FILE``) when they came from a
    #: CHS file (``chs_seed_path``), None when stored before this column (migration
    #: 0004).
    library_version: Mapped[int | None]
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)
