"""The one best-of-N timer every benchmark script uses.

The machines are shared and noisy: the minimum over a few repeats is the least disturbed
measurement. ``clock`` picks wall time (default) or CPU time (``time.process_time``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

__all__ = ["best_time", "best_time_and_result"]


def best_time_and_result(fn: Callable[[], Any], repeats: int = 3, *,
                         clock: Callable[[], float] = time.perf_counter) -> tuple[float, Any]:
    """Best time of ``repeats`` calls of ``fn`` (seconds of ``clock``) and the last result."""
    best, out = float("inf"), None
    for _ in range(max(1, int(repeats))):
        start = clock()
        out = fn()
        best = min(best, clock() - start)
    return best, out


def best_time(fn: Callable[[], Any], repeats: int = 3, *,
              clock: Callable[[], float] = time.perf_counter) -> float:
    """Best time of ``repeats`` calls of ``fn``, in seconds of ``clock``."""
    return best_time_and_result(fn, repeats, clock=clock)[0]
