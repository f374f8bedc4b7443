"""Request and response schemas of the API (pydantic), kept apart from the ORM models."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "RESULT_FORMATS",
    "ResultFormat",
    "ErrorBody",
    "ErrorResponse",
    "JobLinks",
    "JobView",
    "JobAccepted",
    "BlendRequest",
    "EditRequest",
    "CHSSourceView",
    "CHSView",
    "CHSAppended",
    "Health",
    "Ready",
    "job_view",
]

#: Formats a result can be downloaded in (``GET /v1/jobs/{id}/result.{fmt}``).
RESULT_FORMATS = ("glb", "data", "hair", "obj", "usda")
ResultFormat = Literal["glb", "data", "hair", "obj", "usda"]


class ErrorBody(BaseModel):
    code: str = Field(description="Stable machine-readable code, e.g. no_face, image_too_large.")
    message: str = Field(description="What was wrong, in words.")
    details: Any | None = None


class ErrorResponse(BaseModel):
    error: ErrorBody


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
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    links: JobLinks


class JobAccepted(BaseModel):
    id: str
    status: str
    links: JobLinks


class _JobRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    n_strands: int = Field(2000, ge=1, le=100_000, description="Strands of the result.")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    callback_url: str | None = Field(None, description="POSTed the job's status when it ends.")


class BlendRequest(_JobRequest):
    """Blend the HSDs of finished jobs (thesis §6.1)."""

    jobs: list[str] = Field(min_length=2, max_length=8, description="Ids of succeeded jobs.")
    weights: list[float] | None = Field(
        None, description="One non-negative weight per job (default: equal)."
    )


class EditRequest(_JobRequest):
    """Edit the HSD of a finished job (thesis §6.2), then grow the full hairstyle."""

    job: str = Field(description="Id of a succeeded job.")
    cut: float | None = Field(None, gt=0, le=1, description="Keep this fraction of each stroke.")
    extend: float | None = Field(None, gt=0, le=5,
                                 description="Add this fraction of each stroke's length.")
    curl: float | None = Field(None, gt=0, le=0.05, description="Helix radius, in metres.")
    fringe: bool = Field(False, description="Add a fringe over the forehead.")


class CHSSourceView(BaseModel):
    name: str
    kind: str
    n_centres: int
    created_at: dt.datetime


class CHSView(BaseModel):
    version: int
    n_sources: int
    n_centres: int
    n_points: int | None = Field(None, description="Points per centre.")
    sources: list[CHSSourceView]


class CHSAppended(BaseModel):
    source: str
    kind: str
    n_centres: int
    version: int


class Health(BaseModel):
    status: Literal["ok"]


class Ready(BaseModel):
    ready: bool
    database: bool
    chs_version: int
    chs_centres: int
    workers: int = Field(description="Workers with a recent heartbeat.")


def job_links(job_id: str, succeeded: bool) -> JobLinks:
    base = f"/v1/jobs/{job_id}"
    if not succeeded:
        return JobLinks(self=base)
    result = {fmt: f"{base}/result.{fmt}" for fmt in (*RESULT_FORMATS, "cards.glb")}
    return JobLinks(self=base, result=result,
                    hsd=f"{base}/hsd.json", preview=f"{base}/preview.png")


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
        created_at=job.created_at, started_at=job.started_at, finished_at=job.finished_at,
        links=job_links(job.id, job.status == "succeeded"),
    )
