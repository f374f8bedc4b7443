"""The worker process: claim a job, run it with a renewed lease, store the result.

Life of a job in a worker:

1. :func:`db.queue.claim_job` takes the oldest runnable job (queued and due, or running
   with an expired lease) and leases it to this worker.
2. A heartbeat thread renews the lease every ``heartbeat_period`` seconds and refreshes
   the worker's row in ``workers`` (``/readyz`` looks at it).
3. The job runs (the real pipeline). Between stages its progress is stored and the
   worker checks whether the job was cancelled, whether it still holds the lease, and
   whether it was asked to stop (SIGTERM): it then hands the job back to the queue
   (:mod:`worker.shutdown` does it even when a stage outlasts the grace period).
4. The result is stored and the job marked succeeded in one transaction, fenced by the
   lease, so a job that was taken over never gets two results.

Errors the user caused (:class:`~struct2hair.errors.Struct2HairError`: ``no_face``...)
fail the job at once; anything else is retried with exponential backoff up to
``max_attempts`` runs.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid

from db import metrics, queue
from db.chs_store import CHSCache
from db.engine import Database
from db.models import Job
from db.results import strands_to_npz
from db.settings import Settings, get_settings

from .jobs import run_job

__all__ = ["Worker", "run_worker", "main", "PIPELINE_STAGES"]

logger = logging.getLogger("struct2hair.worker")

#: Stages of ``Pipeline.run`` (see struct2hair.pipeline.STAGES).
PIPELINE_STAGES = ("load", "landmarks", "camera", "hair_region", "orientation", "tracing",
                   "sketch", "hsd", "diffusion")


class _Interrupt(BaseException):  # noqa: N818 - not an error: control flow out of a stage
    """Raised from the progress callback to leave the job between two stages.

    A ``BaseException`` so that no ``except Exception`` inside a stage swallows it.
    """

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Worker:
    """One worker: a loop claiming and running jobs until stopped.

    Parameters
    ----------
    settings : Settings, optional
        Database URL, lease and heartbeat periods, retry policy (default: environment).
    worker_id : str, optional
        Name of this worker (default ``<host>:<pid>:<random>``).
    """

    def __init__(self, settings: Settings | None = None, *, worker_id: str | None = None,
                 database: Database | None = None):
        self.settings = settings or get_settings()
        self.hostname = socket.gethostname()
        self.id = worker_id or f"{self.hostname}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.db = database or Database(self.settings.database_url)
        self.chs_cache = CHSCache(self.db)
        self.stop_event = threading.Event()
        self._exited = threading.Event()
        self._job: queue.ClaimedJob | None = None
        self._lost = threading.Event()
        self._head = None
        self._callbacks: list[threading.Thread] = []
        self.jobs_done = 0

    # ------------------------------------------------------------------ lifecycle
    def stop(self) -> None:
        """Ask the worker to stop: it hands its job back at the next stage boundary."""
        self.stop_event.set()

    def hand_back(self) -> bool:
        """Give the held job (if any) back to the queue now; whether one was given back.

        Fenced by the lease: if the job's result was stored meanwhile, nothing changes.
        Called by :class:`~worker.shutdown.StopSignals` when a stage outlasts the
        shutdown grace period.
        """
        job = self._job
        if job is None:
            return False
        try:
            released = queue.release_job(self.db, job, self.id)
        except Exception:
            logger.warning("handing the job back failed; its lease will expire",
                           exc_info=True, extra={"worker": self.id, "job_id": job.id})
            return False
        logger.info("job handed back", extra={"worker": self.id, "job_id": job.id,
                                              "released": released})
        return released

    def _head_model(self):
        if self._head is None:
            from struct2hair.head import load_head, standard_head

            self._head = (load_head(self.settings.head_dir) if self.settings.head_dir
                          else standard_head())
        return self._head

    def _heartbeat_loop(self) -> None:
        # Beats go on after a stop request until the loop exits: the job is still held.
        next_purge = time.monotonic()
        while not self._exited.wait(self.settings.heartbeat_period):
            self._beat()
            if time.monotonic() >= next_purge:
                next_purge = time.monotonic() + self.settings.purge_seconds
                self.purge()

    def purge(self) -> dict[str, int]:
        """Apply the retention settings once (:func:`db.jobs.purge_expired`)."""
        from db.jobs import purge_expired

        try:
            removed = purge_expired(self.db, upload_ttl=self.settings.upload_ttl,
                                    result_ttl=self.settings.result_ttl)
        except Exception:  # the next period tries again
            logger.warning("retention purge failed", exc_info=True, extra={"worker": self.id})
            return {}
        if any(removed.values()):
            logger.info("retention purge", extra={"worker": self.id, **removed})
        return removed

    def _beat(self) -> None:
        job = self._job
        try:
            if job is not None and not queue.renew_lease(self.db, job, self.id,
                                                         self.settings.lease_seconds):
                self._lost.set()
            queue.beat(self.db, self.id, hostname=self.hostname, pid=os.getpid(),
                       current_job=job.id if job else None, chs_version=self.chs_cache.version)
            metrics.HEARTBEATS.inc()
        except Exception:  # the database may be briefly away: the lease margin covers it
            logger.warning("heartbeat failed", exc_info=True, extra={"worker": self.id})

    def warm_up(self) -> None:
        """Import the pipeline, load the head and the CHS index before the first claim.

        Done before the first heartbeat, so that a worker counted by ``/readyz`` starts
        its first job as fast as its later ones.
        """
        import struct2hair.pipeline  # noqa: F401 - the heavy imports, once

        if self.stop_event.is_set():
            return
        self._head_model()
        if not self.stop_event.is_set() and self._index_ready():
            logger.info("loading the CHS index", extra={"worker": self.id})
            self.chs_cache.get()

    def run(self, *, max_jobs: int | None = None, exit_when_idle: bool = False) -> int:
        """Claim and run jobs until stopped; returns the number of jobs that succeeded."""
        self.warm_up()
        if self.stop_event.is_set():
            return self.jobs_done
        self._beat()
        beater = threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True)
        beater.start()
        logger.info("worker started", extra={"worker": self.id, "database": self.db.dialect})
        try:
            while not self.stop_event.is_set():
                if max_jobs is not None and self.jobs_done >= max_jobs:
                    break
                if not self._index_ready():
                    self.stop_event.wait(self.settings.poll_seconds)
                    continue
                try:
                    job = queue.claim_job(self.db, self.id, self.settings.lease_seconds)
                except Exception:  # the database briefly away or locked: try again
                    logger.warning("claim failed", exc_info=True, extra={"worker": self.id})
                    self.stop_event.wait(self.settings.poll_seconds)
                    continue
                if job is None:
                    if exit_when_idle:
                        break
                    self.stop_event.wait(self.settings.poll_seconds)
                    continue
                self._run_one(job)
        finally:
            self._exited.set()
            beater.join(timeout=2)
            # Callbacks in flight get a short while; a stopping worker must exit promptly.
            deadline = time.monotonic() + 3.0
            for thread in self._callbacks:
                thread.join(timeout=max(deadline - time.monotonic(), 0.0))
            logger.info("worker stopped", extra={"worker": self.id, "jobs": self.jobs_done})
        return self.jobs_done

    def _index_ready(self) -> bool:
        """Whether the CHS index has been seeded (jobs wait for it rather than fail)."""
        from db.chs_store import chs_version

        with self.db.sessions() as session:
            return chs_version(session) > 0

    # ------------------------------------------------------------------ one job
    def _progress_callback(self, job: queue.ClaimedJob, timings: dict[str, float]):
        state = {"stage": None, "started": time.perf_counter(), "written": 0.0,
                 "progress": 0.0}

        def progress(stage: str, fraction: float) -> None:
            if self.stop_event.is_set():
                raise _Interrupt("stop")
            if self._lost.is_set():
                raise _Interrupt("lost")
            now = time.perf_counter()
            if stage != state["stage"]:
                if state["stage"] is not None:
                    timings[state["stage"]] = round(now - state["started"], 4)
                state.update(stage=stage, started=now)
            overall = _overall_progress(stage, fraction, job.kind)
            state["progress"] = max(state["progress"], overall)
            if stage != state.get("written_stage") or now - state["written"] > 0.5:
                held, cancel = queue.report_progress(self.db, job, self.id, stage,
                                                     state["progress"], timings)
                state.update(written=now, written_stage=stage)
                if not held:
                    raise _Interrupt("lost")
                if cancel:
                    raise _Interrupt("cancel")

        return progress

    def _run_one(self, job: queue.ClaimedJob) -> None:
        from struct2hair.errors import Struct2HairError

        self._job = job
        self._lost.clear()
        self._beat()
        log = {"worker": self.id, "job_id": job.id, "kind": job.kind, "attempt": job.attempt}
        logger.info("job claimed", extra=log)
        timings: dict[str, float] = {}
        outcome = None
        try:
            chs = self.chs_cache.get()
            chs_version = self.chs_cache.version
            output = run_job(job, self.db, chs=chs, head=self._head_model(),
                             max_pixels=self.settings.max_pixels,
                             progress=self._progress_callback(job, timings))
            timings = {**timings, **output.timings}
            stored = queue.complete_job(
                self.db, job, self.id, strands_npz=strands_to_npz(output.strands),
                hsd_json=output.hsd.dumps(), camera=output.camera,
                n_strands=len(output.strands), n_points=output.strands.n_points,
                timings=timings, chs_version=chs_version)
            outcome = "succeeded" if stored else "lost"
            if stored:
                self.jobs_done += 1
        except _Interrupt as interrupt:
            if interrupt.reason == "stop":
                outcome = "released" if queue.release_job(self.db, job, self.id) else "lost"
            elif interrupt.reason == "cancel":
                outcome = "cancelled" if queue.finish_cancelled(self.db, job, self.id) else "lost"
            else:
                outcome = "lost"
        except Struct2HairError as exc:
            log.update(error_code=exc.code)
            outcome = queue.fail_job(self.db, job, self.id, code=exc.code, message=exc.message,
                                     retryable=False, backoff_seconds=0.0, timings=timings)
            log.update(error=exc.message)
        except Exception as exc:
            log.update(error_code="internal_error")
            logger.exception("job raised", extra=log)
            try:
                outcome = queue.fail_job(self.db, job, self.id, code="internal_error",
                                         message=f"{type(exc).__name__}: {exc}",
                                         retryable=True, timings=timings,
                                         backoff_seconds=self.settings.retry_backoff_seconds)
            except Exception:
                # The worker lives on; the job is retried once its lease expires.
                logger.exception("recording the failure failed", extra=log)
                outcome = "lost"
        finally:
            self._job = None
        logger.info("job ended", extra={**log, "outcome": str(outcome), "timings": timings})
        _count(job, str(outcome), log.get("error_code"), timings)
        if outcome in ("succeeded", "failed", "cancelled") and job.callback_url:
            self._send_callback(job)

    def _send_callback(self, job: queue.ClaimedJob) -> None:
        from db.callbacks import deliver
        from db.views import job_view

        with self.db.sessions() as session:
            row = session.get(Job, job.id)
            payload = job_view(row).model_dump(mode="json")
        thread = threading.Thread(target=deliver, args=(job.callback_url, payload, self.settings),
                                  name=f"callback-{job.id}", daemon=True)
        thread.start()
        self._callbacks = [t for t in self._callbacks if t.is_alive()] + [thread]


def _count(job: queue.ClaimedJob, outcome: str, error_code: str | None,
           timings: dict[str, float]) -> None:
    """Record one run in the Prometheus metrics (see :mod:`db.metrics`)."""
    if job.recovered:
        metrics.LEASE_LOSSES.inc()  # the previous run of this job was lost
    for stage, seconds in timings.items():
        metrics.STAGE_SECONDS.labels(stage).observe(float(seconds))
    if error_code is not None:
        metrics.JOB_FAILURES.labels(error_code).inc()
    if outcome == "queued":
        metrics.JOB_RETRIES.inc()
    elif outcome == "lost":
        metrics.LEASE_LOSSES.inc()
    elif outcome in ("succeeded", "failed", "cancelled"):
        metrics.JOBS_FINISHED.labels(outcome, job.tenant).inc()


def _overall_progress(stage: str, fraction: float, kind: str) -> float:
    """Job progress 0..1: ``Pipeline.run`` reports the share of the whole run done."""
    return min(max(float(fraction), 0.0), 1.0)


def run_worker(settings: Settings | None = None, *, max_jobs: int | None = None,
               exit_when_idle: bool = False) -> int:
    """Run a worker in this process until SIGTERM/SIGINT; returns the jobs it completed.

    Signals are routed first (before the database is opened), so that the process
    stops promptly in every state; see :mod:`worker.shutdown`.
    """
    from db.logs import configure_logging

    from .shutdown import StopSignals, die_with_parent

    settings = settings or get_settings()
    configure_logging(settings.log_level)
    signals = StopSignals(settings.shutdown_grace_seconds).install()
    die_with_parent()
    worker = Worker(settings)
    signals.attach(worker)
    return worker.run(max_jobs=max_jobs, exit_when_idle=exit_when_idle)


def main() -> int:
    run_worker()
    return 0
