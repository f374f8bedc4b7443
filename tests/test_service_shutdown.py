"""``struct2hair worker`` and ``struct2hair serve`` stop within 15 s of SIGTERM in every
state (idle, mid-job, blocked while the CHS index loads), hand a running job back, and a
second signal ends them at once.

A worker is "blocked while the CHS loads" for real: the test holds an ACCESS EXCLUSIVE
lock on ``chs_sources`` in PostgreSQL, so the worker's read of the index waits inside the
driver (a native call, where Python signal handlers cannot run) until the lock goes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from db import jobs as job_store
from db.chs_store import seed_chs
from db.engine import Database
from db.models import CHSState, Job, JobAttempt, WorkerHeartbeat

ROOT = Path(__file__).resolve().parents[1]
KEY = "shutdown-key"
#: The promise: every state ends within this many seconds of SIGTERM.
EXIT_WITHIN = 15.0
#: A job's stages before the diffusion: SIGTERM sent then lands mid-job.
_EARLY_STAGES = ("load", "landmarks", "camera", "hair_region", "orientation", "tracing")


def _env(url: str, chs_path, **extra) -> dict[str, str]:
    env = dict(os.environ)
    env.update({"STRUCT2HAIR_DATABASE_URL": url, "STRUCT2HAIR_API_KEYS": KEY,
                "STRUCT2HAIR_CHS_SEED_PATH": str(chs_path), "STRUCT2HAIR_POLL_SECONDS": "0.1",
                "STRUCT2HAIR_LOG_LEVEL": "WARNING", "PYTHONPATH": str(ROOT),
                "STRUCT2HAIR_HEARTBEAT_SECONDS": "0.5"})
    env.update({f"STRUCT2HAIR_{k.upper()}": str(v) for k, v in extra.items()})
    return env


def _start(env, *args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def _stopped_within(proc: subprocess.Popen, seconds: float) -> int | None:
    """The exit status if ``proc`` ends within ``seconds``; ``None`` (and killed) if not."""
    try:
        return proc.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def _reap(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


@contextmanager
def _running(env, *args) -> Iterator[subprocess.Popen]:
    """``python ARGS`` in its own process group, killed (if still there) at the end."""
    proc = _start(env, *args)
    try:
        yield proc
    finally:
        _reap(proc)


def _terminate(proc: subprocess.Popen, status: int | None = 0) -> None:
    """SIGTERM ``proc``; it must end with ``status`` within :data:`EXIT_WITHIN` seconds."""
    proc.send_signal(signal.SIGTERM)
    assert _stopped_within(proc, EXIT_WITHIN) == status


def _until(predicate, timeout: float, what: str, proc: subprocess.Popen | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc is None or proc.poll() is None, f"the process exited ({proc.returncode})"
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _queue_job(db: Database, portrait: dict, n_strands: int = 3000) -> str:
    with db.write_sessions() as session:
        job, _ = job_store.create_job(
            session, "t", "h", kind="reconstruct", options={"n_strands": n_strands},
            params={}, camera=portrait["camera"], callback_url=None,
            inputs={"portrait": portrait["portrait"], "mask": portrait["mask"]},
            idempotency_key=None, fingerprint="f", max_attempts=3)
        return job.id


def _job(db: Database, job_id: str) -> Job:
    with db.sessions() as session:
        return session.get(Job, job_id)


def _stop_mid_job(proc: subprocess.Popen, db: Database, job_id: str) -> None:
    """Once ``proc`` runs the job (an early stage), SIGTERM: it exits 0, the job is back."""
    _until(lambda: _job(db, job_id).stage in _EARLY_STAGES, 90, "the job to run", proc)
    _terminate(proc)
    _handed_back(db, job_id)


def _handed_back(db: Database, job_id: str) -> None:
    job = _job(db, job_id)
    assert job.status == "queued" and job.attempts == 0 and job.lease_owner is None, \
        (job.status, job.attempts, job.lease_owner)
    with db.sessions() as session:  # a shutdown is not a failed (or lost) attempt
        assert not session.scalars(select(JobAttempt).where(JobAttempt.job_id == job_id)).all()


def _workers(db: Database) -> list[WorkerHeartbeat]:
    with db.sessions() as session:
        return list(session.scalars(select(WorkerHeartbeat)))


@pytest.fixture
def sqlite_db(tmp_path, service_chs_path):
    url = f"sqlite:///{tmp_path / 'stop.db'}"
    db = Database(url)
    seed_chs(db, seed_path=str(service_chs_path))
    yield url, db
    db.dispose()


# --------------------------------------------------------------------------- worker
def test_an_idle_worker_exits_promptly_on_sigterm(sqlite_db, service_chs_path):
    url, db = sqlite_db
    with _running(_env(url, service_chs_path), "-m", "worker") as worker:
        _until(lambda: _workers(db), 60, "the worker's heartbeat", worker)
        _terminate(worker)


def test_a_worker_mid_job_hands_the_job_back_and_exits(sqlite_db, service_chs_path,
                                                       service_portrait):
    url, db = sqlite_db
    job_id = _queue_job(db, service_portrait)
    with _running(_env(url, service_chs_path), "-m", "worker") as worker:
        _stop_mid_job(worker, db, job_id)


@pytest.fixture
def chs_locked(postgres_url, service_chs_path):
    """A seeded PostgreSQL database and a function that locks ``chs_sources`` (until the
    test ends), so that any read of the CHS index blocks."""
    import psycopg

    db = Database(postgres_url)
    seed_chs(db, seed_path=str(service_chs_path))
    plain = postgres_url.replace("postgresql+psycopg://", "postgresql://")
    holder = psycopg.connect(plain)

    def lock() -> None:
        holder.execute("LOCK TABLE chs_sources IN ACCESS EXCLUSIVE MODE")

    def blocked() -> bool:
        with psycopg.connect(plain, autocommit=True) as conn:
            return bool(conn.execute(
                "SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock' "
                "AND query ILIKE '%chs_sources%'").fetchone()[0])

    with db.write_sessions() as session, session.begin():  # clean slate per test
        session.execute(Job.__table__.delete())
        session.execute(WorkerHeartbeat.__table__.delete())
    yield postgres_url, db, lock, blocked
    holder.rollback()
    holder.close()
    db.dispose()


@pytest.mark.postgres
def test_a_worker_blocked_loading_the_chs_exits_within_the_grace_period(chs_locked,
                                                                        service_chs_path):
    url, _db, lock, blocked = chs_locked
    lock()
    with _running(_env(url, service_chs_path, shutdown_grace_seconds=2), "-m",
                  "worker") as worker:
        _until(blocked, 60, "the worker to block on the CHS index", worker)
        # Its main thread never returns from the driver: the stop watcher ends it.
        _terminate(worker, 143)


@pytest.mark.postgres
@pytest.mark.parametrize("second", [signal.SIGTERM, signal.SIGINT])
def test_a_second_signal_ends_a_worker_at_once(chs_locked, service_chs_path, second):
    url, _db, lock, blocked = chs_locked
    lock()
    # A grace period far longer than the wait below: only the second signal can end it.
    with _running(_env(url, service_chs_path, shutdown_grace_seconds=300), "-m",
                  "worker") as worker:
        _until(blocked, 60, "the worker to block on the CHS index", worker)
        worker.send_signal(signal.SIGTERM)
        time.sleep(1.0)
        assert worker.poll() is None  # the first signal alone waits out the grace period
        worker.send_signal(second)
        assert _stopped_within(worker, 5.0) == 143


# --------------------------------------------------------------------------- serve
def _serve_args(port: int) -> tuple[str, ...]:
    return "-m", "struct2hair", "serve", "--port", str(port), "--workers", "1"


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _ready(base: str) -> bool:
    try:
        response = httpx.get(f"{base}/readyz", timeout=2)
        return response.status_code == 200 and response.json()["workers"] >= 1
    except httpx.HTTPError:
        return False


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@contextmanager
def _serving(env) -> Iterator[tuple[subprocess.Popen, str]]:
    """``struct2hair serve`` (one worker) on a free port, once ready: ``(process, base URL)``."""
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    with _running(env, *_serve_args(port)) as serve:
        _until(lambda: _ready(base), 90, "serve to be ready", serve)
        yield serve, base


def _terminate_with_its_workers(serve: subprocess.Popen, db: Database) -> None:
    """SIGTERM serve: it exits 0 and none of its workers outlives it."""
    pids = [w.pid for w in _workers(db)]
    _terminate(serve)
    assert not [pid for pid in pids if _alive(pid)]


def test_serve_idle_exits_promptly_and_stops_its_workers(sqlite_db, service_chs_path):
    url, db = sqlite_db
    with _serving(_env(url, service_chs_path)) as (serve, _base):
        _terminate_with_its_workers(serve, db)


def test_serve_after_a_worker_was_killed_and_restarted_exits_promptly(sqlite_db,
                                                                      service_chs_path):
    """The scenario that once hung: a worker dies, the pool restarts it, then SIGTERM."""
    url, db = sqlite_db
    with _serving(_env(url, service_chs_path)) as (serve, _base):
        first = _workers(db)[0]
        os.kill(first.pid, signal.SIGKILL)
        _until(lambda: [w for w in _workers(db) if w.pid != first.pid], 60,
               "the restarted worker's heartbeat", serve)
        _terminate_with_its_workers(serve, db)


def test_serve_mid_job_hands_the_job_back_and_exits(sqlite_db, service_chs_path,
                                                    service_portrait):
    url, db = sqlite_db
    with _serving(_env(url, service_chs_path)) as (serve, base):
        _stop_mid_job(serve, db, job_id=_submit(base, service_portrait))


def _submit(base: str, portrait: dict) -> str:
    response = httpx.post(f"{base}/v1/jobs", headers={"X-API-Key": KEY}, timeout=60, files={
        "portrait": ("p.png", portrait["portrait"], "image/png"),
        "mask": ("m.png", portrait["mask"], "image/png")}, data={
        "camera": json.dumps(portrait["camera"]), "options": json.dumps({"n_strands": 3000})})
    assert response.status_code == 202, response.text
    return response.json()["id"]


@contextmanager
def _serve_with_a_blocked_job(chs_locked, service_chs_path, service_portrait, grace):
    """serve on PostgreSQL whose worker holds a job and is blocked reloading the CHS."""
    url, db, lock, blocked = chs_locked
    with _serving(_env(url, service_chs_path, shutdown_grace_seconds=grace)) as (serve, base):
        lock()
        with db.write_sessions() as session, session.begin():  # the worker must reload it
            session.execute(CHSState.__table__.update().values(version=CHSState.version + 1))
        job_id = _submit(base, service_portrait)
        _until(blocked, 60, "the worker to block on the CHS index", serve)
        assert _job(db, job_id).status == "running"
        yield serve, db, job_id


@pytest.mark.postgres
def test_serve_with_a_worker_stuck_mid_job_exits_and_the_job_is_handed_back(
        chs_locked, service_chs_path, service_portrait):
    with _serve_with_a_blocked_job(chs_locked, service_chs_path, service_portrait,
                                   grace=2) as (serve, db, job_id):
        _terminate(serve)
        _handed_back(db, job_id)


@pytest.mark.postgres
def test_a_second_signal_ends_serve_at_once(chs_locked, service_chs_path, service_portrait):
    with _serve_with_a_blocked_job(chs_locked, service_chs_path, service_portrait,
                                   grace=300) as (serve, _db, _job_id):
        serve.send_signal(signal.SIGTERM)
        time.sleep(1.5)
        assert serve.poll() is None  # waiting for the stuck worker's grace period
        serve.send_signal(signal.SIGINT)
        assert _stopped_within(serve, 5.0) == 128 + signal.SIGINT


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_serve_while_it_builds_the_default_chs_index_exits_promptly(tmp_path,
                                                                     service_chs_path):
    """No seed file and an empty data dir: serve builds the default CHS index first."""
    env = _env(f"sqlite:///{tmp_path / 'seed.db'}", service_chs_path)
    del env["STRUCT2HAIR_CHS_SEED_PATH"]
    env["STRUCT2HAIR_DATA_DIR"] = str(tmp_path / "data")
    with _running(env, *_serve_args(_free_port())) as serve:
        time.sleep(4.0)  # well inside the build (minutes on a small machine)
        assert serve.poll() is None, "serve ended before the test could stop it"
        serve.send_signal(signal.SIGTERM)
        assert _stopped_within(serve, EXIT_WITHIN) is not None
        # Nothing it started (the build's pool processes) outlives it for long.
        _until(lambda: _group_gone(serve.pid), EXIT_WITHIN, "serve's children to exit")
