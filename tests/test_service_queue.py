"""The database queue and CHS store on real SQLite and PostgreSQL (no pipeline run)."""

from __future__ import annotations

import threading
import time
import uuid

import numpy as np
import pytest
from sqlalchemy import func, select

from db import Database, chs_store, queue
from db.models import Job, JobAttempt, JobInput, JobResult, JobStatus


@pytest.fixture(params=["sqlite", "postgresql"])
def database(request, tmp_path):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'queue.db'}"
    else:
        url = request.getfixturevalue("postgres_url")
    db = Database(url)
    with db.sessions() as session, session.begin():
        session.execute(JobResult.__table__.delete())
        session.execute(Job.__table__.delete())
    yield db
    db.dispose()


def _insert(db: Database, n: int, *, max_attempts: int = 3) -> list[str]:
    ids = [str(uuid.uuid4()) for _ in range(n)]
    with db.sessions() as session, session.begin():
        for job_id in ids:
            session.add(Job(id=job_id, kind="reconstruct", client_key_hash="k" * 64,
                            max_attempts=max_attempts, options={}, params={}, timings={},
                            inputs=[JobInput(name="portrait", data=b"x")]))
    return ids


def _complete(db, job, worker):
    return queue.complete_job(db, job, worker, strands_npz=b"npz", hsd_json="{}", camera=None,
                              n_strands=1, n_points=2, timings={"x": 1.0}, chs_version=1)


def test_concurrent_claims_take_each_job_exactly_once(database):
    ids = _insert(database, 30)
    claimed: dict[str, list[str]] = {}
    lock = threading.Lock()

    def claimer(name):
        while True:
            job = queue.claim_job(database, name, lease_seconds=60)
            if job is None:
                return
            with lock:
                claimed.setdefault(job.id, []).append(name)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert sorted(claimed) == sorted(ids)
    assert all(len(owners) == 1 for owners in claimed.values())
    assert len({o[0] for o in claimed.values()}) > 1  # the work was really shared
    with database.sessions() as session:
        rows = session.scalars(select(Job)).all()
        assert {r.status for r in rows} == {JobStatus.RUNNING}
        assert all(r.attempts == 1 and r.lease_owner == claimed[r.id][0] for r in rows)


def test_expired_lease_is_reclaimed_and_the_stale_worker_is_fenced(database):
    (job_id,) = _insert(database, 1)
    first = queue.claim_job(database, "dead", lease_seconds=0.2)
    assert first.id == job_id and first.attempt == 1
    assert queue.claim_job(database, "other", lease_seconds=5) is None  # still leased
    time.sleep(0.4)
    second = queue.claim_job(database, "alive", lease_seconds=30)
    assert second is not None and second.id == job_id and second.attempt == 2
    # The first worker comes back: every write it tries is refused.
    assert not queue.renew_lease(database, first, "dead", 30)
    assert queue.report_progress(database, first, "dead", "x", 0.5, {}) == (False, False)
    assert not _complete(database, first, "dead")
    assert _complete(database, second, "alive")
    with database.sessions() as session:
        job = session.get(Job, job_id)
        assert job.status == JobStatus.SUCCEEDED and job.progress == 1.0
        outcomes = session.execute(select(JobAttempt.attempt, JobAttempt.outcome)
                                   .where(JobAttempt.job_id == job_id)
                                   .order_by(JobAttempt.attempt)).all()
        assert [tuple(o) for o in outcomes] == [(1, "lost"), (2, "succeeded")]
        assert session.scalar(select(func.count()).select_from(JobResult)) == 1
        # The upload is kept while the job lives and dropped once it has ended.
        assert session.scalar(select(func.count()).select_from(JobInput)) == 0


def test_failures_retry_with_backoff_then_fail_keeping_the_error(database):
    (job_id,) = _insert(database, 1, max_attempts=2)
    job = queue.claim_job(database, "w", 30)
    state = queue.fail_job(database, job, "w", code="internal_error", message="boom",
                           retryable=True, backoff_seconds=0.3, timings={})
    assert state == JobStatus.QUEUED
    assert queue.claim_job(database, "w", 30) is None  # backing off
    time.sleep(0.45)
    job = queue.claim_job(database, "w", 30)
    assert job is not None and job.attempt == 2
    state = queue.fail_job(database, job, "w", code="internal_error", message="boom again",
                           retryable=True, backoff_seconds=0.3, timings={})
    assert state == JobStatus.FAILED
    with database.sessions() as session:
        row = session.get(Job, job_id)
        assert (row.status, row.error_code, row.error_message) == ("failed", "internal_error",
                                                                   "boom again")
        assert row.attempts == 2 and row.finished_at is not None
    assert queue.retry_delay(3, 2.0) == 8.0


def test_user_errors_fail_at_once_and_release_gives_the_job_back(database):
    user_error, released = _insert(database, 2)
    job = queue.claim_job(database, "w", 30)
    assert job.id == user_error
    assert queue.fail_job(database, job, "w", code="no_face", message="no face",
                          retryable=False, backoff_seconds=0, timings={}) == JobStatus.FAILED
    job = queue.claim_job(database, "w", 30)
    assert job.id == released
    assert queue.release_job(database, job, "w")
    with database.sessions() as session:
        row = session.get(Job, released)
        assert (row.status, row.attempts, row.lease_owner) == ("queued", 0, None)
        assert session.get(Job, user_error).attempts == 1
    again = queue.claim_job(database, "w2", 30)
    assert again.id == released and again.attempt == 1


def test_cancel_queued_now_and_running_between_stages(database):
    queued, running = _insert(database, 2)
    job = queue.claim_job(database, "w", 30)
    assert job.id == queued  # oldest first; cancel the other one while queued
    with database.sessions() as session, session.begin():
        queue.cancel_job(session, session.get(Job, running))
        queue.cancel_job(session, session.get(Job, queued))
    with database.sessions() as session:
        assert session.get(Job, running).status == JobStatus.CANCELLED
        assert session.get(Job, queued).status == JobStatus.RUNNING
    held, cancel = queue.report_progress(database, job, "w", "orientation", 0.3, {})
    assert held and cancel
    assert queue.finish_cancelled(database, job, "w")
    with database.sessions() as session:
        assert session.get(Job, queued).status == JobStatus.CANCELLED


def test_chs_store_round_trip_versions_and_cache_reload(database, service_chs_path):
    from struct2hair.chs import CHSDatabase

    chs = CHSDatabase.load(service_chs_path)
    with database.sessions() as session, session.begin():
        for row in chs_store.list_sources(session):
            chs_store.remove_source(session, row.name)
        base = chs_store.chs_version(session)
        version = chs_store.store_chs(session, chs)
    assert version == base + len(chs.sources)
    cache = chs_store.CHSCache(database)
    loaded = cache.get()
    assert cache.version == version
    assert loaded.version == chs.version  # same centres, same content hash
    np.testing.assert_array_equal(loaded.points, chs.points)
    assert cache.get() is loaded  # unchanged version: no reload
    first = str(chs.sources[0])
    with database.sessions() as session, session.begin():
        assert chs_store.remove_source(session, first) == version + 1
        assert chs_store.remove_source(session, "nope") is None
    reloaded = cache.get()
    assert reloaded is not loaded and first not in reloaded.sources.tolist()
    assert len(reloaded) == len(chs) - len(chs.indices_of(first))


def _clear_chs(database) -> None:
    from db.models import CHSState

    with database.sessions() as session, session.begin():
        for row in chs_store.list_sources(session):
            chs_store.remove_source(session, row.name)
        state = session.get(CHSState, 1)
        state.version, state.n_points, state.library_version = 0, None, None


def test_seed_replaces_an_older_default_library_keeping_appended_sources(
        database, service_chs_path):
    from db.models import CHSSource, CHSState
    from struct2hair.chs import CHSDatabase
    from struct2hair.library import LIBRARY_VERSION

    chs = CHSDatabase.load(service_chs_path)
    library = [str(s) for s in chs.sources]
    builds = []

    def default_library():
        builds.append(1)
        return chs

    def state():
        with database.sessions() as session:
            row = session.get(CHSState, 1)
            return row.version, row.library_version

    _clear_chs(database)
    version = chs_store.seed_chs(database, default_library=default_library)
    assert version == len(library) and len(builds) == 1
    assert state()[1] == LIBRARY_VERSION
    # Current: nothing is built or stored again.
    assert chs_store.seed_chs(database, default_library=default_library) == version
    assert len(builds) == 1
    # An index seeded by an older release: one hairstyle an admin appended (kind "hsd"),
    # one that took a library hairstyle's name, one library hairstyle the new library
    # no longer has, one whose centres the new library grows otherwise.
    appended = chs.subset(sources=[library[0]])
    with database.sessions() as session, session.begin():
        chs_store.put_source(session, "admin_hsd", "hsd", appended)
        chs_store.put_source(session, library[2], "hairstyle", appended)
        chs_store.put_source(session, "old_only", "library", appended)
        session.get(CHSState, 1).library_version = LIBRARY_VERSION - 1
        session.get(CHSSource, library[1]).n_centres = 1  # the old library's centres
    before = state()[0]
    stages = []
    refreshed = chs_store.seed_chs(database, default_library=default_library,
                                   progress=lambda stage, f: stages.append((stage, f)))
    assert len(builds) == 2 and refreshed > before
    assert stages[0][1] == 0.0 and stages[-1][1] == 1.0
    assert f"{LIBRARY_VERSION - 1} -> {LIBRARY_VERSION}" in stages[0][0]
    with database.sessions() as session:
        rows = {r.name: r for r in chs_store.list_sources(session)}
        loaded, _ = chs_store.load_chs(session)
    assert state()[1] == LIBRARY_VERSION
    assert set(rows) == {*library, "admin_hsd"}  # old_only is gone
    assert rows["admin_hsd"].kind == "hsd" and rows[library[2]].kind == "hairstyle"
    assert rows[library[1]].n_centres == len(chs.indices_of(library[1]))
    assert len(loaded) == len(chs) - len(chs.indices_of(library[2])) + 2 * len(appended)
    # A newer library (a node still on an older release restarting): left as it is.
    with database.sessions() as session, session.begin():
        session.get(CHSState, 1).library_version = LIBRARY_VERSION + 1
    assert chs_store.seed_chs(database, default_library=default_library) == refreshed
    assert len(builds) == 2
    # Of unknown version (stored before migration 0004): replaced when the service
    # seeds from the default library; taken as the file's when it seeds from a file,
    # and then never replaced.
    with database.sessions() as session, session.begin():
        session.get(CHSState, 1).library_version = None
    assert chs_store.seed_chs(database, default_library=default_library) > refreshed
    assert len(builds) == 3 and state()[1] == LIBRARY_VERSION
    with database.sessions() as session, session.begin():
        session.get(CHSState, 1).library_version = None
    current = chs_store.seed_chs(database, seed_path=str(service_chs_path))
    assert state() == (current, chs_store.FROM_FILE)
    assert chs_store.seed_chs(database, default_library=default_library) == current
    assert len(builds) == 3
    # A refresh that cannot be stored (the new centres have another point count than
    # the appended sources): logged, the old index stays.
    with database.sessions() as session, session.begin():
        session.get(CHSState, 1).library_version = LIBRARY_VERSION - 1
    from struct2hair.chs import build_chs_database
    from struct2hair.head import standard_head
    from struct2hair.library import generate_hairstyle

    strands = generate_hairstyle("bob", standard_head(), seed=0, n_strands=100)[0]
    other = build_chs_database([(library[0], strands)], k=4, m=8, seed=0,
                               n_points=chs.n_points // 2, progress=False)
    assert chs_store.seed_chs(database, default_library=lambda: other) == current
    assert state() == (current, LIBRARY_VERSION - 1)
    # Seeded from a file: recorded as the file's.
    _clear_chs(database)
    chs_store.seed_chs(database, seed_path=str(service_chs_path))
    assert state() == (len(library), chs_store.FROM_FILE)
    assert chs_store.seed_chs(database, default_library=default_library) == len(library)
    assert len(builds) == 3


def test_migrations_build_exactly_the_models_schema(database):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from db.models import Base, CHSState

    with database.engine.connect() as connection:
        context = MigrationContext.configure(connection)
        assert context.get_current_revision() == "0004"
        assert compare_metadata(context, Base.metadata) == []
    with database.sessions() as session:
        assert session.get(CHSState, 1) is not None  # created by migration 0002


def test_two_workers_complete_every_job_while_heartbeating(database):
    # Two processes' worth of connections (one Database each), each with a heartbeat
    # thread writing beside its job loop, as `python -m worker` does. On SQLite a
    # transaction that reads before it writes must not fail with "database is locked"
    # when the other worker committed in between (it used to: complete_job then failed
    # and the job waited for a retry backoff or an expired lease).
    ids = _insert(database, 40)
    errors: list[BaseException] = []
    done: dict[str, str] = {}
    stop = threading.Event()
    others = [Database(database.url, run_migrations=False) for _ in range(2)]

    def heartbeat(db, name, holder):
        while not stop.is_set():
            try:
                job = holder.get("job")
                if job is not None:
                    queue.renew_lease(db, job, name, lease_seconds=60)
                queue.beat(db, name, hostname="h", pid=1, current_job=job.id if job else None,
                           chs_version=1)
            except BaseException as exc:  # noqa: BLE001 - collected, asserted below
                errors.append(exc)
            time.sleep(0.001)

    def work(db, name):
        holder: dict = {}
        beater = threading.Thread(target=heartbeat, args=(db, name, holder))
        beater.start()
        try:
            while (job := queue.claim_job(db, name, lease_seconds=60)) is not None:
                holder["job"] = job
                queue.report_progress(db, job, name, "tracing", 0.5, {"x": 1.0})
                assert _complete(db, job, name)
                holder["job"] = None
                done[job.id] = name
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(db, f"w{i}")) for i, db in enumerate(others)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    stop.set()
    for db in others:
        db.dispose()
    assert errors == []
    assert sorted(done) == sorted(ids)
    # Which worker wins each claim is the scheduler's business (one may take them all on a
    # busy machine); what matters is that no transaction failed and every job ended once.
    with database.sessions() as session:
        assert set(session.scalars(select(Job.status))) == {JobStatus.SUCCEEDED}
