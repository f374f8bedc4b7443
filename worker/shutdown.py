"""How a worker process stops: promptly in every state, and at once on a second signal.

Python runs signal handlers in the main thread between two bytecodes, so a handler
alone cannot stop a worker whose main thread sits in one long native call (a numba
kernel, a blocked database read while the CHS index loads). :class:`StopSignals`
therefore also has the C-level handler write each signal to a pipe
(:func:`signal.set_wakeup_fd`) that a watcher thread reads at once:

1. The first SIGTERM/SIGINT asks the worker to stop (:meth:`Worker.stop`): it hands its
   job back at the next stage boundary and exits normally.
2. If it has not exited ``grace_seconds`` later, the watcher hands the job back itself
   (fenced by the lease, so a result stored meanwhile wins) and ends the process.
3. A second signal ends the process at once (the job's lease then expires and another
   worker retries it).
"""

from __future__ import annotations

import logging
import os
import select
import signal
import threading
import time

from db.settings import PARENT_PID_VARIABLE

__all__ = ["StopSignals", "die_with_parent", "FORCED_EXIT"]

logger = logging.getLogger("struct2hair.worker")

_HANDLED = (signal.SIGTERM, signal.SIGINT)
#: Exit status after a forced stop (128 + SIGTERM, as if killed by it).
FORCED_EXIT = 143


def die_with_parent() -> None:
    """Get SIGTERM when the parent ``struct2hair serve`` dies, even by SIGKILL (Linux).

    Done here, after ``exec``, rather than in a ``preexec_fn``: code that runs between
    ``fork`` and ``exec`` of a multi-threaded parent can deadlock, and such a child
    never execs and ignores SIGTERM. If the parent died before the request took effect,
    exit now.
    """
    expected = os.environ.get(PARENT_PID_VARIABLE)
    if not expected:
        return
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return
    if str(os.getppid()) != expected:
        os._exit(0)


class StopSignals:
    """SIGTERM/SIGINT handling of a worker process (install from the main thread).

    Parameters
    ----------
    grace_seconds : float
        After the first signal, how long the worker may take to hand its job back at a
        stage boundary before the watcher does it and ends the process, in seconds.
    """

    def __init__(self, grace_seconds: float):
        self.grace_seconds = float(grace_seconds)
        self.worker = None
        self.first_signal_at: float | None = None
        self._read, self._write = os.pipe()
        os.set_blocking(self._write, False)
        self._thread = threading.Thread(target=self._watch, name="stop-signals", daemon=True)

    def install(self) -> StopSignals:
        """Route SIGTERM/SIGINT to the watcher; returns ``self``."""
        for sig in _HANDLED:
            # The Python-level handler only replaces the default action (exit at once /
            # KeyboardInterrupt); the watcher thread acts on the byte the C handler writes.
            signal.signal(sig, lambda *_: None)
        signal.set_wakeup_fd(self._write, warn_on_full_buffer=False)
        self._thread.start()
        return self

    def attach(self, worker) -> None:
        """The worker to stop (a signal before this ends the process: it holds nothing)."""
        self.worker = worker
        if self.first_signal_at is not None:
            worker.stop()

    def _watch(self) -> None:
        while True:
            signum = os.read(self._read, 1)[0]
            if signum not in _HANDLED:
                continue
            if self.first_signal_at is not None:
                logger.warning("second stop signal: exiting now", extra={"signal": signum})
                os._exit(FORCED_EXIT)
            self.first_signal_at = time.monotonic()
            worker = self.worker
            logger.info("stop requested", extra={"signal": signum,
                                                 "worker": getattr(worker, "id", None)})
            if worker is None:
                os._exit(0)
            worker.stop()
            ready, _, _ = select.select([self._read], [], [], self.grace_seconds)
            if ready:
                continue  # the next byte is the second signal: exit at once above
            logger.warning("the worker did not stop within the grace period: handing its "
                           "job back and exiting",
                           extra={"worker": worker.id, "grace_seconds": self.grace_seconds})
            self._hand_back(worker)
            os._exit(FORCED_EXIT)

    @staticmethod
    def _hand_back(worker, timeout: float = 3.0) -> None:
        # In a thread of its own: a database that does not answer must not keep the
        # process alive past the grace period.
        done = threading.Thread(target=worker.hand_back, name="hand-back", daemon=True)
        done.start()
        done.join(timeout)
