"""Service throughput and submission latency, written into docs/service.md.

Measures, on this machine, with real processes (uvicorn API + ``python -m worker``):

* jobs per minute with 1 and with 2 worker processes (the ratio to 1 worker is the
  scaling), for small real jobs (a 160x188 portrait with its hair mask and camera, 1,000
  strands: every pipeline stage from the hair region on runs);
* the latency of ``POST /v1/jobs`` under 20 concurrent clients, against 1 client in the
  same run (validation decodes the image, so this is mostly CPU in the API process).

Usage::

    .venv/bin/python benchmarks/service_throughput.py [--jobs 8] [--database-url URL]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PORT = 18560
KEY = "bench-key"
DOC = ROOT / "docs" / "service.md"
START, END = "<!-- benchmark:start -->", "<!-- benchmark:end -->"


def _portrait() -> dict:
    """Grace Hopper at 160x188 with the library's own hair mask and camera."""
    import matplotlib
    from PIL import Image

    from struct2hair.camera import camera_from_landmarks
    from struct2hair.hair_region import hair_region
    from struct2hair.head import standard_head
    from struct2hair.landmarks import detect_landmarks

    path = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    image = np.asarray(Image.open(path).convert("RGB").resize((256, 300)))
    # The colour classification alone, as the service tests do: the refined region leaves
    # grace_hopper's cap out and what remains is too thin a band to trace at 160 px.
    region = hair_region(image, refine=False)
    camera, _ = camera_from_landmarks(detect_landmarks(image), standard_head(),
                                      image_size=(256, 300))
    size, scale = (160, 188), 160 / 256

    def png(array) -> bytes:
        buffer = io.BytesIO()
        Image.fromarray(array).save(buffer, format="PNG")
        return buffer.getvalue()

    small = np.asarray(Image.fromarray(image).resize(size, Image.LANCZOS))
    mask = Image.fromarray((np.asarray(region.mask, bool) * 255).astype(np.uint8))
    return {"portrait": png(small), "mask": png(np.asarray(mask.resize(size, Image.NEAREST))),
            "camera": {"P": (np.asarray(camera.P) * scale).tolist(), "image_size": list(size)}}


def _small_chs(folder: Path) -> Path:
    from struct2hair.chs import build_chs_database
    from struct2hair.head import standard_head
    from struct2hair.library import FAMILIES, generate_hairstyle

    head = standard_head()
    items = [(f"{family}_000", generate_hairstyle(family, head, seed=i, n_strands=300)[0])
             for i, family in enumerate(FAMILIES[:3])]
    path = folder / "chs.npz"
    build_chs_database(items, k=12, m=24, seed=0, progress=False).save(path)
    return path


def _submit(base: str, portrait: dict, seed: int) -> tuple[str, float]:
    t0 = time.perf_counter()
    response = httpx.post(f"{base}/v1/jobs", headers={"X-API-Key": KEY}, timeout=120, files={
        "portrait": ("p.png", portrait["portrait"], "image/png"),
        "mask": ("m.png", portrait["mask"], "image/png")}, data={
        "camera": json.dumps(portrait["camera"]),
        "options": json.dumps({"n_strands": 1000, "seed": seed, "method": "thesis"})})
    elapsed = time.perf_counter() - t0
    response.raise_for_status()
    return response.json()["id"], elapsed


def _wait(base: str, ids: list[str], timeout: float = 1800) -> None:
    """Wait for every job to succeed, polling one job at a time in submission order.

    The queue runs jobs oldest first, so the oldest pending job is the one to watch: a
    round of GETs over every pending job would cost the API (and the workers beside it on
    a small machine) more CPU than the jobs it measures.
    """
    deadline = time.monotonic() + timeout
    with httpx.Client(base_url=base, headers={"X-API-Key": KEY}) as client:
        for job_id in ids:
            while True:
                if time.monotonic() > deadline:
                    raise SystemExit(f"job {job_id} did not finish")
                view = client.get(f"/v1/jobs/{job_id}").json()
                if view["status"] in ("succeeded", "failed", "cancelled"):
                    break
                time.sleep(0.05)
            if view["status"] != "succeeded":
                raise SystemExit(f"job {job_id} ended {view['status']}: {view['error']}")


def _wait_workers(base: str, n: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            ready = httpx.get(f"{base}/readyz").json()
            if ready.get("workers", 0) >= n:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise SystemExit("workers did not start")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=8, help="jobs per throughput run")
    parser.add_argument("--requests", type=int, default=3, help="POSTs per latency client")
    parser.add_argument("--database-url", default=None, help="default: a temporary SQLite")
    parser.add_argument("--no-write", action="store_true", help="do not edit docs/service.md")
    args = parser.parse_args()

    from tqdm import tqdm

    from service.supervisor import worker_thread_env

    tmp = Path(tempfile.mkdtemp(prefix="s2h-bench-"))
    url = args.database_url or f"sqlite:///{tmp / 'bench.db'}"
    print("preparing the portrait, its mask and camera, and a small CHS index ...")
    portrait = _portrait()
    env = dict(os.environ, STRUCT2HAIR_DATABASE_URL=url, STRUCT2HAIR_API_KEYS=KEY,
               STRUCT2HAIR_CHS_SEED_PATH=str(_small_chs(tmp)), STRUCT2HAIR_POLL_SECONDS="0.1",
               STRUCT2HAIR_LOG_LEVEL="WARNING", STRUCT2HAIR_WORKER_STALE_SECONDS="5",
               # One client measures raw throughput: the per-tenant limits stay out of it.
               STRUCT2HAIR_MAX_ACTIVE_JOBS="10000",
               STRUCT2HAIR_MAX_SUBMISSIONS_PER_MINUTE="100000",
               PYTHONPATH=str(ROOT))
    base = f"http://127.0.0.1:{PORT}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env,
             "cwd": ROOT}
    api = subprocess.Popen([sys.executable, "-m", "uvicorn", "service.main:create_app",
                            "--factory", "--port", str(PORT), "--log-level", "warning"], **quiet)
    results: dict[str, float] = {"load_before": os.getloadavg()[0]}
    try:
        for _ in range(600):
            try:
                if httpx.get(f"{base}/healthz").status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        # --- POST latency, no worker running (the API has the CPU to itself) ----------
        single = [_submit(base, portrait, i)[1] for i in range(5)]
        with ThreadPoolExecutor(max_workers=20) as pool:
            timed = list(tqdm(pool.map(lambda i: _submit(base, portrait, 100 + i)[1],
                                       range(20 * args.requests)),
                              total=20 * args.requests, desc="POST x20 clients"))
        results["post_1_median_ms"] = 1000 * statistics.median(single)
        results["post_20_median_ms"] = 1000 * statistics.median(timed)
        results["post_20_p95_ms"] = 1000 * float(np.percentile(timed, 95))
        # The latency jobs are cancelled: the throughput runs start from an empty queue.
        drained = subprocess.run([sys.executable, "-c", (
            "from db.engine import Database; from db.models import Job; "
            "from sqlalchemy import update; import os; d=Database(os.environ["
            "'STRUCT2HAIR_DATABASE_URL']); s=d.sessions(); s.execute(update(Job).where("
            "Job.status=='queued').values(status='cancelled')); s.commit()")], env=env,
            cwd=ROOT)
        drained.check_returncode()
        # --- throughput with 1 and 2 workers -------------------------------------------
        for n_workers in (1, 2):
            # Threads per worker as `struct2hair serve --workers N` sizes them.
            worker_env = worker_thread_env(env, n_workers)
            workers = [subprocess.Popen([sys.executable, "-m", "worker"],
                                        **{**quiet, "env": worker_env})
                       for _ in range(n_workers)]
            try:
                _wait_workers(base, n_workers)
                warm = [_submit(base, portrait, 900 + i)[0] for i in range(n_workers)]
                _wait(base, warm)  # model loading and numba compilation out of the timing
                t0 = time.perf_counter()
                ids = [_submit(base, portrait, 1000 * n_workers + i)[0]
                       for i in range(args.jobs)]
                _wait(base, ids)
                elapsed = time.perf_counter() - t0
                results[f"jobs_per_minute_{n_workers}"] = 60 * args.jobs / elapsed
                print(f"{n_workers} worker(s): {args.jobs} jobs in {elapsed:.1f} s")
            finally:
                for proc in workers:
                    proc.send_signal(signal.SIGTERM)
                for proc in workers:
                    proc.wait(timeout=120)
            time.sleep(6)  # let the stopped workers' heartbeats go stale
    finally:
        api.send_signal(signal.SIGTERM)
        api.wait(timeout=60)
        shutil.rmtree(tmp, ignore_errors=True)
    results["load_after"] = os.getloadavg()[0]
    report = _report(results, args, url)
    print(report)
    if not args.no_write:
        text = DOC.read_text()
        DOC.write_text(re.sub(re.escape(START) + ".*?" + re.escape(END),
                              START + "\n" + report + "\n" + END, text, flags=re.S))
        print(f"written to {DOC}")


def _report(r: dict[str, float], args, url: str) -> str:
    backend = url.split(":", 1)[0]
    return "\n".join([
        f"Measured by `benchmarks/service_throughput.py` on {time.strftime('%Y-%m-%d')}, "
        f"{os.cpu_count()} CPU cores, {backend}; jobs: 160x188 portrait + mask + camera, "
        f"1,000 strands ({args.jobs} jobs per run, after one warm-up job per worker). "
        f"The machine was shared: load average {r['load_before']:.1f} before, "
        f"{r['load_after']:.1f} after (2 cores), so absolute numbers are pessimistic.",
        "",
        "| measure | value | ratio to baseline |",
        "| --- | --- | --- |",
        f"| jobs per minute, 1 worker (baseline) | {r['jobs_per_minute_1']:.1f} | 1.00 |",
        f"| jobs per minute, 2 workers | {r['jobs_per_minute_2']:.1f} | "
        f"{r['jobs_per_minute_2'] / r['jobs_per_minute_1']:.2f} |",
        f"| `POST /v1/jobs` median latency, 1 client (baseline) | "
        f"{r['post_1_median_ms']:.0f} ms | 1.00 |",
        f"| `POST /v1/jobs` median latency, 20 concurrent clients | "
        f"{r['post_20_median_ms']:.0f} ms | "
        f"{r['post_20_median_ms'] / r['post_1_median_ms']:.2f} |",
        f"| `POST /v1/jobs` p95 latency, 20 concurrent clients | "
        f"{r['post_20_p95_ms']:.0f} ms | {r['post_20_p95_ms'] / r['post_1_median_ms']:.2f} |",
    ])


if __name__ == "__main__":
    main()
