"""Struct2Hair's database: the jobs queue, results and the CHS index (SQLAlchemy 2).

One database is the single source of truth of the service: the ``jobs`` table is the
queue, results and uploads live beside their job, and the CHS centres live in
``chs_sources`` with a version in ``chs_state``. SQLite (WAL mode) serves one machine;
PostgreSQL serves any number of API nodes and workers.
"""

from .engine import Database, make_engine, migrate
from .models import (
    Base,
    CHSSource,
    CHSState,
    Job,
    JobAttempt,
    JobInput,
    JobResult,
    JobStatus,
    WorkerHeartbeat,
)

__all__ = [
    "Base",
    "CHSSource",
    "CHSState",
    "Database",
    "Job",
    "JobAttempt",
    "JobInput",
    "JobResult",
    "JobStatus",
    "WorkerHeartbeat",
    "make_engine",
    "migrate",
]
