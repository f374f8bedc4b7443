"""Load and faults: 3 tenants, many small jobs, 30 concurrent clients, 2 workers on
PostgreSQL, a worker SIGKILLed every 15 s and another's database connections cut once.

Measured, with real processes on loopback only (uvicorn API + ``python -m worker``):

* **exactly once**: every job ends ``succeeded`` with one stored result and exactly one
  attempt whose outcome is ``succeeded`` (killed runs are ``lost``, cut ones retried);
* **fair share**: the quiet tenant submits 4 bursts of 5 jobs while two busy tenants
  flood the queue; its median wait (claim time - submission time) is compared with its
  median wait *alone* (same bursts, same workers, no other tenant, no faults), measured
  first in the same run, and with the same flood *without faults* (which separates the
  claim order from the capacity the kills take away);
* p50/p95 latency of ``POST /v1/jobs`` under 30 concurrent clients, and jobs/minute;
* ``/metrics`` is scraped before and after: the counters must have moved.

Writes ``docs/service_load.md`` (unless ``--no-write``). Skips (exit 0) when PostgreSQL
on 127.0.0.1:5432 is not reachable.

Usage::

    .venv/bin/python benchmarks/service_load.py [--jobs 200] [--kill-every 15]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from service_throughput import _portrait, _small_chs  # noqa: E402 - the same small jobs

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "service_load.md"
PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/postgres"
KEYS = {"busy_a": "key-busy-a", "busy_b": "key-busy-b", "quiet": "key-quiet"}
ADMIN = "key-load-admin"
QUIET_BURSTS, QUIET_BURST_SIZE = 4, 5


class Cluster:
    """An API process and two worker processes; a killed worker is restarted at once."""

    def __init__(self, url: str, chs: Path, port: int):
        self.base = f"http://127.0.0.1:{port}"
        self.env = {**os.environ, "PYTHONPATH": str(ROOT), "STRUCT2HAIR_CHS_SEED_PATH": str(chs),
                    "STRUCT2HAIR_API_KEYS": ",".join(f"{t}:{k}" for t, k in KEYS.items()),
                    "STRUCT2HAIR_ADMIN_KEYS": ADMIN, "STRUCT2HAIR_POLL_SECONDS": "0.05",
                    "STRUCT2HAIR_LEASE_SECONDS": "6", "STRUCT2HAIR_HEARTBEAT_SECONDS": "1",
                    "STRUCT2HAIR_LOG_LEVEL": "WARNING", "STRUCT2HAIR_MAX_ACTIVE_JOBS": "1000",
                    "STRUCT2HAIR_MAX_SUBMISSIONS_PER_MINUTE": "10000",
                    "STRUCT2HAIR_RETRY_BACKOFF_SECONDS": "0.2", "STRUCT2HAIR_MAX_ATTEMPTS": "10",
                    "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
                    "PROMETHEUS_MULTIPROC_DIR": tempfile.mkdtemp(prefix="s2h-load-metrics-")}
        self.url = url
        self.port = port
        self.api = None
        self.workers: dict[str, subprocess.Popen] = {}
        self.kills = 0

    def _worker(self, name: str) -> subprocess.Popen:
        # application_name lets the benchmark find (and cut) this worker's connections.
        url = f"{self.url}?application_name={name}"
        return subprocess.Popen([sys.executable, "-m", "worker"], cwd=ROOT,
                                env={**self.env, "STRUCT2HAIR_DATABASE_URL": url},
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def start(self) -> None:
        self.api = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "service.main:create_app", "--factory",
             "--host", "127.0.0.1", "--port", str(self.port), "--log-level", "warning"],
            cwd=ROOT, env={**self.env, "STRUCT2HAIR_DATABASE_URL": self.url},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for name in ("w1", "w2"):
            self.workers[name] = self._worker(name)
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.base}/readyz", timeout=2).json().get("workers", 0) >= 2:
                    return
            except (httpx.HTTPError, ValueError):
                pass
            time.sleep(0.2)
        raise SystemExit("the cluster never became ready")

    def kill(self, name: str) -> None:
        self.workers[name].kill()
        self.workers[name].wait()
        self.kills += 1
        self.workers[name] = self._worker(name)

    def stop(self) -> None:
        for proc in [self.api, *self.workers.values()]:
            if proc is not None and proc.poll() is None:
                proc.terminate()
        for proc in [self.api, *self.workers.values()]:
            if proc is not None:
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _submit(base: str, tenant: str, portrait: dict, seed: int) -> tuple[str, float]:
    body = {"files": {"portrait": ("p.png", portrait["portrait"], "image/png"),
                      "mask": ("m.png", portrait["mask"], "image/png")},
            "data": {"camera": json.dumps(portrait["camera"]),
                     "options": json.dumps({"n_strands": 1000, "seed": seed,
                                            "method": "thesis"})}}
    for _ in range(50):  # bounded: honour Retry-After a few times at most
        t0 = time.perf_counter()
        response = httpx.post(f"{base}/v1/jobs", headers={"X-API-Key": KEYS[tenant]},
                              timeout=120, **body)
        elapsed = time.perf_counter() - t0
        if response.status_code != 429:
            response.raise_for_status()
            return response.json()["id"], elapsed
        time.sleep(float(response.headers.get("Retry-After", "1")))
    raise SystemExit(f"{tenant}: still rate limited after 50 tries")


def _rows(url: str, job_ids: list[str]) -> dict:
    from sqlalchemy import select

    from db.engine import Database
    from db.models import Job, JobAttempt, JobResult

    db = Database(url, run_migrations=False)
    with db.sessions() as session:
        jobs = {j.id: j for j in session.scalars(select(Job).where(Job.id.in_(job_ids)))}
        attempts = session.execute(select(JobAttempt.job_id, JobAttempt.outcome)
                                   .where(JobAttempt.job_id.in_(job_ids))).all()
        results = session.execute(select(JobResult.job_id)
                                  .where(JobResult.job_id.in_(job_ids))).scalars().all()
    db.dispose()
    return {"jobs": jobs, "attempts": attempts, "results": results}


def _wait_all(url: str, job_ids: list[str], timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rows = _rows(url, job_ids)
        if all(j.status in ("succeeded", "failed", "cancelled") for j in rows["jobs"].values()):
            return rows
        time.sleep(1.0)
    raise SystemExit("jobs did not finish in time")


def _quiet_bursts(base: str, portrait: dict, gap: float) -> list[str]:
    ids = []
    for burst in range(QUIET_BURSTS):
        with ThreadPoolExecutor(QUIET_BURST_SIZE) as pool:
            ids += [i for i, _ in pool.map(
                lambda s: _submit(base, "quiet", portrait, s),
                range(burst * QUIET_BURST_SIZE, (burst + 1) * QUIET_BURST_SIZE))]
        time.sleep(gap)
    return ids


def _waits(rows: dict, ids: list[str]) -> list[float]:
    return [(rows["jobs"][i].started_at - rows["jobs"][i].created_at).total_seconds()
            for i in ids]


def _metric(base: str) -> dict[str, float]:
    from prometheus_client.parser import text_string_to_metric_families

    text = httpx.get(f"{base}/metrics", headers={"X-API-Key": ADMIN}, timeout=30).text
    out: dict[str, float] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name in ("struct2hair_lease_losses_total", "struct2hair_job_retries_total",
                               "struct2hair_worker_heartbeats_total",
                               "struct2hair_jobs_finished_total"):
                out[sample.name] = out.get(sample.name, 0.0) + sample.value
    return out


def _cut_connections(name: str) -> int:
    import psycopg

    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        return len(conn.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                "WHERE application_name = %s", (name,)).fetchall())


def run(args) -> dict:
    import psycopg

    try:
        admin = psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=3)
    except psycopg.OperationalError as exc:
        print(f"skipped: PostgreSQL on 127.0.0.1:5432 is not reachable ({exc})")
        raise SystemExit(0) from None
    folder = Path(tempfile.mkdtemp(prefix="s2h-load-"))
    chs = _small_chs(folder)
    portrait = _portrait()
    out: dict = {}
    for phase in ("alone", "clean", "loaded"):
        name = f"s2h_load_{uuid.uuid4().hex[:10]}"
        admin.execute(f'CREATE DATABASE "{name}"')
        url = f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
        cluster = Cluster(url, chs, args.port)
        try:
            cluster.start()
            if phase == "alone":
                quiet = _quiet_bursts(cluster.base, portrait, args.quiet_gap)
                rows = _wait_all(url, quiet, args.timeout)
                out["alone_waits"] = _waits(rows, quiet)
                continue
            if phase == "clean":
                clean = _loaded(cluster, url, portrait, args, faults=False)
                out["clean_waits"], out["clean_elapsed"] = clean["loaded_waits"], \
                    clean["elapsed"]
                continue
            out["metrics_before"] = _metric(cluster.base)
            out.update(_loaded(cluster, url, portrait, args, faults=True))
            out["metrics_after"] = _metric(cluster.base)
        finally:
            cluster.stop()
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    admin.close()
    return out


def _loaded(cluster: Cluster, url: str, portrait: dict, args, *, faults: bool) -> dict:
    n_quiet = QUIET_BURSTS * QUIET_BURST_SIZE
    n_busy = args.jobs - n_quiet
    plan = [("busy_a" if i % 2 == 0 else "busy_b", 1000 + i) for i in range(n_busy)]
    stop_faults = threading.Event()
    cuts = []

    def inject() -> None:
        if not faults:
            return
        started = time.monotonic()
        while not stop_faults.wait(args.kill_every):
            cluster.kill("w1")
            if not cuts and time.monotonic() - started > args.kill_every / 2:
                cuts.append(_cut_connections("w2"))

    t0 = time.monotonic()
    fault_thread = threading.Thread(target=inject, daemon=True)
    fault_thread.start()
    with ThreadPoolExecutor(1) as quiet_client, ThreadPoolExecutor(args.clients) as pool:
        # The quiet tenant starts once the busy tenants' flood is under way.
        quiet_future = quiet_client.submit(
            lambda: (time.sleep(1.0), _quiet_bursts(cluster.base, portrait, args.quiet_gap))[1])
        busy = list(pool.map(lambda p: _submit(cluster.base, p[0], portrait, p[1]), plan))
        quiet = quiet_future.result()
    ids = [i for i, _ in busy] + quiet
    rows = _wait_all(url, ids, args.timeout)
    elapsed = time.monotonic() - t0
    stop_faults.set()
    fault_thread.join()
    if faults and not cuts:  # the run was shorter than the first kill: cut once now
        cuts.append(_cut_connections("w2"))
    succeeded_attempts = {}
    for job_id, outcome in rows["attempts"]:
        if outcome == "succeeded":
            succeeded_attempts[job_id] = succeeded_attempts.get(job_id, 0) + 1
    latencies = sorted(lat for _, lat in busy)
    return {
        "jobs": len(ids), "elapsed": elapsed, "kills": cluster.kills,
        "cut": cuts[0] if cuts else 0,
        "statuses": sorted({j.status for j in rows["jobs"].values()}),
        "all_succeeded": all(j.status == "succeeded" for j in rows["jobs"].values()),
        "one_result_each": sorted(rows["results"]) == sorted(ids),
        "one_success_each": all(succeeded_attempts.get(i) == 1 for i in ids),
        "lost_runs": sum(1 for _, o in rows["attempts"] if o == "lost"),
        "retried_runs": sum(1 for _, o in rows["attempts"] if o == "retry"),
        "loaded_waits": _waits(rows, quiet),
        "busy_waits": _waits(rows, [i for i, _ in busy]),
        "submit_p50": statistics.median(latencies),
        "submit_p95": latencies[min(len(latencies) - 1, int(0.95 * len(latencies)))],
    }


def _report(r: dict, args) -> str:
    alone = statistics.median(r["alone_waits"])
    loaded = statistics.median(r["loaded_waits"])
    ratio = loaded / alone if alone > 0 else float("inf")
    clean = statistics.median(r["clean_waits"])
    clean_ratio = clean / alone if alone > 0 else float("inf")
    clean_rate = 60 * r["jobs"] / r["clean_elapsed"]
    before, after = r["metrics_before"], r["metrics_after"]
    moved = ", ".join(f"`{k}` {before.get(k, 0):g} → {after.get(k, 0):g}" for k in sorted(after))
    ok = r["all_succeeded"] and r["one_result_each"] and r["one_success_each"]
    once = "yes" if ok else "NO"
    busy_wait = statistics.median(r["busy_waits"])
    p50, p95 = 1000 * r["submit_p50"], 1000 * r["submit_p95"]
    rate = 60 * r["jobs"] / r["elapsed"]
    return f"""## Load and faults (`benchmarks/service_load.py`)

{r['jobs']} small jobs (a 160x188 portrait with its mask and camera, 1,000 strands) from
3 tenants — two busy tenants submitting {r['jobs'] - 20} jobs through {args.clients}
concurrent clients, a quiet tenant submitting {QUIET_BURSTS} bursts of {QUIET_BURST_SIZE}
— to 2 worker processes on PostgreSQL, one worker SIGKILLed every {args.kill_every:g} s
({r['kills']} kills, each restarted at once) and the other's database connections
terminated once ({r['cut']} connections). Loopback only; this machine (2 shared cores).

| measure | value |
|---|---|
| every job succeeded exactly once (one result, one succeeded attempt) | {once} |
| runs lost to kills / retried after the cut | {r['lost_runs']} / {r['retried_runs']} |
| quiet tenant's median wait alone (baseline, same run) | {alone:.2f} s |
| quiet tenant's median wait under the same load, no faults | {clean:.2f} s ({clean_ratio:.2f}x) |
| quiet tenant's median wait under load and faults | {loaded:.2f} s ({ratio:.2f}x) |
| busy tenants' median wait | {busy_wait:.2f} s |
| `POST /v1/jobs` latency p50 / p95, {args.clients} clients | {p50:.0f} / {p95:.0f} ms |
| throughput with faults (without) | {rate:.1f} ({clean_rate:.1f}) jobs/min |

Wait = claim time - submission time. `/metrics` during the run: {moved}.
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=200, help="jobs in the loaded run (>= 40)")
    parser.add_argument("--clients", type=int, default=30, help="concurrent clients")
    parser.add_argument("--kill-every", type=float, default=15.0, help="seconds between kills")
    parser.add_argument("--quiet-gap", type=float, default=2.0,
                        help="seconds between the quiet tenant's bursts")
    parser.add_argument("--timeout", type=float, default=1200.0, help="per phase, seconds")
    parser.add_argument("--port", type=int, default=18570)
    parser.add_argument("--no-write", action="store_true", help="do not write docs/")
    args = parser.parse_args()
    if args.jobs < 40:
        parser.error("--jobs must be at least 40 (the quiet tenant alone submits 20)")
    report = _report(run(args), args)
    print(report)
    if not args.no_write:
        DOC.write_text("<!-- written by benchmarks/service_load.py; do not edit -->\n"
                       + report)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    main()
