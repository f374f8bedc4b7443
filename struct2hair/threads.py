"""How many threads the library's own parallel calls may start.

scipy's KD-tree queries and FFTs take a ``workers`` count, and ``-1`` means every core
(``os.cpu_count()``) whatever the process was told: it ignores ``OMP_NUM_THREADS``.
The service's supervisor runs several workers on one machine and gives each its share
of the cores through ``OMP_NUM_THREADS`` and its siblings
(``service.supervisor.worker_thread_env``); with ``-1`` every worker's calls would
still start one thread per core.  :func:`worker_threads` reads that share, so the
library's calls and the native pools (BLAS, numba) agree.

The results do not depend on the count: each query is answered alone and each
transform is computed alone, whichever thread runs it.
"""

from __future__ import annotations

import os

__all__ = ["worker_threads"]


def worker_threads() -> int:
    """Threads for one parallel call: ``$OMP_NUM_THREADS`` when it is set to a positive
    integer, else every core.

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> worker_threads() >= 1
    True
    """
    value = os.environ.get("OMP_NUM_THREADS", "").strip()
    if value.isdigit() and int(value) > 0:
        return int(value)
    return max(1, os.cpu_count() or 1)
