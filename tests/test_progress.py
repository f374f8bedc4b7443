"""The one progress protocol, ``progress(stage, fraction)``, and its shared helpers."""

from __future__ import annotations

import pytest

from struct2hair.errors import InputError
from struct2hair.progress import as_progress, scaled_progress, tqdm_progress, track_progress


def _recorder():
    calls = []
    return calls, lambda stage, fraction: calls.append((stage, fraction))


def test_as_progress_takes_a_callable_a_bool_or_none():
    calls, record = _recorder()
    assert as_progress(record, "x") is record
    assert as_progress(None, "x") is None and as_progress(False, "x") is None
    bar = as_progress(True, "x")
    assert callable(bar) and bar is not record
    bar("x", 1.0)  # draws and closes a bar without error
    with pytest.raises(InputError, match="progress must be a callable"):
        as_progress("yes", "x")


def test_track_progress_reports_after_each_item_and_ends_at_one():
    calls, record = _recorder()
    seen = []
    for item in track_progress("abcd", record, "build", 4):
        seen.append((item, len(calls)))  # no report for an item before its work is done
    assert seen == [("a", 0), ("b", 1), ("c", 2), ("d", 3)]
    assert calls == [("build", 0.25), ("build", 0.5), ("build", 0.75), ("build", 1.0)]
    assert list(track_progress([1, 2], None, "build", 2)) == [1, 2]


def test_scaled_progress_maps_a_sub_call_into_the_callers_span():
    calls, record = _recorder()
    sub = scaled_progress(record, 0.1, 0.9, stage="blend")
    sub("diffusion", 0.0)
    sub("diffusion", 0.5)
    sub("diffusion", 2.0)  # clipped: a sub-call never pushes the caller past its span
    assert calls == [("blend", 0.1), ("blend", pytest.approx(0.55)), ("blend", 1.0)]
    assert scaled_progress(None, 0.0, 1.0) is None
    calls.clear()
    scaled_progress(record, 0.5, 0.5)("tracing", 0.0)
    assert calls == [("tracing", 0.5)]  # the sub-call's own stage name by default


def test_tqdm_progress_bar_follows_fractions_and_closes(capsys):
    progress = tqdm_progress("demo")
    for fraction in (0.0, 0.25, 0.25, 1.0):
        progress("stage", fraction)
    err = capsys.readouterr().err
    assert "demo" in err and "100%" in err
