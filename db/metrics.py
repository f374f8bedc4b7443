"""Prometheus metrics of the service (``prometheus-client``), for the API and the workers.

Two kinds, so that every number is right however many processes and nodes there are:

* **State, read from the database at scrape time** (:class:`DatabaseCollector`, in the
  API): jobs by status and tenant (the queue depth), live workers and the age of each
  one's heartbeat, the CHS index version and size. The database is the one source of
  truth of all nodes, so any API node reports the whole cluster.
* **Events, counted where they happen** (the module-level counters and histograms):
  stage durations, failures by error code, retries, lease losses, heartbeats, jobs
  finished. ``struct2hair serve`` points ``PROMETHEUS_MULTIPROC_DIR`` at a fresh
  directory before any process starts, so that the API and its worker processes write
  their samples there and ``/metrics`` adds them up (prometheus-client's multi-process
  mode). In a scale-out deployment, give the API node and the workers of one host the
  same ``PROMETHEUS_MULTIPROC_DIR`` (an empty directory at start) and scrape that node.
"""

from __future__ import annotations

import datetime as dt
import os

from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Histogram,
    generate_latest,
)
from prometheus_client.core import GaugeMetricFamily

__all__ = [
    "STAGE_SECONDS",
    "JOB_FAILURES",
    "JOB_RETRIES",
    "LEASE_LOSSES",
    "HEARTBEATS",
    "JOBS_FINISHED",
    "DatabaseCollector",
    "render",
    "CONTENT_TYPE_LATEST",
]

#: Seconds per pipeline stage (buckets from 50 ms to 10 min).
STAGE_SECONDS = Histogram(
    "struct2hair_stage_seconds", "Duration of one stage of a job, seconds.", ["stage"],
    buckets=(0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600))
JOB_FAILURES = Counter("struct2hair_job_failures_total",
                       "Job runs that ended in an error, by error code.", ["code"])
JOB_RETRIES = Counter("struct2hair_job_retries_total",
                      "Failed runs put back in the queue for another attempt.")
LEASE_LOSSES = Counter(
    "struct2hair_lease_losses_total",
    "Runs whose lease was lost: taken over after the worker stopped heartbeating, or "
    "found gone by the worker itself.")
HEARTBEATS = Counter("struct2hair_worker_heartbeats_total", "Worker heartbeats written.")
JOBS_FINISHED = Counter("struct2hair_jobs_finished_total",
                        "Jobs that ended, by outcome and tenant.", ["outcome", "tenant"])


class DatabaseCollector:
    """Gauges computed from the database when ``/metrics`` is scraped.

    Parameters
    ----------
    database : db.engine.Database
    stale_seconds : float
        A worker whose last heartbeat is older than this is not counted as alive.
    """

    def __init__(self, database, stale_seconds: float):
        self.database = database
        self.stale_seconds = stale_seconds

    def collect(self):
        from sqlalchemy import func, select

        from .chs_store import chs_version
        from .models import CHSSource, Job, WorkerHeartbeat, utcnow

        depth = GaugeMetricFamily("struct2hair_jobs", "Jobs in the database by status and "
                                  "tenant (queued + running is the queue depth).",
                                  labels=["status", "tenant"])
        alive = GaugeMetricFamily("struct2hair_workers_alive",
                                  "Workers with a heartbeat younger than the stale limit.")
        age = GaugeMetricFamily("struct2hair_worker_heartbeat_age_seconds",
                                "Seconds since each live worker's last heartbeat.",
                                labels=["worker"])
        version = GaugeMetricFamily("struct2hair_chs_version", "CHS index version.")
        centres = GaugeMetricFamily("struct2hair_chs_centres", "Centres in the CHS index.")
        sources = GaugeMetricFamily("struct2hair_chs_sources", "Sources in the CHS index.")
        now = utcnow()
        with self.database.sessions() as session:
            for status, tenant, count in session.execute(
                    select(Job.status, Job.tenant, func.count()).group_by(Job.status,
                                                                          Job.tenant)):
                depth.add_metric([status, tenant], count)
            since = now - dt.timedelta(seconds=self.stale_seconds)
            live = session.execute(select(WorkerHeartbeat.id, WorkerHeartbeat.last_seen)
                                   .where(WorkerHeartbeat.last_seen >= since)).all()
            for worker_id, last_seen in live:
                age.add_metric([worker_id], (now - last_seen).total_seconds())
            alive.add_metric([], len(live))
            version.add_metric([], chs_version(session))
            n_centres, n_sources = session.execute(select(
                func.coalesce(func.sum(CHSSource.n_centres), 0), func.count())).one()
            centres.add_metric([], n_centres)
            sources.add_metric([], n_sources)
        yield from (depth, alive, age, version, centres, sources)


def render(collector: DatabaseCollector | None = None) -> bytes:
    """The text exposition of every metric: events of all processes plus database state."""
    registry = CollectorRegistry()
    if os.environ.get("PROMETHEUS_MULTIPROC_DIR"):
        from prometheus_client import multiprocess

        multiprocess.MultiProcessCollector(registry)
    else:
        for metric in (STAGE_SECONDS, JOB_FAILURES, JOB_RETRIES, LEASE_LOSSES, HEARTBEATS,
                       JOBS_FINISHED):
            registry.register(_Forward(metric))
    if collector is not None:
        registry.register(collector)
    return generate_latest(registry)


class _Forward:
    """One metric of the process-wide registry, re-exposed in another registry."""

    def __init__(self, metric):
        self.metric = metric

    def collect(self):
        return self.metric.collect()
