"""The job queue: the ``jobs`` table, claimed atomically, held by renewable leases.

A worker *claims* the oldest runnable job in one transaction (PostgreSQL
``SELECT ... FOR UPDATE SKIP LOCKED``; SQLite ``BEGIN IMMEDIATE``): a job is runnable
when it is queued and due, or running with an expired lease (its worker died). The
claim increments ``attempts`` and sets ``lease_owner``; the pair ``(lease_owner,
attempts)`` fences every later write, so a worker that lost its lease can never
overwrite the job's state or store a result (:func:`complete_job` returns ``False``).

Every transaction here that writes runs in ``db.write_sessions`` (``BEGIN IMMEDIATE`` on
SQLite). A deferred SQLite transaction that reads and then writes fails at once with
"database is locked" (``SQLITE_BUSY_SNAPSHOT``, no busy wait) when another process
committed in between; with two workers that happened to heartbeats, progress reports
and ``complete_job``, and a worker whose ``complete_job`` failed left its job to wait
for the lease to expire.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from typing import Any

from sqlalchemy import delete, func, or_, select, update
from sqlalchemy.orm import Session

from .engine import Database
from .models import Job, JobAttempt, JobInput, JobResult, JobStatus, WorkerHeartbeat, utcnow

__all__ = [
    "ClaimedJob",
    "claim_job",
    "renew_lease",
    "report_progress",
    "complete_job",
    "fail_job",
    "release_job",
    "finish_cancelled",
    "cancel_job",
    "beat",
    "retry_delay",
]


@dataclass(frozen=True)
class ClaimedJob:
    """What a worker needs of the job it holds (a snapshot taken at claim time)."""

    id: str
    kind: str
    attempt: int
    max_attempts: int
    options: dict[str, Any]
    params: dict[str, Any]
    camera: dict[str, Any] | None
    callback_url: str | None
    timings: dict[str, Any]
    tenant: str = ""
    #: Taken over from a worker whose lease had expired (that run was lost).
    recovered: bool = False


def retry_delay(attempt: int, base_seconds: float) -> float:
    """Exponential backoff before retry number ``attempt`` (1-based): base * 2**(a-1)."""
    return base_seconds * 2.0 ** max(attempt - 1, 0)


def _fence(job_id: str, worker_id: str, attempt: int):
    return (Job.id == job_id, Job.lease_owner == worker_id, Job.attempts == attempt,
            Job.status == JobStatus.RUNNING)


def _close_attempt(session: Session, job_id: str, attempt: int, outcome: str,
                   error_code: str | None = None) -> None:
    session.execute(
        update(JobAttempt)
        .where(JobAttempt.job_id == job_id, JobAttempt.attempt == attempt,
               JobAttempt.ended_at.is_(None))
        .values(ended_at=utcnow(), outcome=outcome, error_code=error_code)
    )


def claim_job(db: Database, worker_id: str, lease_seconds: float) -> ClaimedJob | None:
    """Claim a runnable job for ``worker_id``, or ``None`` when there is none.

    The tenant is chosen first (:func:`_tenants_in_claim_order`: least recent use of
    the workers, then round robin), then that tenant's oldest runnable job.

    Parameters
    ----------
    db : Database
    worker_id : str
        The claiming worker (also its lease owner name).
    lease_seconds : float
        How long the claim holds without a heartbeat, in seconds.

    Returns
    -------
    ClaimedJob or None
    """
    now = utcnow()
    runnable = or_(
        (Job.status == JobStatus.QUEUED) & (Job.run_after <= now),
        (Job.status == JobStatus.RUNNING) & (Job.lease_expires_at < now),
    )
    with db.write_sessions() as session, session.begin():
        job = None
        for tenant in _tenants_in_claim_order(session, runnable, now):
            query = (select(Job).where(runnable, Job.tenant == tenant)
                     .order_by(Job.run_after, Job.created_at).limit(1))
            if db.dialect == "postgresql":
                query = query.with_for_update(skip_locked=True)
            job = session.scalars(query).first()
            if job is not None:
                break
        if job is None:
            return None
        recovered = job.status == JobStatus.RUNNING
        if recovered:
            # Its worker stopped heartbeating: that attempt is lost.
            _close_attempt(session, job.id, job.attempts, "lost", "worker_lost")
            if job.attempts >= job.max_attempts:
                _finish(session, job, JobStatus.FAILED, "worker_lost",
                        f"the job's worker stopped responding {job.attempts} times")
                return None
        job.status = JobStatus.RUNNING
        job.attempts += 1
        job.lease_owner = worker_id
        job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
        job.started_at = job.started_at or now
        job.stage = None
        job.progress = 0.0
        session.add(JobAttempt(job_id=job.id, attempt=job.attempts, worker_id=worker_id,
                               started_at=now))
        return ClaimedJob(
            id=job.id, kind=job.kind, attempt=job.attempts, max_attempts=job.max_attempts,
            options=dict(job.options or {}), params=dict(job.params or {}),
            camera=job.camera, callback_url=job.callback_url, timings=dict(job.timings or {}),
            tenant=job.tenant, recovered=recovered,
        )


#: How far back a tenant's use of the workers counts when choosing whom to serve next.
FAIR_SHARE_WINDOW = dt.timedelta(minutes=5)


def _tenants_in_claim_order(session: Session, runnable, now: dt.datetime) -> list[str]:
    """Tenants with runnable jobs, the one to serve first first (fair share).

    Least recent use of the workers first: the jobs of the tenant started within
    :data:`FAIR_SHARE_WINDOW`, plus its jobs running now; among equals, the one whose
    latest job started longest ago (round robin). A tenant that submits a few jobs is
    served as soon as a worker frees, however many jobs another tenant has queued, and
    two busy tenants alternate.
    """
    tenants = list(session.scalars(select(Job.tenant).where(runnable).distinct()))
    if len(tenants) <= 1:
        return tenants
    recent = now - FAIR_SHARE_WINDOW
    used = dict(session.execute(
        select(Job.tenant, func.count()).where(
            Job.tenant.in_(tenants),
            (Job.started_at >= recent) | ((Job.status == JobStatus.RUNNING)
                                          & (Job.lease_expires_at >= now)))
        .group_by(Job.tenant)).all())
    latest = dict(session.execute(
        select(Job.tenant, func.max(Job.started_at)).where(Job.tenant.in_(tenants))
        .group_by(Job.tenant)).all())
    never = dt.datetime.min.replace(tzinfo=dt.UTC)
    return sorted(tenants, key=lambda t: (used.get(t, 0), latest.get(t) or never, t))


def renew_lease(db: Database, job: ClaimedJob, worker_id: str, lease_seconds: float) -> bool:
    """Extend the lease; ``False`` when this worker no longer holds the job."""
    with db.write_sessions() as session, session.begin():
        result = session.execute(
            update(Job)
            .where(*_fence(job.id, worker_id, job.attempt))
            .values(lease_expires_at=utcnow() + dt.timedelta(seconds=lease_seconds))
        )
        return result.rowcount == 1


def report_progress(db: Database, job: ClaimedJob, worker_id: str, stage: str,
                    progress: float, timings: dict[str, float]) -> tuple[bool, bool]:
    """Store the stage and progress; returns ``(still_held, cancel_requested)``."""
    with db.write_sessions() as session, session.begin():
        result = session.execute(
            update(Job)
            .where(*_fence(job.id, worker_id, job.attempt))
            .values(stage=stage, progress=float(min(max(progress, 0.0), 1.0)), timings=timings)
        )
        if result.rowcount != 1:
            return False, False
        cancel = session.scalar(select(Job.cancel_requested).where(Job.id == job.id))
        return True, bool(cancel)


def _finish(session: Session, job: Job, status: JobStatus, error_code: str | None = None,
            error_message: str | None = None) -> None:
    job.status = status
    job.error_code = error_code
    job.error_message = error_message
    job.finished_at = utcnow()
    job.lease_owner = None
    job.lease_expires_at = None
    if status == JobStatus.SUCCEEDED:
        job.progress = 1.0
    # The upload was kept for retries; it is not needed once the job has ended.
    session.execute(delete(JobInput).where(JobInput.job_id == job.id))


def _held(session: Session, job: ClaimedJob, worker_id: str) -> Job | None:
    return session.scalars(select(Job).where(*_fence(job.id, worker_id, job.attempt))).first()


def complete_job(db: Database, job: ClaimedJob, worker_id: str, *, strands_npz: bytes,
                 hsd_json: str, camera: dict | None, n_strands: int, n_points: int,
                 timings: dict[str, float], chs_version: int | None) -> bool:
    """Store the result and mark the job succeeded, atomically (one transaction).

    Returns ``False`` (and stores nothing) when the worker lost the job meanwhile.
    """
    with db.write_sessions() as session, session.begin():
        row = _held(session, job, worker_id)
        if row is None:
            return False
        session.execute(delete(JobResult).where(JobResult.job_id == job.id))
        session.add(JobResult(job_id=job.id, strands_npz=strands_npz, hsd_json=hsd_json,
                              camera=camera, n_strands=n_strands, n_points=n_points))
        row.timings = timings
        row.stage = "done"
        row.chs_version = chs_version
        _finish(session, row, JobStatus.SUCCEEDED)
        _close_attempt(session, job.id, job.attempt, "succeeded")
        session.execute(update(WorkerHeartbeat).where(WorkerHeartbeat.id == worker_id)
                        .values(jobs_done=WorkerHeartbeat.jobs_done + 1))
        return True


def fail_job(db: Database, job: ClaimedJob, worker_id: str, *, code: str, message: str,
             retryable: bool, backoff_seconds: float, timings: dict[str, float]) -> str | None:
    """Record a failure: retry later (``"queued"``) or end ``"failed"``; ``None`` if lost."""
    with db.write_sessions() as session, session.begin():
        row = _held(session, job, worker_id)
        if row is None:
            return None
        row.timings = timings
        if retryable and row.attempts < row.max_attempts:
            row.status = JobStatus.QUEUED
            row.error_code, row.error_message = code, message
            row.lease_owner = None
            row.lease_expires_at = None
            row.run_after = utcnow() + dt.timedelta(
                seconds=retry_delay(row.attempts, backoff_seconds))
            _close_attempt(session, job.id, job.attempt, "retry", code)
            return JobStatus.QUEUED
        _finish(session, row, JobStatus.FAILED, code, message)
        _close_attempt(session, job.id, job.attempt, "failed", code)
        return JobStatus.FAILED


def release_job(db: Database, job: ClaimedJob, worker_id: str) -> bool:
    """Give a held job back to the queue unfinished (worker shutting down)."""
    with db.write_sessions() as session, session.begin():
        row = _held(session, job, worker_id)
        if row is None:
            return False
        row.status = JobStatus.QUEUED
        row.attempts -= 1  # a shutdown is not a failed attempt
        row.lease_owner = None
        row.lease_expires_at = None
        row.stage = None
        row.progress = 0.0
        session.execute(delete(JobAttempt).where(JobAttempt.job_id == job.id,
                                                 JobAttempt.attempt == job.attempt))
        return True


def finish_cancelled(db: Database, job: ClaimedJob, worker_id: str) -> bool:
    """End a held job ``cancelled`` (its cancellation was seen between two stages)."""
    with db.write_sessions() as session, session.begin():
        row = _held(session, job, worker_id)
        if row is None:
            return False
        _finish(session, row, JobStatus.CANCELLED, "cancelled", "the job was cancelled")
        _close_attempt(session, job.id, job.attempt, "cancelled")
        return True


def cancel_job(session: Session, job: Job) -> None:
    """Cancel a queued job now, or ask the worker of a running one to stop."""
    if job.status == JobStatus.QUEUED:
        _finish(session, job, JobStatus.CANCELLED, "cancelled", "the job was cancelled")
    elif job.status == JobStatus.RUNNING:
        job.cancel_requested = True


def beat(db: Database, worker_id: str, *, hostname: str, pid: int, current_job: str | None,
         chs_version: int | None) -> None:
    """Upsert the worker's heartbeat row."""
    with db.write_sessions() as session, session.begin():
        row = session.get(WorkerHeartbeat, worker_id)
        if row is None:
            session.add(WorkerHeartbeat(id=worker_id, hostname=hostname, pid=pid,
                                        current_job=current_job, chs_version=chs_version))
        else:
            row.last_seen = utcnow()
            row.current_job = current_job
            row.chs_version = chs_version
        # Rows of workers gone for a day are history, not capacity: drop them.
        session.execute(delete(WorkerHeartbeat).where(
            WorkerHeartbeat.last_seen < utcnow() - dt.timedelta(days=1)))
