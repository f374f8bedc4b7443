"""Jobs through the API and a real worker (in this process, on SQLite, the real pipeline
with small inputs): results in every format, no_face, retries, cancellation, SIGTERM
release, blend/edit, callbacks, and an admin append that changes retrieval live.
"""

from __future__ import annotations

import http.server
import io
import json
import threading
import time

import numpy as np
import pytest
from PIL import Image
from sqlalchemy import select, update

from db.callbacks import SIGNATURE_HEADER, TIMESTAMP_HEADER, verify
from db.engine import Database
from db.models import Job, JobAttempt, JobInput
from db.settings import Settings
from worker.runner import Worker

USER = {"X-API-Key": "user-key"}
ADMIN = {"X-API-Key": "admin-key"}


@pytest.fixture(scope="module")
def settings(tmp_path_factory, service_chs_path) -> Settings:
    folder = tmp_path_factory.mktemp("service_jobs")
    return Settings(database_url=f"sqlite:///{folder / 'jobs.db'}", api_keys="user-key",
                    admin_keys="admin-key", chs_seed_path=str(service_chs_path),
                    max_attempts=2, retry_backoff_seconds=0.05, poll_seconds=0.05,
                    lease_seconds=30, callback_allowed_hosts="127.0.0.1",
                    callback_secret="s3cret", callback_backoff_seconds=0.05)


@pytest.fixture(scope="module")
def worker(settings):
    """One worker for the module: it is never restarted (the CHS reload test needs that)."""
    return Worker(settings, worker_id="test-worker")


def _drain(worker: Worker) -> None:
    worker.stop_event.clear()
    worker._exited.clear()
    worker.run(exit_when_idle=True)


def _submit(client, portrait: dict, *, options=None, camera=True, mask=True, **extra):
    files = {"portrait": ("p.png", portrait["portrait"], "image/png")}
    if mask:
        files["mask"] = ("m.png", portrait["mask"], "image/png")
    # These jobs exercise the CHS index the service keeps: the thesis method uses it.
    data = {"options": json.dumps({"n_strands": 1000, "method": "thesis", **(options or {})})}
    if camera:
        data["camera"] = json.dumps(portrait["camera"])
    response = client.post("/v1/jobs", files=files, data=data, headers={**USER, **extra})
    assert response.status_code == 202, response.text
    return response.json()["id"]


def _job(client, job_id) -> dict:
    return client.get(f"/v1/jobs/{job_id}", headers=USER).json()


@pytest.fixture(scope="module")
def finished_jobs(client, worker, service_portrait) -> list[str]:
    ids = [_submit(client, service_portrait, options={"seed": seed}) for seed in (1, 2)]
    _drain(worker)
    return ids


def test_a_job_succeeds_and_every_format_round_trips(client, settings, finished_jobs,
                                                     tmp_path_factory):
    from struct2hair.formats import strands_from_bytes
    from struct2hair.hsd import HSD

    job_id = finished_jobs[0]
    view = _job(client, job_id)
    assert view["status"] == "succeeded", view
    assert view["progress"] == 1.0 and view["attempts"] == 1 and view["error"] is None
    assert {"hair_region", "orientation", "hsd", "diffusion"} <= set(view["timings"])
    assert set(view["links"]["result"]) == {"glb", "data", "hair", "obj", "usda", "cards.glb"}
    cards = client.get(view["links"]["result"]["cards.glb"], headers=USER)
    assert cards.status_code == 200 and cards.headers["content-type"] == "model/gltf-binary"
    (tmp_path_factory.mktemp("cards") / "cards.glb").write_bytes(cards.content)  # validated
    compact = client.get(view["links"]["result"]["glb"] + "?compact=true", headers=USER)
    assert len(compact.content) < len(client.get(view["links"]["result"]["glb"],
                                                 headers=USER).content)
    reference = None
    types = {"glb": "model/gltf-binary", "data": "application/octet-stream",
             "hair": "application/octet-stream", "obj": "model/obj", "usda": "model/vnd.usda"}
    for fmt, content_type in types.items():
        response = client.get(view["links"]["result"][fmt], headers=USER)
        assert response.status_code == 200, response.text
        assert response.headers["content-type"].startswith(content_type)
        strands = strands_from_bytes(response.content, fmt)
        assert len(strands) == 1000 and strands.dim == 3
        if reference is None:
            reference = strands
        assert strands.n_points == reference.n_points
        np.testing.assert_allclose(strands.points, reference.points, atol=1e-4)
    hsd = HSD.from_json(client.get(view["links"]["hsd"], headers=USER).content)
    assert len(hsd.strokes) > 0 and hsd.strokes.dim == 3
    preview = Image.open(io.BytesIO(client.get(view["links"]["preview"], headers=USER).content))
    assert preview.format == "PNG" and preview.size[0] > 0
    # Metres on a head: the hair stays within half a metre of the head centre.
    assert np.abs(reference.points).max() < 0.5
    with Database(settings.database_url, run_migrations=False).sessions() as session:
        assert session.scalars(select(JobInput).where(JobInput.job_id == job_id)).first() is None


def test_a_portrait_without_a_face_fails_at_once_with_no_face(client, worker):
    from skimage import data

    # A real photo without a face (coffee cup); the job fails, the upload was accepted.
    buffer = io.BytesIO()
    Image.fromarray(data.coffee()[::2, ::2]).save(buffer, format="PNG")
    response = client.post("/v1/jobs", files={"portrait": ("c.png", buffer.getvalue())},
                           data={"options": json.dumps({"n_strands": 1000})}, headers=USER)
    assert response.status_code == 202
    _drain(worker)
    view = _job(client, response.json()["id"])
    assert view["status"] == "failed" and view["attempts"] == 1
    assert view["error"]["code"] == "no_face" and view["error"]["message"]


def test_internal_failures_retry_with_backoff_then_fail(client, settings, worker,
                                                        service_portrait):
    job_id = _submit(client, service_portrait)
    db = Database(settings.database_url, run_migrations=False)
    with db.sessions() as session, session.begin():  # a job the code cannot run
        session.execute(update(Job).where(Job.id == job_id)
                        .values(options={"n_strands": "not a number"}))
    _drain(worker)
    deadline = time.monotonic() + 10
    while _job(client, job_id)["status"] == "queued" and time.monotonic() < deadline:
        _drain(worker)  # the retry waits out its backoff
        time.sleep(0.05)
    view = _job(client, job_id)
    assert view["status"] == "failed" and view["attempts"] == settings.max_attempts
    assert view["error"]["code"] == "internal_error"
    with db.sessions() as session:
        outcomes = session.scalars(select(JobAttempt.outcome).where(JobAttempt.job_id == job_id)
                                   .order_by(JobAttempt.attempt)).all()
    assert outcomes == ["retry", "failed"]


def _run_in_thread(worker):
    worker.stop_event.clear()
    worker._exited.clear()
    thread = threading.Thread(target=worker.run, kwargs={"exit_when_idle": True})
    thread.start()
    return thread


def _wait_running(client, job_id, stages=("hair_region", "orientation", "tracing", "sketch")):
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        view = _job(client, job_id)
        if view["status"] == "running" and view["stage"] in stages:
            return view
        time.sleep(0.02)
    raise AssertionError(f"job never reached {stages}: {view}")


def test_cancel_a_running_job_between_stages(client, worker, service_portrait):
    job_id = _submit(client, service_portrait)
    thread = _run_in_thread(worker)
    _wait_running(client, job_id)
    response = client.delete(f"/v1/jobs/{job_id}", headers=USER)
    assert response.status_code == 202 and response.json()["cancel_requested"]
    thread.join(timeout=60)
    view = _job(client, job_id)
    assert view["status"] == "cancelled" and view["error"]["code"] == "cancelled"
    assert client.get(f"/v1/jobs/{job_id}/result.glb", headers=USER).status_code == 409


def test_sigterm_hands_the_job_back_and_another_worker_finishes_it(client, settings,
                                                                    service_portrait):
    job_id = _submit(client, service_portrait)
    first = Worker(settings, worker_id="stopping")
    thread = _run_in_thread(first)
    _wait_running(client, job_id)
    first.stop()  # what the SIGTERM handler does
    thread.join(timeout=60)
    view = _job(client, job_id)
    assert view["status"] == "queued" and view["attempts"] == 0 and view["stage"] is None
    second = Worker(settings, worker_id="finishing")
    second.run(exit_when_idle=True)
    view = _job(client, job_id)
    assert view["status"] == "succeeded" and view["attempts"] == 1


def test_blend_and_edit_jobs_use_stored_hsds(client, worker, finished_jobs):
    from struct2hair.formats import strands_from_bytes

    blend = client.post("/v1/hairstyles/blend", headers=USER, json={
        "jobs": finished_jobs, "weights": [3, 1], "n_strands": 1000, "seed": 0})
    assert blend.status_code == 202, blend.text
    edit = client.post("/v1/hairstyles/edit", headers=USER, json={
        "job": finished_jobs[0], "cut": 0.5, "n_strands": 1000})
    assert edit.status_code == 202, edit.text
    _drain(worker)
    source = strands_from_bytes(client.get(f"/v1/jobs/{finished_jobs[0]}/result.data",
                                           headers=USER).content, "data")
    for response, kind in ((blend, "blend"), (edit, "edit")):
        view = _job(client, response.json()["id"])
        assert view["status"] == "succeeded" and view["kind"] == kind, view
        strands = strands_from_bytes(client.get(view["links"]["result"]["data"],
                                                headers=USER).content, "data")
        assert len(strands) == 1000
        if kind == "edit":  # every stroke was cut to half: the hair is clearly shorter
            assert np.median(strands.lengths()) < 0.8 * np.median(source.lengths())


class _Hook(http.server.BaseHTTPRequestHandler):
    received: list = []
    fail_first = True

    def do_POST(self):  # noqa: N802 - http.server's name
        body = self.rfile.read(int(self.headers["Content-Length"]))
        _Hook.received.append((dict(self.headers), body))
        status = 500 if _Hook.fail_first else 204
        _Hook.fail_first = False
        self.send_response(status)
        self.end_headers()

    def log_message(self, *args):
        pass


def test_callback_is_signed_and_retried(client, worker, service_portrait, settings):
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Hook)  # any free port
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/hook"
        job_id = _submit(client, service_portrait, options={"callback_url": url})
        _drain(worker)
        deadline = time.monotonic() + 20
        while len(_Hook.received) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        server.shutdown()
        server.server_close()
    assert len(_Hook.received) == 2  # a 500 first, then delivered
    headers, body = _Hook.received[-1]
    assert verify(body, settings.callback_secret, headers[TIMESTAMP_HEADER],
                  headers[SIGNATURE_HEADER])
    assert not verify(body + b" ", settings.callback_secret, headers[TIMESTAMP_HEADER],
                      headers[SIGNATURE_HEADER])
    payload = json.loads(body)
    assert payload["id"] == job_id and payload["status"] == "succeeded"


def test_admin_append_changes_a_later_jobs_retrieval_without_restart(
        client, worker, service_portrait, finished_jobs):
    first = _job(client, finished_jobs[0])
    seeded = {s["name"] for s in client.get("/v1/admin/chs", headers=ADMIN).json()["sources"]}
    hsd_json = client.get(first["links"]["hsd"], headers=USER).content
    used = {p["source"] for p in json.loads(hsd_json)["provenance"]}
    assert used and used <= seeded
    added = client.post("/v1/admin/hsds", headers=ADMIN,
                        files={"file": ("from_first.json", hsd_json, "application/json")})
    assert added.status_code == 201, added.text
    for name in seeded:  # leave only the appended HSD in the index
        assert client.delete(f"/v1/admin/chs/{name}", headers=ADMIN).status_code == 200
    job_id = _submit(client, service_portrait, options={"seed": 1})
    _drain(worker)  # the same worker object: it reloads the index, no restart
    view = _job(client, job_id)
    assert view["status"] == "succeeded", view
    assert view["chs_version"] > first["chs_version"]
    provenance = json.loads(client.get(view["links"]["hsd"], headers=USER).content)["provenance"]
    assert {p["source"] for p in provenance} == {"from_first"}
