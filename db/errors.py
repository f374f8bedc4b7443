"""Domain errors of the data-access layer (``db.jobs``): the API maps their codes to HTTP.

They are :class:`~struct2hair.errors.Struct2HairError` subclasses with stable codes, so
that the service's one error handler answers them like every library error.
"""

from __future__ import annotations

from struct2hair.errors import Struct2HairError

__all__ = ["JobNotFound", "JobNotReady", "JobFinished", "IdempotencyConflict",
           "QuotaExceeded"]


class JobNotFound(Struct2HairError):  # noqa: N818 - named as the condition, like KeyError
    """No such job for this caller (also: it belongs to another tenant)."""

    code = "unknown_job"


class JobNotReady(Struct2HairError):  # noqa: N818
    """The job has not succeeded (yet): it has no results."""

    code = "job_not_ready"


class JobFinished(Struct2HairError):  # noqa: N818
    """The job has ended: it cannot be cancelled."""

    code = "job_finished"


class IdempotencyConflict(Struct2HairError):
    """An Idempotency-Key reused for a different request."""

    code = "idempotency_conflict"


class QuotaExceeded(Struct2HairError):
    """A tenant is over one of its limits; ``retry_after`` says when to try again (s)."""

    code = "too_many_jobs"

    def __init__(self, message: str, *, retry_after: float, code: str | None = None,
                 details: dict | None = None):
        self.retry_after = max(1, int(retry_after + 0.999))
        super().__init__(message, code=code,
                         details={**(details or {}), "retry_after": self.retry_after})
