"""``/metrics``: admin only; database gauges and event counters move as jobs run."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from PIL import Image
from prometheus_client.parser import text_string_to_metric_families

from db.settings import Settings
from worker.runner import Worker

USER = {"X-API-Key": "m-user"}
ADMIN = {"X-API-Key": "m-admin"}


@pytest.fixture(scope="module")
def settings(tmp_path_factory, service_chs_path) -> Settings:
    folder = tmp_path_factory.mktemp("metrics")
    return Settings(database_url=f"sqlite:///{folder / 'metrics.db'}",
                    api_keys="studio_m:m-user", admin_keys="m-admin",
                    chs_seed_path=str(service_chs_path), poll_seconds=0.05, max_attempts=1)


def _scrape(client, headers=ADMIN) -> dict[tuple, float]:
    response = client.get("/metrics", headers=headers)
    assert response.status_code == 200, response.text
    samples = {}
    for family in text_string_to_metric_families(response.text):
        for sample in family.samples:
            samples[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
    return samples


def _value(samples, name, **labels) -> float:
    return samples.get((name, tuple(sorted(labels.items()))), 0.0)


def test_metrics_need_an_admin_key(client):
    assert client.get("/metrics").status_code == 401
    assert client.get("/metrics", headers=USER).status_code == 403
    bearer = client.get("/metrics", headers={"Authorization": "Bearer m-admin"})
    assert bearer.status_code == 200 and "struct2hair_chs_version" in bearer.text


def test_counters_and_gauges_move_as_jobs_run(client, settings, service_portrait):
    before = _scrape(client)
    assert _value(before, "struct2hair_chs_version") >= 1
    assert _value(before, "struct2hair_chs_centres") > 0
    good = client.post("/v1/jobs", headers=USER, files={
        "portrait": ("p.png", service_portrait["portrait"], "image/png"),
        "mask": ("m.png", service_portrait["mask"], "image/png")}, data={
        "camera": json.dumps(service_portrait["camera"]),
        # The thesis method: its stages (diffusion) run on the small CHS index the service
        # was seeded with; the fitted method would build its retrieval library first.
        "options": json.dumps({"n_strands": 1000, "method": "thesis"})})
    blank = io.BytesIO()
    Image.fromarray(np.full((120, 100, 3), 128, np.uint8)).save(blank, format="PNG")
    bad = client.post("/v1/jobs", headers=USER, files={
        "portrait": ("blank.png", blank.getvalue(), "image/png")})
    assert good.status_code == 202 and bad.status_code == 202
    queued = _scrape(client)
    assert _value(queued, "struct2hair_jobs", status="queued", tenant="studio_m") == 2
    Worker(settings, worker_id="metrics-worker").run(exit_when_idle=True)
    after = _scrape(client)
    failed = client.get(f"/v1/jobs/{bad.json()['id']}", headers=USER).json()
    assert failed["status"] == "failed"
    code = failed["error"]["code"]
    assert _value(after, "struct2hair_job_failures_total", code=code) \
        == _value(before, "struct2hair_job_failures_total", code=code) + 1
    for outcome in ("succeeded", "failed"):
        assert _value(after, "struct2hair_jobs_finished_total", outcome=outcome,
                      tenant="studio_m") \
            == _value(before, "struct2hair_jobs_finished_total", outcome=outcome,
                      tenant="studio_m") + 1
    assert _value(after, "struct2hair_stage_seconds_count", stage="diffusion") \
        == _value(before, "struct2hair_stage_seconds_count", stage="diffusion") + 1
    assert _value(after, "struct2hair_worker_heartbeats_total") \
        > _value(before, "struct2hair_worker_heartbeats_total")
    assert _value(after, "struct2hair_jobs", status="succeeded", tenant="studio_m") == 1
    assert _value(after, "struct2hair_jobs", status="queued", tenant="studio_m") == 0
