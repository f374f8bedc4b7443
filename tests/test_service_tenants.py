"""Tenants: ownership (404 across tenants), listing, deletion, retention, per-tenant
limits (429), fair claiming, and request bounds taken from the library's option models."""

from __future__ import annotations

import datetime as dt
import json

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from db import jobs as job_store
from db.engine import Database
from db.models import Job, JobAttempt, JobInput, JobResult, JobStatus, utcnow
from db.queue import claim_job, complete_job
from db.settings import Settings
from service.main import create_app
from worker.runner import Worker

A = {"X-API-Key": "key-a"}
B = {"X-API-Key": "key-b"}
OLD = {"X-API-Key": "old-form-key"}
ADMIN = {"X-API-Key": "root-key"}


def _settings(folder, chs_path, **extra) -> Settings:
    return Settings(database_url=f"sqlite:///{folder / 'tenants.db'}",
                    api_keys="studio_a:key-a, studio_b:key-b, old-form-key",
                    admin_keys="ops:root-key", chs_seed_path=str(chs_path), poll_seconds=0.05,
                    **extra)


@pytest.fixture(scope="module")
def settings(tmp_path_factory, service_chs_path) -> Settings:
    return _settings(tmp_path_factory.mktemp("tenants"), service_chs_path)


def _submit(client, portrait, headers, seed=0) -> str:
    response = client.post("/v1/jobs", headers=headers, files={
        "portrait": ("p.png", portrait["portrait"], "image/png"),
        "mask": ("m.png", portrait["mask"], "image/png")}, data={
        "camera": json.dumps(portrait["camera"]),
        "options": json.dumps({"n_strands": 1000, "seed": seed})})
    assert response.status_code == 202, response.text
    return response.json()["id"]


@pytest.fixture(scope="module")
def done(client, settings, service_portrait) -> dict[str, str]:
    """One succeeded job of studio_a and one of studio_b."""
    ids = {"a": _submit(client, service_portrait, A, 1),
           "b": _submit(client, service_portrait, B, 2)}
    Worker(settings, worker_id="tenants-worker").run(exit_when_idle=True)
    for headers, job_id in ((A, ids["a"]), (B, ids["b"])):
        assert client.get(f"/v1/jobs/{job_id}", headers=headers).json()["status"] == "succeeded"
    return ids


def _is_404(response) -> None:
    assert response.status_code == 404, response.text
    assert response.json()["error"]["code"] == "unknown_job"


def test_keys_are_kept_only_as_hashes_with_their_tenants(client):
    table = client.app.state.keys
    stored = repr([vars(e) for e in table.entries])
    assert "key-a" not in stored and "root-key" not in stored and "old-form-key" not in stored
    assert {e.tenant for e in table.entries} >= {"studio_a", "studio_b", "ops"}
    assert table.lookup("key-a").tenant == "studio_a" and not table.lookup("key-a").admin
    assert table.lookup("root-key").admin
    assert table.lookup("old-form-key").tenant.startswith("key_")  # the old form still works
    assert table.lookup("key-") is None and table.lookup("key-a ") is None


def test_another_tenant_gets_404_for_everything_of_a_job(client, done):
    a_job = done["a"]
    for path in ("", "/result.glb", "/result.obj", "/hsd.json", "/preview.png"):
        assert client.get(f"/v1/jobs/{a_job}{path}", headers=A).status_code == 200, path
        _is_404(client.get(f"/v1/jobs/{a_job}{path}", headers=B))
        _is_404(client.get(f"/v1/jobs/{a_job}{path}", headers=OLD))
    _is_404(client.delete(f"/v1/jobs/{a_job}", headers=B))
    # A job that does not exist answers exactly the same.
    missing = client.get("/v1/jobs/00000000-0000-0000-0000-000000000000", headers=B)
    assert missing.json()["error"]["code"] == "unknown_job"
    assert client.get(f"/v1/jobs/{a_job}", headers=A).json()["tenant"] == "studio_a"


def test_blend_and_edit_only_reference_the_callers_own_jobs(client, done):
    body = {"jobs": [done["a"], done["b"]], "n_strands": 1000}
    _is_404(client.post("/v1/hairstyles/blend", json=body, headers=A))
    _is_404(client.post("/v1/hairstyles/blend", json=body, headers=B))
    _is_404(client.post("/v1/hairstyles/edit", json={"job": done["a"], "cut": 0.5},
                        headers=B))
    # An admin may blend any jobs; the blend job is the admin's own.
    response = client.post("/v1/hairstyles/blend", json=body, headers=ADMIN)
    assert response.status_code == 202, response.text
    blend_id = response.json()["id"]
    _is_404(client.get(f"/v1/jobs/{blend_id}", headers=A))
    assert client.delete(f"/v1/jobs/{blend_id}", headers=ADMIN).status_code == 200


def test_listing_shows_own_jobs_newest_first_with_cursor_pages(client, done,
                                                               service_portrait):
    extra = [_submit(client, service_portrait, A, seed) for seed in (10, 11, 12)]
    listed, cursor, pages = [], None, 0
    while True:
        params = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = client.get("/v1/jobs", headers=A, params=params).json()
        listed += [job["id"] for job in page["jobs"]]
        pages += 1
        cursor = page["next_cursor"]
        if cursor is None:
            break
    mine = set(extra) | {done["a"]}
    assert mine <= set(listed) and done["b"] not in listed and len(set(listed)) == len(listed)
    assert pages >= 2
    created = [client.get(f"/v1/jobs/{j}", headers=A).json()["created_at"] for j in listed]
    assert created == sorted(created, reverse=True)
    queued = client.get("/v1/jobs", headers=A, params={"status": "queued"}).json()["jobs"]
    assert {j["id"] for j in queued} == set(extra)
    everyone = {j["id"] for j in client.get("/v1/jobs", headers=ADMIN,
                                            params={"limit": 200}).json()["jobs"]}
    assert {done["a"], done["b"]} <= everyone
    assert client.get("/v1/jobs", headers=A, params={"cursor": "!!"}).status_code == 422
    for job_id in extra:
        assert client.delete(f"/v1/jobs/{job_id}", headers=A).status_code == 200


def test_deleting_a_finished_job_erases_its_rows_and_blobs(client, settings, done,
                                                           service_portrait):
    job_id = done["b"]
    db = Database(settings.database_url, run_migrations=False)

    def rows() -> dict[str, int]:
        with db.sessions() as session:
            return {table.__tablename__: session.scalar(
                select(func.count()).select_from(table).where(
                    (table.id if table is Job else table.job_id) == job_id))
                for table in (Job, JobInput, JobResult, JobAttempt)}

    assert rows()["jobs"] == 1 and rows()["job_results"] == 1 and rows()["job_attempts"] == 1
    assert client.delete(f"/v1/jobs/{job_id}", headers=B).status_code == 204
    assert rows() == {"jobs": 0, "job_inputs": 0, "job_results": 0, "job_attempts": 0}
    _is_404(client.get(f"/v1/jobs/{job_id}", headers=B))
    _is_404(client.get(f"/v1/jobs/{job_id}/result.glb", headers=B))
    _is_404(client.delete(f"/v1/jobs/{job_id}", headers=B))
    # A queued job's uploads are erased when it is cancelled.
    queued = _submit(client, service_portrait, B, 3)
    assert client.delete(f"/v1/jobs/{queued}", headers=B).status_code == 200
    with db.sessions() as session:
        assert not session.scalars(select(JobInput).where(JobInput.job_id == queued)).all()
    db.dispose()


def _make_job(session, tenant, *, status, created_ago=0.0, finished_ago=None, result=False):
    now = utcnow()
    job = Job(id=f"{tenant}-{status}-{created_ago:g}-{finished_ago}", kind="reconstruct",
              status=status, tenant=tenant, client_key_hash="h", options={}, params={},
              timings={}, created_at=now - dt.timedelta(seconds=created_ago),
              finished_at=None if finished_ago is None
              else now - dt.timedelta(seconds=finished_ago))
    job.inputs = [JobInput(name="portrait", data=b"x" * 10)]
    session.add(job)
    if result:
        session.add(JobResult(job_id=job.id, strands_npz=b"n", hsd_json="{}", n_strands=1,
                              n_points=2))
    return job.id


def test_the_purge_removes_expired_uploads_and_results_and_nothing_else(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'purge.db'}")
    with db.write_sessions() as session, session.begin():
        old_done = _make_job(session, "t", status=JobStatus.SUCCEEDED, created_ago=900,
                             finished_ago=500, result=True)
        new_done = _make_job(session, "t", status=JobStatus.SUCCEEDED, created_ago=900,
                             finished_ago=50, result=True)
        old_failed = _make_job(session, "t", status=JobStatus.FAILED, created_ago=900,
                               finished_ago=400)
        stale_queued = _make_job(session, "t", status=JobStatus.QUEUED, created_ago=200)
        fresh_queued = _make_job(session, "u", status=JobStatus.QUEUED, created_ago=10)
    removed = job_store.purge_expired(db, upload_ttl=100, result_ttl=300)
    assert removed == {"uploads": 1, "jobs": 2}
    with db.sessions() as session:
        remaining = {job.id: job for job in session.scalars(select(Job))}
        inputs = {row.job_id for row in session.scalars(select(JobInput))}
        results = {row.job_id for row in session.scalars(select(JobResult))}
    assert set(remaining) == {new_done, stale_queued, fresh_queued}
    assert old_done not in results and old_failed not in remaining and new_done in results
    assert remaining[stale_queued].status == "failed"
    assert remaining[stale_queued].error_code == "upload_expired"
    assert stale_queued not in inputs and fresh_queued in inputs
    assert remaining[fresh_queued].status == "queued"
    # Idempotent: a second node running it right after removes nothing more.
    assert job_store.purge_expired(db, upload_ttl=100, result_ttl=300) == {"uploads": 0,
                                                                           "jobs": 0}
    db.dispose()


def test_per_tenant_limits_answer_429_with_retry_after(tmp_path, service_chs_path,
                                                       service_portrait):
    settings = _settings(tmp_path, service_chs_path, max_active_jobs=2,
                         max_submissions_per_minute=3)
    with TestClient(create_app(settings, seed=False)) as client:
        first = [_submit(client, service_portrait, A, s) for s in (1, 2)]
        busy = client.post("/v1/jobs", headers=A, files={
            "portrait": ("p.png", service_portrait["portrait"], "image/png")})
        assert busy.status_code == 429, busy.text
        assert busy.json()["error"]["code"] == "too_many_jobs"
        assert int(busy.headers["Retry-After"]) >= 1
        _submit(client, service_portrait, B, 1)  # another tenant is not affected
        client.delete(f"/v1/jobs/{first[0]}", headers=A)  # cancelled: room for one more
        _submit(client, service_portrait, A, 3)
        client.delete(f"/v1/jobs/{first[1]}", headers=A)
        rate = client.post("/v1/jobs", headers=A, files={
            "portrait": ("p.png", service_portrait["portrait"], "image/png")})
        assert rate.status_code == 429 and rate.json()["error"]["code"] == "rate_limited"
        assert 1 <= int(rate.headers["Retry-After"]) <= 60
        spec = client.get("/openapi.json").json()
        for path in ("/v1/jobs", "/v1/hairstyles/blend", "/v1/hairstyles/edit"):
            answer = spec["paths"][path]["post"]["responses"]["429"]
            assert "Retry-After" in answer["headers"]


def test_workers_claim_round_robin_across_tenants(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'fair.db'}")
    with db.write_sessions() as session, session.begin():
        now = utcnow()
        for i in range(8):  # tenant a's burst arrives first
            session.add(Job(id=f"a{i}", kind="blend", tenant="a", client_key_hash="h",
                            options={}, params={}, timings={},
                            created_at=now - dt.timedelta(seconds=60 - i),
                            run_after=now - dt.timedelta(seconds=60 - i)))
        for i in range(3):
            session.add(Job(id=f"b{i}", kind="blend", tenant="b", client_key_hash="h",
                            options={}, params={}, timings={},
                            created_at=now - dt.timedelta(seconds=30 - i),
                            run_after=now - dt.timedelta(seconds=30 - i)))
    order = []
    while (job := claim_job(db, "w", 30)) is not None:
        order.append(job.id)
        assert complete_job(db, job, "w", strands_npz=b"", hsd_json="{}", camera=None,
                            n_strands=0, n_points=0, timings={}, chs_version=1)
    assert order[:6] == ["a0", "b0", "a1", "b1", "a2", "b2"], order
    assert sorted(order) == sorted([f"a{i}" for i in range(8)] + ["b0", "b1", "b2"])
    # b used the workers less in the last minutes (3 jobs against 8), so its new jobs go
    # first although a's are older, even while one of b's is already running.
    with db.write_sessions() as session, session.begin():
        for job_id, tenant, ago in (("a8", "a", 20), ("a9", "a", 19), ("b3", "b", 5),
                                    ("b4", "b", 4)):
            session.add(Job(id=job_id, kind="blend", tenant=tenant, client_key_hash="h",
                            options={}, params={}, timings={},
                            created_at=now - dt.timedelta(seconds=ago),
                            run_after=now - dt.timedelta(seconds=ago)))
    held = claim_job(db, "w1", 30)
    assert [held.id, claim_job(db, "w2", 30).id, claim_job(db, "w3", 30).id] \
        == ["b3", "b4", "a8"]
    db.dispose()


def test_request_bounds_come_from_the_library_option_models(client, done):
    from struct2hair.diffusion import MIN_STRANDS
    from struct2hair.pipeline import PipelineOptions

    too_few = client.post("/v1/hairstyles/edit", headers=A,
                          json={"job": done["a"], "cut": 0.5, "n_strands": MIN_STRANDS // 2})
    assert too_few.status_code == 422, too_few.text
    seed_max = next(m.le for m in PipelineOptions.model_fields["seed"].metadata
                    if getattr(m, "le", None) is not None)
    over = client.post("/v1/hairstyles/edit", headers=A,
                       json={"job": done["a"], "cut": 0.5, "seed": seed_max + 1})
    assert over.status_code == 422
    ok = client.post("/v1/hairstyles/edit", headers=A,
                     json={"job": done["a"], "cut": 0.5, "seed": seed_max})
    assert ok.status_code == 202, ok.text
    assert client.delete(f"/v1/jobs/{ok.json()['id']}", headers=A).status_code == 200
    spec = client.get("/openapi.json").json()["components"]["schemas"]["EditRequest"]
    assert spec["properties"]["n_strands"]["minimum"] == MIN_STRANDS
    assert spec["properties"]["seed"]["maximum"] == seed_max
