"""The library's parallel calls take the worker's share of the cores that the service's
supervisor sets, not every core of the machine."""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.spatial import cKDTree

from service.supervisor import worker_thread_env
from struct2hair.threads import worker_threads


@pytest.mark.parametrize("value, expected", [("3", 3), ("1", 1), (" 2 ", 2)])
def test_the_worker_threads_are_what_omp_num_threads_says(monkeypatch, value, expected):
    monkeypatch.setenv("OMP_NUM_THREADS", value)
    assert worker_threads() == expected


@pytest.mark.parametrize("value", [None, "", "0", "-2", "four"])
def test_without_a_usable_omp_num_threads_every_core_is_used(monkeypatch, value):
    if value is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", value)
    assert worker_threads() == max(1, os.cpu_count() or 1)


def test_each_workers_share_set_by_the_supervisor_is_what_the_library_reads(monkeypatch):
    """Four workers on this machine: each one's environment names a quarter of the
    cores (at least one), and the library's calls in that environment take it."""
    env = worker_thread_env({}, 4)
    monkeypatch.setenv("OMP_NUM_THREADS", env["OMP_NUM_THREADS"])
    assert worker_threads() == max(1, (os.cpu_count() or 1) // 4)


def test_the_neighbours_do_not_depend_on_the_thread_count():
    """Why the count is free to follow the worker's share: a KD-tree query gives the
    same neighbours, ties included, on one thread or several."""
    rng = np.random.default_rng(3)
    pts = np.round(rng.random((4000, 3)), 2)  # coarse grid: many equal distances
    tree = cKDTree(pts, balanced_tree=False, compact_nodes=False)
    one = tree.query(pts[:1500], k=8, workers=1)
    many = tree.query(pts[:1500], k=8, workers=4)
    assert np.array_equal(one[1], many[1]) and np.array_equal(one[0], many[0])
