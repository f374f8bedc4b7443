"""The service as real processes: API (uvicorn) + worker processes, on PostgreSQL (scale-out)
and on SQLite (``struct2hair serve`` embedded mode): 20 concurrent submissions, a worker
killed with SIGKILL mid-job, and the demo page in headless Chromium.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import func, select

from db.engine import Database
from db.models import Job, JobAttempt, JobResult, WorkerHeartbeat

ROOT = Path(__file__).resolve().parents[1]
KEY = "e2e-user-key"
HEADERS = {"X-API-Key": KEY}


class Processes:
    """The processes a test starts; every one is stopped (then killed) at the end."""

    def __init__(self, env: dict[str, str]):
        self.env = env
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, env=self.env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        self.procs.append(proc)
        return proc

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
            # Each process leads its own group: no child of it (a worker) may outlive it.
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


def _env(database_url: str, chs_path, **extra) -> dict[str, str]:
    env = dict(os.environ)
    env.update({"STRUCT2HAIR_DATABASE_URL": database_url, "STRUCT2HAIR_API_KEYS": KEY,
                "STRUCT2HAIR_ADMIN_KEYS": "e2e-admin-key",
                "STRUCT2HAIR_CHS_SEED_PATH": str(chs_path), "STRUCT2HAIR_POLL_SECONDS": "0.1",
                "STRUCT2HAIR_LOG_LEVEL": "WARNING", "PYTHONPATH": str(ROOT)})
    env.update({f"STRUCT2HAIR_{k.upper()}": str(v) for k, v in extra.items()})
    return env


def _free_port() -> int:
    """A TCP port that is free on 127.0.0.1 now (so that parallel test runs don't collide)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_ready(base: str, workers: int, timeout: float = 120,
                server: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        # A server that exited (say, its port was taken) must not be mistaken for another one.
        assert server is None or server.poll() is None, f"the server exited ({server.returncode})"
        try:
            last = httpx.get(f"{base}/readyz", timeout=2)
            if last.status_code == 200 and last.json()["workers"] >= workers:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"service at {base} never became ready: {last and last.text}")


def _submit(base: str, portrait: dict, seed: int) -> str:
    response = httpx.post(f"{base}/v1/jobs", headers=HEADERS, timeout=60, files={
        "portrait": ("p.png", portrait["portrait"], "image/png"),
        "mask": ("m.png", portrait["mask"], "image/png")}, data={
        "camera": json.dumps(portrait["camera"]),
        "options": json.dumps({"n_strands": 1000, "seed": seed, "method": "thesis"})})
    assert response.status_code == 202, response.text
    return response.json()["id"]


def _wait_done(base: str, job_ids, timeout: float) -> dict[str, dict]:
    deadline = time.monotonic() + timeout
    views: dict[str, dict] = {}
    pending = set(job_ids)
    while pending and time.monotonic() < deadline:
        for job_id in list(pending):
            view = httpx.get(f"{base}/v1/jobs/{job_id}", headers=HEADERS, timeout=10).json()
            views[job_id] = view
            if view["status"] in ("succeeded", "failed", "cancelled"):
                pending.discard(job_id)
        time.sleep(0.3)
    assert not pending, {j: views.get(j) for j in pending}
    return views


@pytest.fixture(scope="module")
def postgres_service(postgres_url, service_chs_path):
    """API + 2 separate worker processes on PostgreSQL (the scale-out deployment)."""
    port = _free_port()
    processes = Processes(_env(postgres_url, service_chs_path))
    try:
        api = processes.start("-m", "uvicorn", "service.main:create_app", "--factory",
                              "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning")
        for _ in range(2):
            processes.start("-m", "worker")
        base = f"http://127.0.0.1:{port}"
        _wait_ready(base, workers=2, server=api)
        yield base, postgres_url
    finally:
        processes.stop()


def test_twenty_concurrent_submissions_each_run_exactly_once(postgres_service,
                                                            service_portrait):
    base, url = postgres_service
    with ThreadPoolExecutor(max_workers=20) as pool:
        job_ids = list(pool.map(lambda seed: _submit(base, service_portrait, seed), range(20)))
    assert len(set(job_ids)) == 20
    views = _wait_done(base, job_ids, timeout=200)
    assert all(v["status"] == "succeeded" and v["attempts"] == 1 for v in views.values()), views
    db = Database(url, run_migrations=False)
    with db.sessions() as session:
        attempts = session.execute(select(JobAttempt.job_id, JobAttempt.outcome, JobAttempt
                                          .worker_id).where(JobAttempt.job_id.in_(job_ids))).all()
        results = session.scalar(select(func.count()).select_from(JobResult)
                                 .where(JobResult.job_id.in_(job_ids)))
    db.dispose()
    assert sorted(a.job_id for a in attempts) == sorted(job_ids)  # one run per job
    assert {a.outcome for a in attempts} == {"succeeded"}
    assert results == 20
    assert len({a.worker_id for a in attempts}) == 2  # both workers took jobs


class DevTools:
    """A tiny Chrome DevTools Protocol client over a hand-rolled websocket (RFC 6455)."""

    def __init__(self, ws_url: str, timeout: float = 60):
        import base64
        import socket
        from urllib.parse import urlsplit

        parts = urlsplit(ws_url)
        self.sock = socket.create_connection((parts.hostname, parts.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {parts.path} HTTP/1.1\r\nHost: {parts.netloc}\r\n"
                           "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        assert head.startswith(b"HTTP/1.1 101"), head
        self.next_id = 0

    def _read(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            data += chunk
        return data

    def _frame(self) -> bytes:
        payload = b""
        while True:
            first, second = self._read(2)
            length = second & 0x7F
            if length == 126:
                length = int.from_bytes(self._read(2), "big")
            elif length == 127:
                length = int.from_bytes(self._read(8), "big")
            payload += self._read(length)
            if first & 0x80:  # FIN
                return payload

    def call(self, method: str, **params):
        self.next_id += 1
        body = json.dumps({"id": self.next_id, "method": method, "params": params}).encode()
        mask = os.urandom(4)
        header = bytes([0x81])
        if len(body) < 126:
            header += bytes([0x80 | len(body)])
        else:
            header += bytes([0x80 | 127]) + len(body).to_bytes(8, "big")
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(body))
        self.sock.sendall(header + mask + masked)
        while True:
            message = json.loads(self._frame())
            if message.get("id") == self.next_id:
                assert "error" not in message, message
                return message["result"]

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def chromium() -> str:
    """Path of headless Chromium (STRUCT2HAIR_CHROMIUM, else ``chromium`` on PATH)."""
    from conftest import skip_unless_ci

    path = os.environ.get("STRUCT2HAIR_CHROMIUM") or shutil.which("chromium") \
        or shutil.which("chromium-browser")
    if path is None or not os.access(path, os.X_OK):
        skip_unless_ci(f"chromium is not installed ({path or 'not on PATH'}; scripts/test "
                       "installs Debian's package)")
    return path


def test_demo_page_uploads_follows_and_shows_the_hair_in_headless_chromium(
        chromium, postgres_service, service_portrait, tmp_path):
    base, _ = postgres_service
    portrait, mask = tmp_path / "portrait.png", tmp_path / "mask.png"
    portrait.write_bytes(service_portrait["portrait_256"])
    mask.write_bytes(service_portrait["mask_256"])
    port = _free_port()
    browser = subprocess.Popen(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
         "--no-first-run", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
         f"--remote-debugging-port={port}", "--window-size=1000,900", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    devtools = None
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                pages = httpx.get(f"http://127.0.0.1:{port}/json/list", timeout=2).json()
                page = next(p for p in pages if p["type"] == "page")
                break
            except (httpx.HTTPError, StopIteration):
                assert time.monotonic() < deadline, "chromium's DevTools never answered"
                time.sleep(0.2)
        devtools = DevTools(page["webSocketDebuggerUrl"])
        devtools.call("Page.enable")
        devtools.call("Page.navigate", url=f"{base}/#key={KEY}")
        while devtools.evaluate("document.readyState") != "complete" or \
                devtools.evaluate("document.getElementById('state').dataset.status") != "idle":
            assert time.monotonic() < deadline, "the demo page did not load"
            time.sleep(0.1)
        root = devtools.call("DOM.getDocument")["root"]["nodeId"]
        for selector, path in (("#portrait", portrait), ("#mask", mask)):
            node = devtools.call("DOM.querySelector", nodeId=root, selector=selector)["nodeId"]
            devtools.call("DOM.setFileInputFiles", nodeId=node, files=[str(path)])
        # The thesis method runs on the small CHS index the service was seeded with (the
        # page's default, fitted, would first build its retrieval library).
        assert devtools.evaluate("document.getElementById('method').value") == "fitted"
        devtools.evaluate("document.getElementById('n-strands').value = '1000';"
                          "document.getElementById('method').value = 'thesis';"
                          "document.getElementById('submit').click()")
        seen, state = set(), {}
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            state = devtools.evaluate("Object.assign({}, document.getElementById('state')"
                                      ".dataset)")
            seen.add(state.get("status"))
            if state.get("loaded") or state.get("status") in ("failed", "cancelled",
                                                               "rejected", "unknown"):
                break
            time.sleep(0.2)
        assert state.get("status") == "succeeded", state
        assert state.get("loaded") == "glb" and int(state["lines"]) >= 1, state
        assert state.get("error") == "", state
        assert seen & {"queued", "running"}, seen  # the page followed the job
        job_id = devtools.evaluate("document.getElementById('job-id').textContent")
        assert httpx.get(f"{base}/v1/jobs/{job_id}", headers=HEADERS).json()["status"] \
            == "succeeded"
        assert devtools.evaluate("!document.getElementById('downloads').hidden")
        # The state JSON is for this test, not for a person: out of sight.
        assert devtools.evaluate("document.getElementById('state').offsetParent === null")
        assert devtools.evaluate("!document.getElementById('portrait-figure').hidden")
        assert state.get("mode") == "strands" and state.get("color", "").startswith("#")
        devtools.evaluate("document.getElementById('show-cards').click()")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (state.get("cards") not in (None, "0")
                                                   and state.get("mode") == "cards"):
            state = devtools.evaluate("Object.assign({}, document.getElementById('state')"
                                      ".dataset)")
            assert state.get("error") == "", state
            time.sleep(0.2)
        assert state.get("mode") == "cards" and int(state["cards"]) == 3, state
        top = int(state["triangles"])
        devtools.evaluate("const s = document.getElementById('lod'); s.value = '2';"
                          "s.dispatchEvent(new Event('change'))")
        devtools.evaluate("document.querySelector('[data-view=side]').click()")
        state = devtools.evaluate("Object.assign({}, document.getElementById('state').dataset)")
        assert state["lod"] == "2" and 0 < int(state["triangles"]) < top, state
        assert state["view"] == "side", state
        shot = devtools.call("Page.captureScreenshot", format="png")["data"]
        import base64

        assert base64.b64decode(shot).startswith(b"\x89PNG")
    finally:
        if devtools is not None:
            devtools.close()
        browser.terminate()
        try:
            browser.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(browser.pid, signal.SIGKILL)
            browser.wait()


def test_a_worker_killed_mid_job_and_the_job_still_succeeds(tmp_path, service_chs_path,
                                                            service_portrait):
    """``struct2hair serve --workers 2`` on SQLite; SIGKILL the worker holding the job."""
    port = _free_port()
    url = f"sqlite:///{tmp_path / 'kill.db'}"
    processes = Processes(_env(url, service_chs_path, lease_seconds=5, heartbeat_seconds=0.5))
    base = f"http://127.0.0.1:{port}"
    try:
        serve = processes.start("-m", "struct2hair", "serve", "--port", str(port),
                                "--workers", "2")
        _wait_ready(base, workers=2, server=serve)
        job_id = _submit(base, service_portrait, seed=11)
        db = Database(url, run_migrations=False)
        deadline = time.monotonic() + 60
        victim = None
        while time.monotonic() < deadline and victim is None:
            with db.sessions() as session:
                job = session.get(Job, job_id)
                if job.status == "running" and job.stage in ("hair_region", "orientation",
                                                             "tracing", "sketch"):
                    victim = session.scalars(select(WorkerHeartbeat).where(
                        WorkerHeartbeat.id == job.lease_owner)).first()
            time.sleep(0.02)
        assert victim is not None, "the job was never seen running"
        os.kill(victim.pid, signal.SIGKILL)
        view = _wait_done(base, [job_id], timeout=120)[job_id]
        assert view["status"] == "succeeded" and view["attempts"] >= 2, view
        with db.sessions() as session:
            runs = session.execute(select(JobAttempt.worker_id, JobAttempt.outcome)
                                   .where(JobAttempt.job_id == job_id)
                                   .order_by(JobAttempt.attempt)).all()
        # The killed run is lost; exactly one later run, by another worker, completes.
        # (On a loaded machine a slow heartbeat can lose a lease once more: still fenced.)
        assert runs[0].outcome == "lost" and runs[0].worker_id == victim.id
        assert [r.outcome for r in runs].count("succeeded") == 1
        assert runs[-1].outcome == "succeeded" and runs[-1].worker_id != victim.id
        assert httpx.get(f"{base}/v1/jobs/{job_id}/result.obj", headers=HEADERS,
                         timeout=30).status_code == 200
        # The API adds up the metrics its worker processes wrote (multi-process mode):
        # the takeover of the killed run counts as a lease loss.
        scrape = httpx.get(f"{base}/metrics", headers={"X-API-Key": "e2e-admin-key"},
                           timeout=30)
        assert scrape.status_code == 200
        samples = {(s.name, tuple(sorted(s.labels.items()))): s.value
                   for family in text_string_to_metric_families(scrape.text)
                   for s in family.samples}
        assert samples[("struct2hair_lease_losses_total", ())] >= 1
        assert samples[("struct2hair_stage_seconds_count", (("stage", "diffusion"),))] >= 1
        # Stopping the server stops its workers.
        worker_pids = [w.pid for w in db.sessions().scalars(select(WorkerHeartbeat))]
        db.dispose()
        serve.send_signal(signal.SIGTERM)
        serve.wait(timeout=15)
        time.sleep(0.5)
        alive = [pid for pid in worker_pids if _alive(pid)]
        assert not alive, f"workers still running after the server stopped: {alive}"
    finally:
        processes.stop()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (exited, not yet reaped by its parent) is not running.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False
