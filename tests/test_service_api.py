"""The REST API in-process on SQLite: auth, validation of every bad input, idempotency,
cancellation, admin CHS routes and health. (Jobs that run the pipeline: test_service_jobs.)
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from db.settings import Settings
from service.main import create_app

USER = {"X-API-Key": "user-key-1"}
ADMIN = {"X-API-Key": "admin-key-1"}


def _png(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(array).save(buffer, format="PNG")
    return buffer.getvalue()


@pytest.fixture(scope="module")
def settings(tmp_path_factory, service_chs_path) -> Settings:
    folder = tmp_path_factory.mktemp("service_api")
    return Settings(database_url=f"sqlite:///{folder / 'api.db'}",
                    api_keys="user-key-1,user-key-2", admin_keys="admin-key-1",
                    max_upload_bytes=3_000_000, max_pixels=2_000_000,
                    chs_seed_path=str(service_chs_path))


@pytest.fixture(scope="module")
def portrait_bytes(grace_hopper_path) -> bytes:
    return grace_hopper_path.read_bytes()


def _submit(client, portrait, headers=USER, **fields):
    files = {"portrait": ("portrait.jpg", portrait, "image/jpeg")}
    for name in ("trimap", "mask"):
        if name in fields:
            files[name] = (f"{name}.png", fields.pop(name), "image/png")
    data = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in fields.items()}
    return client.post("/v1/jobs", files=files, data=data, headers=headers)


def _error(response, status: int, code: str | None = None) -> dict:
    assert response.status_code == status, response.text
    body = response.json()["error"]
    assert body["message"]
    if code is not None:
        assert body["code"] == code, body
    return body


# ---------------------------------------------------------------------- auth
def test_missing_and_wrong_keys_are_refused(client):
    _error(client.get("/v1/jobs/x"), 401, "unauthorized")
    _error(client.get("/v1/jobs/x", headers={"X-API-Key": "user-key-1x"}), 401)
    _error(client.get("/v1/jobs/x", headers={"X-API-Key": ""}), 401)
    _error(client.get("/v1/admin/chs", headers=USER), 403, "forbidden")
    _error(client.delete("/v1/admin/chs/anything", headers={"X-API-Key": "user-key-2"}), 403)
    _error(client.get("/v1/admin/chs"), 401)
    assert client.get("/v1/admin/chs", headers=ADMIN).status_code == 200
    # Admin keys are valid user keys too; an unknown job is 404 once authenticated.
    _error(client.get("/v1/jobs/nope", headers=ADMIN), 404, "unknown_job")


def test_no_configured_key_generates_one_instead_of_running_open(tmp_path, capsys):
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'open.db'}"), seed=False)
    printed = capsys.readouterr().err
    assert "generated admin key" in printed
    key = printed.rsplit(": ", 1)[-1].strip()
    with TestClient(app) as open_client:
        _error(open_client.get("/v1/admin/chs"), 401)
        assert open_client.get("/v1/admin/chs", headers={"X-API-Key": key}).status_code == 200


# ---------------------------------------------------------------------- bad input
def test_upload_over_the_cap_is_413_before_reading_it(client, settings):
    big = b"\xff\xd8" + b"\0" * (settings.max_upload_bytes + 10)
    _error(_submit(client, big), 413, "upload_too_large")

    def chunks():  # no Content-Length: the body is streamed, cut at the cap
        for _ in range(40):
            yield b"\0" * 100_000

    response = client.post("/v1/jobs", content=chunks(), headers={
        **USER, "Content-Type": "multipart/form-data; boundary=x"})
    _error(response, 413, "upload_too_large")


def test_too_many_pixels_is_413(client):
    bomb = _png(np.zeros((2000, 1500, 3), np.uint8))  # 3 MP > 2 MP, a small file
    assert len(bomb) < 100_000
    body = _error(_submit(client, bomb), 413, "image_too_large")
    assert "pixels" in body["message"]


@pytest.mark.parametrize("payload", [b"not an image at all", b"", b"\x89PNG\r\n\x1a\n\0\0\0"])
def test_not_an_image_or_corrupt_is_422(client, payload):
    _error(_submit(client, payload), 422, "invalid_image")


def test_truncated_jpeg_is_422(client, portrait_bytes):
    _error(_submit(client, portrait_bytes[: len(portrait_bytes) // 3]), 422, "invalid_image")


def test_trimap_of_another_size_is_422(client, portrait_bytes):
    trimap = _png(np.full((100, 80), 128, np.uint8))
    body = _error(_submit(client, portrait_bytes, trimap=trimap), 422, "invalid_image")
    assert "trimap" in body["message"]
    both = _submit(client, portrait_bytes, trimap=trimap, mask=trimap)
    _error(both, 422)


@pytest.mark.parametrize("options, code", [
    ("{not json", "invalid_options"),
    ("[1, 2]", "invalid_options"),
    ({"n_strands": "many"}, "invalid_options"),
    ({"n_strands": 10}, "invalid_options"),
    ({"no_such_option": 1}, "invalid_options"),
    ({"callback_url": "http://example.com/hook"}, "invalid_callback"),
    ({"callback_url": "ftp://x"}, "invalid_callback"),
])
def test_malformed_options_are_422(client, portrait_bytes, options, code):
    _error(_submit(client, portrait_bytes, options=options), 422, code)


@pytest.mark.parametrize("camera, code", [
    ("{", "invalid_camera"),
    ({"P": [[1, 0, 0]]}, "invalid_camera"),
    ({"P": [[1, 0, 0, 0], [0, 1, 0, float("nan")]]}, "invalid_camera"),
    ({"P": [[900, 0, 0, 256], [0, -900, 0, 300]], "image_size": [100, 100]}, "invalid_camera"),
    ("42", "invalid_camera"),
])
def test_malformed_camera_is_422(client, portrait_bytes, camera, code):
    _error(_submit(client, portrait_bytes, camera=camera), 422, code)


def test_unknown_job_is_404_everywhere(client):
    for path in ("/v1/jobs/0000", "/v1/jobs/0000/result.glb", "/v1/jobs/0000/hsd.json",
                 "/v1/jobs/0000/preview.png", "/v1/jobs/" + "x" * 300):
        _error(client.get(path, headers=USER), 404, "unknown_job")
    _error(client.delete("/v1/jobs/0000", headers=USER), 404, "unknown_job")
    _error(client.post("/v1/hairstyles/edit", json={"job": "0000", "cut": 0.5},
                       headers=USER), 404, "unknown_job")
    _error(client.post("/v1/hairstyles/blend", json={"jobs": ["a", "b"]}, headers=USER), 404)


# ---------------------------------------------------------------------- accepted jobs
def test_submit_accepts_polls_is_idempotent_and_cancels(client, portrait_bytes):
    camera = {"P": [[900, 0, 0, 256], [0, -900, 0, 300]], "image_size": [512, 600]}
    options = {"n_strands": 1000, "seed": 3}
    first = _submit(client, portrait_bytes, camera=camera, options=options,
                    headers={**USER, "Idempotency-Key": "abc-1"})
    assert first.status_code == 202, first.text
    job_id = first.json()["id"]
    assert first.headers["Location"] == f"/v1/jobs/{job_id}"
    again = _submit(client, portrait_bytes, camera=camera, options=options,
                    headers={**USER, "Idempotency-Key": "abc-1"})
    assert again.status_code == 202 and again.json()["id"] == job_id
    assert again.headers.get("Idempotent-Replayed") == "true"
    # The same key from another API key is another client's key: a new job.
    other = _submit(client, portrait_bytes, camera=camera, options=options,
                    headers={"X-API-Key": "user-key-2", "Idempotency-Key": "abc-1"})
    assert other.json()["id"] != job_id
    conflict = _submit(client, portrait_bytes, options={"n_strands": 2000},
                       headers={**USER, "Idempotency-Key": "abc-1"})
    _error(conflict, 409, "idempotency_conflict")

    view = client.get(f"/v1/jobs/{job_id}", headers=USER).json()
    assert view["status"] == "queued" and view["progress"] == 0.0 and view["attempts"] == 0
    assert view["links"]["self"] == f"/v1/jobs/{job_id}" and not view["links"]["result"]
    _error(client.get(f"/v1/jobs/{job_id}/result.obj", headers=USER), 409, "job_not_ready")
    _error(client.post("/v1/hairstyles/edit", json={"job": job_id, "cut": 0.5},
                       headers=USER), 409, "job_not_ready")
    cancelled = client.delete(f"/v1/jobs/{job_id}", headers=USER)
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    # Deleting a finished (here: cancelled) job erases it: 204, then 404.
    assert client.delete(f"/v1/jobs/{job_id}", headers=USER).status_code == 204
    _error(client.get(f"/v1/jobs/{job_id}", headers=USER), 404, "unknown_job")
    client.delete(f"/v1/jobs/{other.json()['id']}", headers=USER)


def test_edit_and_blend_requests_are_validated(client):
    _error(client.post("/v1/hairstyles/blend", json={"jobs": ["a"]}, headers=USER), 422)
    _error(client.post("/v1/hairstyles/edit", json={"job": "a", "cut": 2}, headers=USER), 422)
    _error(client.post("/v1/hairstyles/edit", json={"job": "a", "colour": 1}, headers=USER),
           422)
    _error(client.post("/v1/hairstyles/edit", content=b"{", headers={
        **USER, "Content-Type": "application/json"}), 422, "invalid_request")


# ---------------------------------------------------------------------- admin + health
def test_admin_append_list_and_remove_sources(client, service_chs_path):
    from struct2hair.chs import CHSDatabase
    from struct2hair.formats import strands_to_bytes
    from struct2hair.hsd import hsd_from_chs

    before = client.get("/v1/admin/chs", headers=ADMIN).json()
    chs = CHSDatabase.load(service_chs_path)
    assert before["n_centres"] == len(chs) and before["n_points"] == chs.n_points
    assert {s["name"] for s in before["sources"]} == set(chs.sources.tolist())

    hsd = hsd_from_chs(chs, str(chs.sources[0]))
    files = {"file": ("mine.json", hsd.dumps().encode(), "application/json")}
    added = client.post("/v1/admin/hsds", files=files, headers=ADMIN)
    assert added.status_code == 201, added.text
    assert added.json() == {"source": "mine", "kind": "hsd", "n_centres": len(hsd.strokes),
                            "version": before["version"] + 1}
    _error(client.post("/v1/admin/hsds", files=files, headers=ADMIN), 409, "duplicate_source")
    _error(client.post("/v1/admin/hsds", files=files, headers=USER), 403)

    strands = chs.centres()
    data = {"file": ("hairstyle.data", strands_to_bytes(strands, "data"), "application/x")}
    added = client.post("/v1/admin/hsds", files=data, data={"source": "usc_like", "k": "5"},
                        headers=ADMIN)
    assert added.status_code == 201, added.text
    assert added.json()["kind"] == "hairstyle" and added.json()["n_centres"] == 5

    after = client.get("/v1/admin/chs", headers=ADMIN).json()
    assert after["n_centres"] == before["n_centres"] + len(hsd.strokes) + 5
    assert after["version"] == before["version"] + 2
    bad = {"file": ("bad.json", b'{"strokes": 3}', "application/json")}
    _error(client.post("/v1/admin/hsds", files=bad, headers=ADMIN), 422, "invalid_file")
    garbage = {"file": ("bad.data", b"\x05\0\0\0garbage", "application/octet-stream")}
    _error(client.post("/v1/admin/hsds", files=garbage, headers=ADMIN), 422, "invalid_file")
    _error(client.post("/v1/admin/hsds", files=files, data={"source": "../etc"},
                       headers=ADMIN), 422, "invalid_source")

    for name in ("mine", "usc_like"):
        removed = client.delete(f"/v1/admin/chs/{name}", headers=ADMIN)
        assert removed.status_code == 200 and removed.json()["source"] == name
    _error(client.delete("/v1/admin/chs/mine", headers=ADMIN), 404, "unknown_source")
    final = client.get("/v1/admin/chs", headers=ADMIN).json()
    assert final["n_centres"] == before["n_centres"] and final["version"] == before["version"] + 4


def test_health_and_readiness(client, settings):
    from db import queue

    assert client.get("/healthz").json() == {"status": "ok"}
    not_ready = client.get("/readyz")
    assert not_ready.status_code == 503
    assert not_ready.json()["database"] and not_ready.json()["chs_centres"] > 0
    assert not_ready.json()["workers"] == 0
    queue.beat(client.app.state.db, "test-worker", hostname="h", pid=1, current_job=None,
               chs_version=1)
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["ready"] and ready.json()["workers"] == 1


def test_openapi_and_demo_page_are_served(client):
    spec = client.get("/openapi.json").json()
    assert "/v1/jobs" in spec["paths"] and "/v1/admin/hsds" in spec["paths"]
    assert client.get("/docs").status_code == 200
    page = client.get("/")
    assert page.status_code == 200 and 'id="state"' in page.text
    assert "/static/node_modules/three/build/three.module.js" in page.text
    assert client.get("/static/app.js").status_code == 200
