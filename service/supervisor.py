"""The embedded deployment: the API in this process, worker processes beside it.

``run_service`` migrates the database, seeds the CHS index (with progress bars on the
first start), starts ``n_workers`` worker processes (``python -m worker``; a worker that
dies is restarted), serves the API with uvicorn, and on exit stops the workers with
SIGTERM (each finishes or hands back its job), then SIGKILL after a grace period.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import threading
import time

__all__ = ["run_service", "WorkerPool", "worker_thread_env"]

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                     "NUMBA_NUM_THREADS")


def worker_thread_env(env: dict[str, str], n_workers: int) -> dict[str, str]:
    """``env`` with each worker's native thread pools sized to its share of the cores.

    N workers that each start one thread per core oversubscribe the machine N times;
    variables the operator already set are kept.
    """
    threads = str(max(1, (os.cpu_count() or 1) // max(n_workers, 1)))
    return {**{name: threads for name in _THREAD_VARIABLES}, **env}


class WorkerPool:
    """``n`` worker subprocesses, restarted when they die, stopped together."""

    def __init__(self, n: int, env: dict[str, str]):
        self.n = n
        self.env = env
        self.processes: list[subprocess.Popen] = []
        self._stopping = threading.Event()
        self._monitor = threading.Thread(target=self._watch, name="worker-pool", daemon=True)

    def _spawn(self) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "worker"], env=self.env,
                                preexec_fn=_stop_with_parent)

    def start(self) -> None:
        self.processes = [self._spawn() for _ in range(self.n)]
        self._monitor.start()

    def _watch(self) -> None:
        while not self._stopping.wait(1.0):
            for i, proc in enumerate(self.processes):
                if proc.poll() is not None and not self._stopping.is_set():
                    print(f"struct2hair: worker {proc.pid} exited ({proc.returncode}); "
                          "restarting", file=sys.stderr, flush=True)
                    self.processes[i] = self._spawn()

    def stop(self, grace_seconds: float = 60.0) -> None:
        self._stopping.set()
        for proc in self.processes:
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + grace_seconds
        for proc in self.processes:
            try:
                proc.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _stop_with_parent() -> None:
    """In the child: get SIGTERM when the server dies, even by SIGKILL (Linux only)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_service(*, host: str = "127.0.0.1", port: int = 8000, n_workers: int = 1) -> None:
    """Serve the API and ``n_workers`` workers until interrupted."""
    import uvicorn

    from db.chs_store import seed_chs
    from db.engine import Database
    from db.settings import get_settings

    settings = get_settings()
    env = dict(os.environ)
    if not settings.api_keys and not settings.admin_keys:
        key = secrets.token_urlsafe(24)
        os.environ["STRUCT2HAIR_ADMIN_KEYS"] = env["STRUCT2HAIR_ADMIN_KEYS"] = key
        print(f"struct2hair: no API key configured; generated admin key: {key}\n"
              f"  (set STRUCT2HAIR_API_KEYS / STRUCT2HAIR_ADMIN_KEYS to choose your own)",
              file=sys.stderr, flush=True)
        get_settings.cache_clear()
        settings = get_settings()
    database = Database(settings.database_url)
    seed_chs(database, seed_path=settings.chs_seed_path,
             progress=lambda msg: print(f"struct2hair: {msg}", file=sys.stderr, flush=True))
    database.dispose()
    pool = WorkerPool(n_workers, worker_thread_env(env, n_workers))
    pool.start()
    # uvicorn re-raises the SIGTERM it caught once it has shut down; with the default
    # handler that would end this process before the workers are stopped below.
    signal.signal(signal.SIGTERM, lambda *_: None)
    try:
        uvicorn.run("service.main:create_app", factory=True, host=host, port=port,
                    log_config=None, access_log=False)
    finally:
        pool.stop()
