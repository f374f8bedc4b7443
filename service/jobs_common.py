"""Helpers shared by the routers that create jobs (reconstruct, blend, edit)."""

from __future__ import annotations

import hashlib
import uuid

from fastapi import Response
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from db.models import Job, JobInput, JobResult, JobStatus

from .deps import Principal
from .errors import ApiError
from .schemas import JobAccepted, job_links

__all__ = ["request_fingerprint", "create_job", "accepted", "get_job_or_404", "succeeded_result"]


def request_fingerprint(*parts: bytes | str | None) -> str:
    """A hash of a request's content: an Idempotency-Key must always name the same one."""
    digest = hashlib.sha256()
    for part in parts:
        data = b"" if part is None else part.encode() if isinstance(part, str) else part
        digest.update(len(data).to_bytes(8, "little"))
        digest.update(data)
    return digest.hexdigest()


def _existing(session: Session, principal: Principal, idempotency_key: str,
              fingerprint: str) -> Job | None:
    job = session.scalars(select(Job).where(Job.client_key_hash == principal.key_hash,
                                            Job.idempotency_key == idempotency_key)).first()
    if job is not None and job.request_hash != fingerprint:
        raise ApiError(409, "idempotency_conflict",
                       "this Idempotency-Key was already used for a different request")
    return job


def create_job(session: Session, principal: Principal, *, kind: str, options: dict,
               params: dict, camera: dict | None, callback_url: str | None,
               inputs: dict[str, bytes], idempotency_key: str | None, fingerprint: str,
               max_attempts: int) -> tuple[Job, bool]:
    """Insert a queued job with its uploads; ``(job, created)``.

    With an ``idempotency_key`` already used by the same API key for the same request,
    the existing job is returned (``created`` False); for another request, 409.
    """
    if idempotency_key is not None:
        if not 1 <= len(idempotency_key) <= 255:
            raise ApiError(422, "invalid_request", "Idempotency-Key must be 1-255 characters")
        existing = _existing(session, principal, idempotency_key, fingerprint)
        if existing is not None:
            return existing, False
    job = Job(id=str(uuid.uuid4()), kind=kind, status=JobStatus.QUEUED, options=options,
              params=params, camera=camera, callback_url=callback_url,
              client_key_hash=principal.key_hash, idempotency_key=idempotency_key,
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
        existing = _existing(session, principal, idempotency_key, fingerprint)
        if existing is None:
            raise
        return existing, False
    return job, True


def accepted(response: Response, job: Job, created: bool) -> JobAccepted:
    """The 202 body of a submitted job; sets ``Location`` (and ``Idempotent-Replayed`` when
    ``create_job`` returned an existing job for a retried Idempotency-Key)."""
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    return JobAccepted(id=job.id, status=job.status, links=job_links(job.id, False))


def get_job_or_404(session: Session, job_id: str) -> Job:
    job = session.get(Job, job_id) if len(job_id) <= 36 else None
    if job is None:
        raise ApiError(404, "unknown_job", f"no job with id {job_id!r}")
    return job


def succeeded_result(session: Session, job_id: str) -> JobResult:
    """The stored result of a succeeded job (404 unknown job, 409 not succeeded)."""
    job = get_job_or_404(session, job_id)
    if job.status != JobStatus.SUCCEEDED:
        raise ApiError(409, "job_not_ready",
                       f"job {job_id} is {job.status}; results exist once it has succeeded",
                       details={"status": job.status})
    result = session.get(JobResult, job_id)
    if result is None:  # pragma: no cover - written in the same transaction as the status
        raise ApiError(409, "job_not_ready", f"job {job_id} has no stored result")
    return result
