"""Data access for jobs on behalf of a tenant: create, read, list, delete, purge.

Every function here returns ORM objects or raises a domain error (:mod:`db.errors`);
none knows about HTTP. Ownership is enforced here, once: a job of another tenant is
:class:`~db.errors.JobNotFound`, exactly as a job that does not exist, so that a caller
cannot learn that it exists. ``tenant=None`` means an admin, who sees every job.

Limits (:func:`check_quota`) and the retention purge (:func:`purge_expired`) count and
delete in the database itself, so they hold across any number of API nodes and workers.
"""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import json
import uuid
from dataclasses import dataclass

from sqlalchemy import delete, func, select, text, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from .engine import Database
from .errors import IdempotencyConflict, JobFinished, JobNotFound, JobNotReady, QuotaExceeded
from .models import Job, JobAttempt, JobInput, JobResult, JobStatus, utcnow

__all__ = [
    "Quota",
    "request_fingerprint",
    "create_job",
    "get_job",
    "succeeded_result",
    "list_jobs",
    "delete_job",
    "check_quota",
    "purge_expired",
    "ACTIVE_STATUSES",
]

#: Statuses that count against a tenant's ``max_active_jobs``.
ACTIVE_STATUSES = (JobStatus.QUEUED, JobStatus.RUNNING)
_PURGE_LOCK = 0x5348_5055  # PostgreSQL advisory lock: one node purges at a time
_RATE_WINDOW = dt.timedelta(minutes=1)


@dataclass(frozen=True)
class Quota:
    """Per-tenant limits checked at submission."""

    max_active_jobs: int = 20
    max_submissions_per_minute: int = 60


def request_fingerprint(*parts: bytes | str | None) -> str:
    """A hash of a request's content: an Idempotency-Key must always name the same one."""
    digest = hashlib.sha256()
    for part in parts:
        data = b"" if part is None else part.encode() if isinstance(part, str) else part
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return digest.hexdigest()


def _lock_tenant(session: Session, tenant: str) -> None:
    """Serialise one tenant's submissions (the quota check and the insert) on PostgreSQL.

    SQLite write sessions are ``BEGIN IMMEDIATE``: already one writer at a time.
    """
    if session.bind.dialect.name == "postgresql":
        key = int.from_bytes(hashlib.sha256(tenant.encode()).digest()[:8], "big", signed=True)
        session.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": key})


def check_quota(session: Session, tenant: str, quota: Quota, *, now=None) -> None:
    """Raise :class:`~db.errors.QuotaExceeded` when ``tenant`` may not submit a job now.

    Two limits: queued-or-running jobs (``max_active_jobs``) and jobs created in the
    last minute (``max_submissions_per_minute``).
    """
    now = now or utcnow()
    active = session.scalar(select(func.count()).select_from(Job).where(
        Job.tenant == tenant, Job.status.in_(ACTIVE_STATUSES)))
    if active >= quota.max_active_jobs:
        raise QuotaExceeded(
            f"tenant has {active} queued or running jobs (limit {quota.max_active_jobs}); "
            "wait for some to finish", code="too_many_jobs", retry_after=10,
            details={"limit": quota.max_active_jobs, "active": int(active)})
    window = now - _RATE_WINDOW
    recent = session.scalars(select(Job.created_at).where(
        Job.tenant == tenant, Job.created_at > window).order_by(Job.created_at)).all()
    if len(recent) >= quota.max_submissions_per_minute:
        # Room comes back when the oldest submission of the window leaves it.
        free_at = recent[len(recent) - quota.max_submissions_per_minute] + _RATE_WINDOW
        raise QuotaExceeded(
            f"tenant submitted {len(recent)} jobs in the last minute (limit "
            f"{quota.max_submissions_per_minute})", code="rate_limited",
            retry_after=(free_at - now).total_seconds(),
            details={"limit": quota.max_submissions_per_minute})


def _existing(session: Session, tenant: str, idempotency_key: str,
              fingerprint: str) -> Job | None:
    job = session.scalars(select(Job).where(Job.tenant == tenant,
                                            Job.idempotency_key == idempotency_key)).first()
    if job is not None and job.request_hash != fingerprint:
        raise IdempotencyConflict(
            "this Idempotency-Key was already used for a different request")
    return job


def create_job(session: Session, tenant: str, key_hash: str, *, kind: str, options: dict,
               params: dict, camera: dict | None, callback_url: str | None,
               inputs: dict[str, bytes], idempotency_key: str | None, fingerprint: str,
               max_attempts: int, quota: Quota | None = None) -> tuple[Job, bool]:
    """Insert a queued job owned by ``tenant`` with its uploads; ``(job, created)``.

    With an ``idempotency_key`` the tenant already used for the same request, the
    existing job is returned (``created`` False) without counting against the quota;
    for another request, :class:`~db.errors.IdempotencyConflict`.

    Raises
    ------
    QuotaExceeded
        When ``quota`` is given and the tenant is over one of its limits.
    """
    if idempotency_key is not None:
        if not 1 <= len(idempotency_key) <= 255:
            from struct2hair.errors import InputError

            raise InputError("Idempotency-Key must be 1-255 characters", code="invalid_request")
        existing = _existing(session, tenant, idempotency_key, fingerprint)
        if existing is not None:
            return existing, False
    if quota is not None:
        _lock_tenant(session, tenant)
        check_quota(session, tenant, quota)
    job = Job(id=str(uuid.uuid4()), kind=kind, status=JobStatus.QUEUED, options=options,
              params=params, camera=camera, callback_url=callback_url, tenant=tenant,
              client_key_hash=key_hash, idempotency_key=idempotency_key,
              request_hash=fingerprint, max_attempts=max_attempts, timings={})
    job.inputs = [JobInput(name=name, data=data) for name, data in inputs.items()]
    session.add(job)
    try:
        session.commit()
    except IntegrityError:
        # A concurrent retry with the same key won the insert: answer with its job.
        session.rollback()
        if idempotency_key is None:
            raise
        existing = _existing(session, tenant, idempotency_key, fingerprint)
        if existing is None:
            raise
        return existing, False
    return job, True


def get_job(session: Session, job_id: str, tenant: str | None) -> Job:
    """The job ``job_id`` if ``tenant`` owns it (any job for ``tenant=None``, an admin)."""
    job = session.get(Job, job_id) if len(job_id) <= 36 else None
    if job is None or (tenant is not None and job.tenant != tenant):
        raise JobNotFound(f"no job {job_id}", code="unknown_job")
    return job


def succeeded_result(session: Session, job_id: str, tenant: str | None) -> JobResult:
    """The stored result of a succeeded job of ``tenant``."""
    job = get_job(session, job_id, tenant)
    if job.status != JobStatus.SUCCEEDED:
        raise JobNotReady(f"job {job_id} is {job.status}; results exist once it has succeeded",
                          details={"status": job.status})
    result = session.get(JobResult, job_id)
    if result is None:  # pragma: no cover - written in the same transaction as the status
        raise JobNotReady(f"job {job_id} has no stored result")
    return result


def _encode_cursor(job: Job) -> str:
    raw = json.dumps([job.created_at.isoformat(), job.id]).encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _decode_cursor(cursor: str) -> tuple[dt.datetime, str]:
    from struct2hair.errors import InputError

    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4))
        created, job_id = json.loads(raw)
        return dt.datetime.fromisoformat(created), str(job_id)
    except (ValueError, TypeError) as exc:
        raise InputError(f"cursor is not one this API returned: {exc}",
                         code="invalid_cursor") from None


def list_jobs(session: Session, tenant: str | None, *, status: str | None = None,
              limit: int = 50, cursor: str | None = None) -> tuple[list[Job], str | None]:
    """``tenant``'s jobs, newest first, ``limit`` per page; ``(jobs, next_cursor)``.

    ``next_cursor`` (``None`` on the last page) continues after the last job returned;
    jobs created meanwhile never shift a page (the cursor is a position, not an offset).
    """
    query = select(Job)
    if tenant is not None:
        query = query.where(Job.tenant == tenant)
    if status is not None:
        query = query.where(Job.status == status)
    if cursor is not None:
        created, job_id = _decode_cursor(cursor)
        query = query.where((Job.created_at < created)
                            | ((Job.created_at == created) & (Job.id < job_id)))
    rows = list(session.scalars(query.order_by(Job.created_at.desc(), Job.id.desc())
                                .limit(limit + 1)))
    more = len(rows) > limit
    rows = rows[:limit]
    return rows, (_encode_cursor(rows[-1]) if more and rows else None)


def _erase(session: Session, job_ids) -> int:
    """Delete jobs with their uploads, results and attempts; how many jobs went."""
    job_ids = list(job_ids)
    if not job_ids:
        return 0
    for table in (JobInput, JobResult, JobAttempt):
        session.execute(delete(table).where(table.job_id.in_(job_ids)))
    return session.execute(delete(Job).where(Job.id.in_(job_ids))).rowcount


def delete_job(session: Session, job_id: str, tenant: str | None) -> str:
    """Cancel or erase a job of ``tenant``; what happened (the caller commits).

    Returns
    -------
    str
        ``"cancelled"`` (it was queued: ended now, its uploads erased), ``"cancelling"``
        (running: its worker stops at the next stage boundary) or ``"erased"`` (it had
        ended: the job, its portrait, trimap, mask and results are gone).
    """
    from .queue import cancel_job

    job = get_job(session, job_id, tenant)
    if JobStatus(job.status).terminal:
        _erase(session, [job.id])
        return "erased"
    if job.status == JobStatus.RUNNING and job.cancel_requested:
        raise JobFinished(f"job {job_id} is already being cancelled", code="job_cancelling")
    cancel_job(session, job)
    return "cancelled" if job.status == JobStatus.CANCELLED else "cancelling"


def purge_expired(db: Database, *, upload_ttl: float, result_ttl: float,
                  now: dt.datetime | None = None) -> dict[str, int]:
    """Enforce retention: what the purge removed, ``{"uploads": n, "jobs": m}``.

    * A job still unfinished ``upload_ttl`` seconds after it was created ends ``failed``
      (``upload_expired``) and its uploads are erased (a portrait is personal data).
    * A job that ended more than ``result_ttl`` seconds ago is erased with its results.

    Safe to run from every node at once: on PostgreSQL one node at a time purges (an
    advisory lock; the others skip this round), on SQLite the write lock serialises them,
    and the deletes are idempotent.
    """
    now = now or utcnow()
    upload_cutoff = now - dt.timedelta(seconds=upload_ttl)
    result_cutoff = now - dt.timedelta(seconds=result_ttl)
    with db.write_sessions() as session, session.begin():
        if db.dialect == "postgresql" and not session.scalar(
                text("SELECT pg_try_advisory_xact_lock(:k)"), {"k": _PURGE_LOCK}):
            return {"uploads": 0, "jobs": 0}
        stale = session.scalars(select(Job.id).where(
            Job.status.in_(ACTIVE_STATUSES), Job.created_at < upload_cutoff)).all()
        if stale:
            session.execute(delete(JobInput).where(JobInput.job_id.in_(stale)))
            session.execute(update(Job).where(Job.id.in_(stale)).values(
                status=JobStatus.FAILED, error_code="upload_expired",
                error_message=f"the job did not finish within the upload retention "
                              f"({upload_ttl:g} s); its uploads were erased",
                finished_at=now, lease_owner=None, lease_expires_at=None))
        expired = session.scalars(select(Job.id).where(
            Job.finished_at.is_not(None), Job.finished_at < result_cutoff)).all()
        return {"uploads": len(stale), "jobs": _erase(session, expired)}
