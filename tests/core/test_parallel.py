"""core/parallel.py: the threads of a task, and what a LocalCluster's workers start with."""
from __future__ import annotations

import os

import numpy as np
import pytest

from roofrecon.core.parallel import (cores, dask_client, dask_client_after, knn_workers, map_in_order, task_threads,
                                     thread_budget)


def _pools():
    from threadpoolctl import threadpool_info

    return [p["num_threads"] for p in threadpool_info()]


def test_a_thread_budget_limits_the_libraries_and_the_knn_queries_and_is_undone():
    torch = pytest.importorskip("torch")
    saved = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        before = knn_workers(), _pools()
        with thread_budget(1):
            assert knn_workers() == 1 and all(n == 1 for n in _pools()) and torch.get_num_threads() == 1
        assert (knn_workers(), _pools(), torch.get_num_threads()) == before + (2,)
        with thread_budget(None):                 # outside Dask: as they were
            assert (knn_workers(), _pools(), torch.get_num_threads()) == before + (2,)
    finally:
        torch.set_num_threads(saved)
    assert task_threads() is None


@pytest.mark.slow
def test_local_cluster_workers_share_the_cores_and_keep_glibc_s_own_memory_trimming():
    pytest.importorskip("distributed")
    share = max(cores() // 2, 1)
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_", "PYTHONWARNINGS")
    environ = [os.environ.get(k) for k in names]
    with dask_client(workers=2) as client:
        def worker_environ(name):          # os.environ.get itself would carry this process's environ
            return os.environ.get(name)

        assert set(client.run(worker_environ, "MALLOC_TRIM_THRESHOLD_").values()) == {None}
        assert set(client.run(worker_environ, "OMP_NUM_THREADS").values()) == {str(share)}
        assert map_in_order(client, knn_workers, [(), ()]) == [share, share]   # a task's kNN queries
        assert map_in_order(client, task_threads, [()]) == [share]
    assert [os.environ.get(k) for k in names] == environ   # the nanny's environ not left in this process


@pytest.mark.slow
def test_jobs_of_higher_priority_start_first_and_results_come_in_job_order():
    pytest.importorskip("distributed")
    import time

    with dask_client(workers=1) as client:   # one task at a time: the clock says which ran first
        started = map_in_order(client, time.monotonic, [()] * 5, priorities=[1, 5, 2, 4, 3])
    assert list(np.argsort(started)) == [1, 3, 4, 2, 0]


@pytest.mark.slow
def test_work_runs_while_the_cluster_starts_and_a_failure_closes_the_cluster():
    pytest.importorskip("distributed")
    import multiprocessing
    import sys

    with dask_client_after(lambda: 42, workers=1, preload=("xml.dom.minidom", "no_such_module")) as (client, got):
        assert got == 42
        assert list(client.run(lambda: "xml.dom.minidom" in sys.modules).values()) == [True]
    with pytest.raises(ZeroDivisionError):
        with dask_client_after(lambda: 1 / 0, workers=1):
            pass
    assert not multiprocessing.active_children()
