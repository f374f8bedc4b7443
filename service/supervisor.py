"""The embedded deployment: the API in this process, worker processes beside it.

``run_service`` migrates the database, seeds the CHS index (with progress bars on the
first start), starts ``n_workers`` worker processes (``python -m worker``; a worker that
dies is restarted), and serves the API with uvicorn.

Shutdown (SIGTERM or SIGINT): the workers get SIGTERM at once, in parallel with the
API's graceful shutdown (at most ``_HTTP_GRACE_SECONDS`` for open requests); each hands
its job back and exits (see :mod:`worker.shutdown`), and one still alive
``shutdown_grace_seconds`` + 3 s after the signal is killed. A second signal kills the
workers and exits at once.

Why ``serve`` once hung for over 60 s after SIGTERM: workers were spawned with a
``preexec_fn`` (Python code run in the child between ``fork`` and ``exec``), from the
pool's monitor thread while the API's threads were running. Such a child can deadlock
before ``exec`` (Python's documentation warns against ``preexec_fn`` with threads) and it
ignores SIGTERM, having inherited the parent's Python-level handler, so the pool waited
its whole 60 s grace before SIGKILL. A respawn racing ``stop()`` could also start a
worker that never got SIGTERM. Workers are now plain ``fork``+``exec`` children that set
their parent-death signal themselves, and spawning and stopping share a lock.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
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


_HTTP_GRACE_SECONDS = 4.0


class WorkerPool:
    """``n`` worker subprocesses, restarted when they die, stopped together.

    Spawning and stopping hold one lock, so that no worker is started after (or
    while) the pool is told to stop.
    """

    def __init__(self, n: int, env: dict[str, str]):
        from db.settings import PARENT_PID_VARIABLE

        self.n = n
        self.env = {**env, PARENT_PID_VARIABLE: str(os.getpid())}
        self.processes: list[subprocess.Popen] = []
        # Re-entrant: a stop signal's handler may run in the main thread while it holds
        # the lock in start().
        self._lock = threading.RLock()
        self._stopping = threading.Event()
        self._stop_deadline: float | None = None
        self._signalled: set[int] = set()  # one SIGTERM each: a second one means "now"
        self._monitor = threading.Thread(target=self._watch, name="worker-pool", daemon=True)

    def _spawn(self) -> subprocess.Popen:
        # No preexec_fn: nothing may run between fork and exec (see the module notes).
        return subprocess.Popen([sys.executable, "-m", "worker"], env=self.env)

    def start(self) -> None:
        with self._lock:
            for _ in range(self.n):
                if self._stopping.is_set():
                    return
                self.processes.append(self._spawn())
        self._monitor.start()

    def _watch(self) -> None:
        while not self._stopping.wait(1.0):
            with self._lock:
                if self._stopping.is_set():
                    return
                for i, proc in enumerate(self.processes):
                    if proc.poll() is not None:
                        print(f"struct2hair: worker {proc.pid} exited ({proc.returncode}); "
                              "restarting", file=sys.stderr, flush=True)
                        self.processes[i] = self._spawn()

    def _terminate_unsignalled(self) -> None:
        for proc in self.processes:
            if proc.poll() is None and proc.pid not in self._signalled:
                proc.terminate()
                self._signalled.add(proc.pid)

    def begin_stop(self, grace_seconds: float) -> None:
        """Send every worker SIGTERM (once); they have ``grace_seconds`` to exit."""
        with self._lock:
            if self._stopping.is_set():
                return
            self._stopping.set()
            self._stop_deadline = time.monotonic() + grace_seconds
            self._terminate_unsignalled()

    def stop(self, grace_seconds: float = 11.0) -> None:
        """Stop the workers: SIGTERM, then SIGKILL for any alive past the grace period."""
        self.begin_stop(grace_seconds)
        with self._lock:
            self._terminate_unsignalled()  # one started while the signal was handled
            processes = list(self.processes)
        for proc in processes:
            try:
                proc.wait(timeout=max(self._stop_deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def kill(self) -> None:
        """SIGKILL every worker now (a second stop signal)."""
        for proc in list(self.processes):
            with contextlib.suppress(ProcessLookupError):
                proc.kill()


def _server_class():
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server whose stop signals also stop the workers.

        The first SIGTERM/SIGINT starts the graceful shutdown of the API and of the
        workers together; a later one (also while the workers are being waited for,
        after uvicorn has returned) kills the workers and exits at once.
        """

        def __init__(self, config, pool: WorkerPool, grace_seconds: float):
            super().__init__(config)
            self.pool = pool
            self.grace_seconds = grace_seconds

        def handle_exit(self, sig, frame) -> None:
            if self.should_exit:
                print("struct2hair: second stop signal: exiting now", file=sys.stderr,
                      flush=True)
                self.pool.kill()
                os._exit(128 + int(sig))
            self.pool.begin_stop(self.grace_seconds)
            super().handle_exit(sig, frame)

        @contextlib.contextmanager
        def capture_signals(self):
            # Unlike uvicorn's own, these handlers stay installed after the server
            # returns (so a second signal still forces the exit) and nothing is re-raised.
            self.install_signal_handlers()
            yield

        def install_signal_handlers(self) -> None:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self.handle_exit)

    return Server


def _stop_seeding(signum, _frame) -> None:
    import multiprocessing

    print("struct2hair: stopped while seeding the CHS index", file=sys.stderr, flush=True)
    for child in multiprocessing.active_children():
        child.kill()
    os._exit(128 + signum)


def run_service(*, host: str = "127.0.0.1", port: int = 8000, n_workers: int = 1) -> None:
    """Serve the API and ``n_workers`` workers until SIGTERM/SIGINT."""
    import uvicorn

    from db.chs_store import seed_chs
    from db.engine import Database
    from db.settings import get_settings

    # Metrics of the API and its workers add up in one directory (db.metrics); it must
    # be set before any process imports prometheus_client.
    metrics_dir = None
    if not os.environ.get("PROMETHEUS_MULTIPROC_DIR"):
        metrics_dir = tempfile.mkdtemp(prefix="struct2hair-metrics-")
        os.environ["PROMETHEUS_MULTIPROC_DIR"] = metrics_dir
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
    # While the CHS index is seeded (building the default one takes minutes, in a pool of
    # processes), a stop signal ends the build's processes and this one at once.
    signal.signal(signal.SIGTERM, _stop_seeding)
    signal.signal(signal.SIGINT, _stop_seeding)
    database = Database(settings.database_url)
    seed_chs(database, seed_path=settings.chs_seed_path,
             progress=lambda stage, fraction: print(f"struct2hair: {stage}: {100 * fraction:.0f}%",
                                            file=sys.stderr, flush=True))
    database.dispose()
    grace = settings.shutdown_grace_seconds + 3.0
    config = uvicorn.Config("service.main:create_app", factory=True, host=host, port=port,
                            log_config=None, access_log=False,
                            timeout_graceful_shutdown=_HTTP_GRACE_SECONDS)
    pool = WorkerPool(n_workers, worker_thread_env(env, n_workers))
    server = _server_class()(config, pool, grace)
    server.install_signal_handlers()  # before the workers exist: none is ever orphaned
    pool.start()
    try:
        server.run()
    finally:
        pool.stop(grace)
        if metrics_dir is not None:
            shutil.rmtree(metrics_dir, ignore_errors=True)
