"""Request and response schemas of the API (pydantic), kept apart from the ORM models."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from db.views import (  # noqa: F401 - part of the API's schemas
    RESULT_FORMATS,
    ErrorBody,
    JobLinks,
    JobView,
    ResultFormat,
    job_links,
    job_view,
)
from struct2hair.diffusion import MAX_STRANDS, MIN_STRANDS
from struct2hair.pipeline import PipelineOptions

__all__ = [
    "RESULT_FORMATS",
    "ResultFormat",
    "ErrorBody",
    "ErrorResponse",
    "JobLinks",
    "JobView",
    "JobAccepted",
    "JobList",
    "BlendRequest",
    "EditRequest",
    "CHSSourceView",
    "CHSView",
    "CHSAppended",
    "Health",
    "Ready",
    "job_view",
    "SEED_BOUNDS",
]

class ErrorResponse(BaseModel):
    error: ErrorBody


class JobAccepted(BaseModel):
    id: str
    status: str
    links: JobLinks


def _bounds(model, name: str) -> dict:
    """The ``ge``/``le`` bounds of ``model``'s field ``name`` (one source for each limit)."""
    out = {}
    for item in model.model_fields[name].metadata:
        for key in ("ge", "le", "gt", "lt"):
            if getattr(item, key, None) is not None:
                out[key] = getattr(item, key)
    return out


#: Bounds of a seed everywhere in the API: the library's ``PipelineOptions.seed``.
SEED_BOUNDS = _bounds(PipelineOptions, "seed")


class JobList(BaseModel):
    """A page of ``GET /v1/jobs``: newest first."""

    jobs: list[JobView]
    next_cursor: str | None = Field(None, description="Pass as ?cursor= for the next page; "
                                    "null on the last page.")


class _JobRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    # The diffusion (struct2hair.diffusion.DiffusionOptions) grows MIN..MAX_STRANDS
    # strands: a request the worker cannot run is refused here with 422.
    n_strands: int = Field(2000, ge=MIN_STRANDS, le=MAX_STRANDS,
                           description="Strands of the result.")
    seed: int = Field(0, **SEED_BOUNDS, description="Seed of every random choice.")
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
    library_version: int | None = Field(
        None, description="Version of the default library the `library` sources come "
        "from (replaced when the service seeds a newer one); 0: from a CHS file; null: "
        "stored before migration 0004.")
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
