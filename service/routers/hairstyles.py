"""``/v1/hairstyles``: blend and edit the HSDs of finished jobs (thesis ch. 6), as jobs."""

from __future__ import annotations

import json

from fastapi import APIRouter, Request, Response

from db import jobs as job_store
from db.callbacks import validate_callback_url

from ..deps import IdempotencyKey, UserDep, WriteSessionDep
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


def _queue(request: Request, response: Response, session, principal, kind: str, body,
           idempotency_key: str | None) -> JobAccepted:
    settings = request.app.state.settings
    if body.callback_url is not None:
        validate_callback_url(body.callback_url, settings)
    _check_diffusion(body)
    params = body.model_dump(mode="json", exclude={"callback_url"})
    fingerprint = job_store.request_fingerprint(kind, json.dumps(params, sort_keys=True),
                                      body.callback_url)
    job, created = job_store.create_job(
        session, principal.tenant, principal.key_hash, kind=kind, options={}, params=params,
        camera=None, callback_url=body.callback_url, inputs={},
        idempotency_key=idempotency_key, fingerprint=fingerprint,
        max_attempts=settings.max_attempts, quota=quota_of(settings))
    return accepted(response, job, created)


@router.post("/blend", status_code=202, response_model=JobAccepted, responses=_ERRORS,
             summary="Blend the hairstyles of finished jobs")
def blend(request: Request, response: Response, body: BlendRequest,
          session: WriteSessionDep,
          principal: UserDep,
          idempotency_key: IdempotencyKey = None,
          ) -> JobAccepted:
    """Weights ``γ`` are normalised to sum to 1 (eq. 6.1); default: equal weights."""
    for job_id in body.jobs:
        job_store.succeeded_result(session, job_id, principal.scope)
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
    return _queue(request, response, session, principal, "blend", body, idempotency_key)


@router.post("/edit", status_code=202, response_model=JobAccepted, responses=_ERRORS,
             summary="Cut, extend, curl or add a fringe to a finished job's hairstyle")
def edit(request: Request, response: Response, body: EditRequest,
         session: WriteSessionDep,
         principal: UserDep,
         idempotency_key: IdempotencyKey = None,
         ) -> JobAccepted:
    job_store.succeeded_result(session, body.job, principal.scope)
    if body.cut is None and body.extend is None and body.curl is None and not body.fringe:
        raise ApiError(422, "invalid_edit", "ask for at least one of cut, extend, curl, fringe")
    return _queue(request, response, session, principal, "edit", body, idempotency_key)
