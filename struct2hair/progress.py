"""One progress protocol for every long-running call: ``progress(stage, fraction)``.

Every library function that reports progress takes ``progress: Progress | None``, a callable
``progress(stage: str, fraction: float)`` with ``stage`` the name of the step running and
``fraction`` in [0, 1] the share of the *call* done so far (non-decreasing). The command line
and the benchmarks show it as a tqdm bar through :func:`tqdm_progress`; :func:`as_progress`
also accepts the ``True``/``False`` that the builders took before (a bool means "a tqdm bar
or nothing").
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

from .errors import InputError

__all__ = ["Progress", "as_progress", "scaled_progress", "tqdm_progress", "track_progress"]

_T = TypeVar("_T")

#: ``progress(stage, fraction)``: ``stage`` a step name, ``fraction`` in [0, 1] of the call.
Progress = Callable[[str, float], None]

#: Resolution of the tqdm bar: per mille, so that a long build moves visibly.
_BAR_STEPS = 1000


def tqdm_progress(desc: str, *, leave: bool = True) -> Progress:
    """A ``progress(stage, fraction)`` callable drawing one tqdm bar (on stderr).

    The bar opens on the first report, shows the current stage beside it, and closes when
    ``fraction`` reaches 1.

    Parameters
    ----------
    desc : str
        Label at the bar's left.
    leave : bool, optional
        Keep the finished bar on screen (default) or erase it.

    Returns
    -------
    callable
        ``progress(stage, fraction)``.
    """
    from tqdm.auto import tqdm

    state: dict = {"bar": None}

    def progress(stage: str, fraction: float) -> None:
        bar = state["bar"]
        if bar is None:
            bar = state["bar"] = tqdm(total=_BAR_STEPS, desc=desc, unit="‰", leave=leave)
        target = round(min(max(float(fraction), 0.0), 1.0) * _BAR_STEPS)
        if stage and stage != desc:
            bar.set_postfix_str(stage, refresh=False)
        if target > bar.n:
            bar.update(target - bar.n)
        if target >= _BAR_STEPS:
            bar.close()
            state["bar"] = None

    return progress


def as_progress(progress: Progress | bool | None, desc: str) -> Progress | None:
    """Normalise a ``progress`` argument: a callable, ``True`` (a tqdm bar) or ``False``/None.

    Parameters
    ----------
    progress : callable, bool or None
        ``progress(stage, fraction)``; ``True`` for a tqdm bar labelled ``desc``; ``False``
        or None for no reports.
    desc : str
        The bar's label when ``progress`` is ``True``.

    Returns
    -------
    callable or None
        ``progress(stage, fraction)``, or None when nothing is to be reported.

    Raises
    ------
    InputError
        ``progress`` is neither callable nor a bool nor None.
    """
    if progress is None or progress is False:
        return None
    if progress is True:
        return tqdm_progress(desc)
    if not callable(progress):
        raise InputError(f"progress must be a callable progress(stage, fraction), True, False "
                         f"or None, got {type(progress).__name__}")
    return progress


def scaled_progress(progress: Progress | None, start: float, width: float,
                    stage: str | None = None) -> Progress | None:
    """Map a sub-call's ``[0, 1]`` onto ``[start, start + width]`` of the caller's fraction.

    Parameters
    ----------
    progress : callable or None
        The caller's ``progress(stage, fraction)``; None gives None.
    start, width : float
        Where the sub-call's span lies in the caller's [0, 1].
    stage : str, optional
        Report under this stage name instead of the sub-call's own.

    Returns
    -------
    callable or None
        ``progress(stage, fraction)`` for the sub-call.
    """
    if progress is None:
        return None

    def report(sub_stage: str, fraction: float) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        progress(stage if stage is not None else sub_stage, start + width * fraction)

    return report


def track_progress(items: Iterable[_T], progress: Progress | None, stage: str,
                   total: int) -> Iterator[_T]:
    """Yield ``items``, reporting ``progress(stage, done / total)`` after each one's work.

    The report for item ``i`` comes when the loop asks for the next item, that is once the
    loop body has run for it, so the last report is ``(stage, 1.0)``.

    Parameters
    ----------
    items : iterable
        What the loop runs over.
    progress : callable or None
        ``progress(stage, fraction)``; None reports nothing.
    stage : str
        The stage name reported.
    total : int
        How many items there are (at least 1).

    Yields
    ------
    object
        The items, unchanged.
    """
    total = max(int(total), 1)
    for done, item in enumerate(items, start=1):
        yield item
        if progress is not None:
            progress(stage, min(done / total, 1.0))
