"""``/v1/hairstyles``: blend and edit the HSDs of finished jobs (thesis ch. 6), as jobs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from sqlalchemy.orm import Session

from db import jobs as job_store
from db.callbacks import validate_callback_url

from ..deps import IdempotencyKey, Principal, UserDep, WriteSessionDep
from ..errors import ApiError
from ..schemas import BlendRequest, EditRequest, ErrorResponse, JobAccepted
from .jobs import RATE_LIMIT_RESPONSE, accepted, quota_of

__all__ = ["router"]

router = APIRouter(prefix="/v1/hairstyles", tags=["hairstyles"])

_ERRORS = {401: {"model": ErrorResponse}, 404: {"model": ErrorResponse},
           409: {"model": ErrorResponse}, 422: {"model": ErrorResponse},
           **RATE_LIMIT_RESPONSE}


def _check_diffusion(body) -> None:
    """Build the worker's ``DiffusionOptions`` now: what it refuses is a 422 here."""
    from struct2hair.diffusion import DiffusionOptions

    DiffusionOptions(n_strands=body.n_strands, seed=body.seed)


@dataclass(frozen=True)
class _Submission:
    """What a hairstyle job request brings besides its body (one dependency for both)."""

    request: Request
    response: Response
    session: Session
    principal: Principal
    idempotency_key: str | None

    def succeeded_result(self, job_id: str):
        """The finished result of the caller's job ``job_id`` (404 / 409 otherwise)."""
        return job_store.succeeded_result(self.session, job_id, self.principal.scope)

    def queue(self, kind: str, body) -> JobAccepted:
        """Validate ``body``'s callback and diffusion options and queue a ``kind`` job."""
        settings = self.request.app.state.settings
        if body.callback_url is not None:
            validate_callback_url(body.callback_url, settings)
        _check_diffusion(body)
        params = body.model_dump(mode="json", exclude={"callback_url"})
        fingerprint = job_store.request_fingerprint(kind, json.dumps(params, sort_keys=True),
                                                    body.callback_url)
        job, created = job_store.create_job(
            self.session, self.principal.tenant, self.principal.key_hash, kind=kind,
            options={}, params=params, camera=None, callback_url=body.callback_url,
            inputs={}, idempotency_key=self.idempotency_key, fingerprint=fingerprint,
            max_attempts=settings.max_attempts, quota=quota_of(settings))
        return accepted(self.response, job, created)


def _submission(request: Request, response: Response, session: WriteSessionDep,
                principal: UserDep, idempotency_key: IdempotencyKey = None) -> _Submission:
    return _Submission(request, response, session, principal, idempotency_key)


SubmissionDep = Annotated[_Submission, Depends(_submission)]


@router.post("/blend", status_code=202, response_model=JobAccepted, responses=_ERRORS,
             summary="Blend the hairstyles of finished jobs")
def blend(body: BlendRequest, submission: SubmissionDep) -> JobAccepted:
    """Weights ``γ`` are normalised to sum to 1 (eq. 6.1); default: equal weights."""
    for job_id in body.jobs:
        submission.succeeded_result(job_id)
    if body.weights is not None:
        if len(body.weights) != len(body.jobs):
            raise ApiError(422, "invalid_weights",
                           f"{len(body.weights)} weights for {len(body.jobs)} jobs")
        if any(not (w >= 0) or w == float("inf") for w in body.weights) \
                or sum(body.weights) <= 0:
            raise ApiError(422, "invalid_weights",
                           "weights must be finite, non-negative and not all zero")
        total = sum(body.weights)
        body = body.model_copy(update={"weights": [w / total for w in body.weights]})
    return submission.queue("blend", body)


@router.post("/edit", status_code=202, response_model=JobAccepted, responses=_ERRORS,
             summary="Cut, extend, curl or add a fringe to a finished job's hairstyle")
def edit(body: EditRequest, submission: SubmissionDep) -> JobAccepted:
    submission.succeeded_result(body.job)
    if body.cut is None and body.extend is None and body.curl is None and not body.fringe:
        raise ApiError(422, "invalid_edit", "ask for at least one of cut, extend, curl, fringe")
    return submission.queue("edit", body)
