"""The public document of a job (``GET /v1/jobs/{id}`` and end-of-job callbacks).

Shared by the API (responses) and the workers (callback bodies), so that both send the
same document without the worker importing the service.
"""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, Field

__all__ = ["RESULT_FORMATS", "ResultFormat", "ErrorBody", "JobLinks", "JobView", "job_links",
           "job_view"]

#: Formats a result can be downloaded in (``GET /v1/jobs/{id}/result.{fmt}``).
RESULT_FORMATS = ("glb", "data", "hair", "obj", "usda")
ResultFormat = Literal["glb", "data", "hair", "obj", "usda"]


class ErrorBody(BaseModel):
    code: str = Field(description="Stable machine-readable code, e.g. no_face, image_too_large.")
    message: str = Field(description="What was wrong, in words.")
    details: Any | None = None


class JobLinks(BaseModel):
    self: str
    result: dict[str, str] = Field(default_factory=dict, description="Download URL per format.")
    hsd: str | None = None
    preview: str | None = None


class JobView(BaseModel):
    """A job's state as ``GET /v1/jobs/{id}`` returns it."""

    id: str
    kind: Literal["reconstruct", "blend", "edit"]
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    stage: str | None = Field(None, description="Current pipeline stage.")
    progress: float = Field(ge=0.0, le=1.0)
    attempts: int
    max_attempts: int
    timings: dict[str, float] = Field(description="Seconds per finished stage.")
    error: ErrorBody | None = None
    cancel_requested: bool = False
    chs_version: int | None = Field(None, description="CHS index version the result used.")
    tenant: str | None = Field(None, description="The tenant that owns the job.")
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    links: JobLinks


def job_links(job_id: str, succeeded: bool) -> JobLinks:
    base = f"/v1/jobs/{job_id}"
    if not succeeded:
        return JobLinks(self=base)
    # Hair cards are built from the stored strands on request, beside the strand formats.
    result = {fmt: f"{base}/result.{fmt}" for fmt in (*RESULT_FORMATS, "cards.glb")}
    return JobLinks(self=base, result=result, hsd=f"{base}/hsd.json",
                    preview=f"{base}/preview.png")


def job_view(job) -> JobView:
    """The public view of a :class:`db.models.Job`."""
    error = None
    if job.error_code and job.status in ("failed", "cancelled", "queued"):
        error = ErrorBody(code=job.error_code, message=job.error_message or job.error_code)
    return JobView(
        id=job.id, kind=job.kind, status=job.status, stage=job.stage,
        progress=float(job.progress or 0.0), attempts=job.attempts,
        max_attempts=job.max_attempts,
        timings={k: float(v) for k, v in (job.timings or {}).items()}, error=error,
        cancel_requested=bool(job.cancel_requested), chs_version=job.chs_version,
        tenant=getattr(job, "tenant", None),
        created_at=job.created_at, started_at=job.started_at, finished_at=job.finished_at,
        links=job_links(job.id, job.status == "succeeded"),
    )
