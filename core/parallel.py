"""Work spread over processes by Dask distributed: the buildings of one tile over the cores of this
machine, and tiles over the workers of a cluster. Dask schedules, moves the arrays, and redoes the
tasks of a worker that dies; nothing here is a pool or a queue of our own.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import shutil
import sys
import warnings
from contextlib import contextmanager
from typing import Callable, Iterator, List, Optional, Sequence, Tuple

from .errors import RoofReconError
from .progress import NO_PROGRESS, Progress

POLL_S = 0.2          # how often a wait looks at the cancel button
SCATTER_BYTES = 1_000_000   # arrays above this go to the workers by scatter, not inside the task
# What Dask's nanny gives the workers it spawns (distributed.nanny.pre-spawn-environ): the threads of
# the native libraries per task, read as they load...
THREAD_ENVIRON = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                  "RAYON_NUM_THREADS")   # rayon: lazrs's LAZ decompression, which threadpoolctl does not reach
# ...and, dropped here, Dask's MALLOC_TRIM_THRESHOLD_ (64 kB, to hand freed memory back to the OS).
# Setting it turns off glibc's sliding mmap threshold: every array over 128 kB is then mapped and
# unmapped afresh, its pages faulted in again each time. Measured on tiles: 1.6 M page faults and
# 5 s of system time per 3 tiles instead of 40 k and 0.5 s, a third more CPU per tile than in one
# process. A task frees its arrays when it ends, so memory does not grow without it.
DROPPED_ENVIRON = ("MALLOC_TRIM_THRESHOLD_",)
KNN_WORKERS = -1      # threads of a cKDTree query (scipy's `workers`; -1: every core); see thread_budget


def cores() -> int:
    """CPU cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


_THREADPOOLS = []   # threadpoolctl's ThreadpoolController, made on first use (it scans the loaded libraries)


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS and LAPACK on one thread inside the block (unchanged without threadpoolctl).

    For many tiny factorisations in a row, as scipy's Delaunay.transform (one 2 x 2 LU per triangle):
    OpenBLAS's threaded LU spends more on handing work to its threads than on the solve (the voids
    of a 1 km DTM: 2.3 s instead of 0.45 s), and returns the same numbers, bit for bit."""
    if not _THREADPOOLS:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _THREADPOOLS.append(None)
        else:
            _THREADPOOLS.append(ThreadpoolController())
    if _THREADPOOLS[0] is None:
        yield
        return
    with _THREADPOOLS[0].limit(limits=1, user_api="blas"):
        yield


def worker_python() -> str:
    """The Python that worker processes start with. Inside QGIS, sys.executable is the QGIS binary
    (or qgis_process), which cannot run a worker; the interpreter QGIS embeds can."""
    exe = sys.executable or ""
    if os.path.basename(exe).startswith("python"):
        return exe
    for candidate in (os.path.join(sys.prefix, "bin", "python3"), shutil.which("python3") or "",
                      "/usr/bin/python3"):
        if candidate and os.path.isfile(candidate) and ".pyenv" not in candidate:
            return candidate
    raise RoofReconError("No Python interpreter found to start Dask workers with")


def knn_workers() -> int:
    """The `workers` argument of cKDTree queries: every core, or the task's budget in a Dask worker."""
    return KNN_WORKERS


def task_threads() -> Optional[int]:
    """Threads a task may use in this process: None outside a Dask worker (the libraries' own
    defaults, every core); in a worker, what its nanny set OMP_NUM_THREADS to (dask_client: the
    cores over the workers; Dask's own default: 1), so that the workers of a host share its cores
    instead of each starting a thread per core."""
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):   # ValueError: not in a worker
        return None
    try:
        return max(int(os.environ.get("OMP_NUM_THREADS", "1")), 1)
    except ValueError:
        return 1


@contextmanager
def thread_budget(threads: Optional[int]) -> Iterator[None]:
    """While inside, the BLAS and OpenMP pools (threadpoolctl), torch and the cKDTree queries on at
    most `threads` threads (None: as they are); restored after. The results do not depend on it."""
    global KNN_WORKERS
    if threads is None:
        yield
        return
    from threadpoolctl import threadpool_limits

    # torch only once loaded (a task of building models never needs it); loaded later, it starts on
    # OMP_NUM_THREADS, which the nanny set to the same share
    torch = sys.modules.get("torch")
    before = KNN_WORKERS, torch.get_num_threads() if torch is not None else None
    KNN_WORKERS = threads
    if torch is not None:
        torch.set_num_threads(threads)
    try:
        with threadpool_limits(limits=threads):
            yield
    finally:
        KNN_WORKERS = before[0]
        if torch is not None:
            torch.set_num_threads(before[1])


def _in_budget(function: Callable, *args):
    """function(*args) on this worker's share of the threads (a Dask task)."""
    with thread_budget(task_threads()):
        return function(*args)


@contextmanager
def dask_client(address: Optional[str] = None, workers: Optional[int] = None) -> Iterator[object]:
    """A Dask client: of the scheduler at `address` (tcp://host:8786), or of a LocalCluster of
    `workers` processes (default: one per core) with one thread each and an equal share of the cores
    for the threads of their libraries, closed on exit."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise RoofReconError("Distributed processing needs Dask: install python3-distributed "
                             "(Debian/Ubuntu) or `pip install distributed`") from exc
    if address:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise RoofReconError(f"No Dask scheduler answers at {address}: {exc}") from exc
        try:
            yield client
        finally:
            client.close()
        return
    # workers are spawned processes: they start from the interpreter and sys.path of this one, and
    # keep the log free of the deprecation warnings their libraries give on this Python
    import dask

    multiprocessing.set_executable(worker_python())
    workers = workers or cores()
    share = str(max(cores() // workers, 1))
    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
               if k not in DROPPED_ENVIRON}
    environ.update({k: share for k in THREAD_ENVIRON})
    # the nanny takes these from this process's environment first, and children inherit it
    override = {k: None for k in DROPPED_ENVIRON}
    override.update(environ, PYTHONWARNINGS="ignore::DeprecationWarning")
    saved = {k: os.environ.get(k) for k in override}
    _set_environ(override)
    try:
        with warnings.catch_warnings(), dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
            warnings.simplefilter("ignore", DeprecationWarning)
            # workers log only what is critical: a task's error comes back through its future (and
            # is reported with the tile or building), while Debian 12's distributed logs a worker's
            # close cancelled by the cluster's end as a traceback (seen after 16 big tiles), which
            # reads like a failure
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL)
    finally:
        _set_environ(saved)   # the nanny writes its environ here too
    with cluster, Client(cluster) as client:
        try:
            yield client
        finally:
            _retire_workers(client)


def _retire_workers(client) -> None:
    """Close a LocalCluster's workers before its scheduler: a worker that outlives the scheduler logs
    a heartbeat traceback (seen under load on Debian 13's distributed), which reads like a failure."""
    try:
        client.retire_workers(close_workers=True)
    except Exception:  # a worker already gone (killed, or closing): the cluster closes the rest
        pass


@contextmanager
def dask_client_after(work: Callable[[], object], address: Optional[str] = None, workers: Optional[int] = None,
                      preload: Sequence[str] = ()) -> Iterator[Tuple[object, object]]:
    """(client, work()): work() first, then dask_client(address, workers) with the `preload` modules
    imported by every worker. Not on another thread while work() runs: that deadlocked qgis_process
    now and then (a threadpoolctl library scan against an import on the other thread)."""
    result = work()
    with dask_client(address, workers) as client:
        client.run(_import_modules, tuple(preload))
        yield client, result


def _import_modules(names: Tuple[str, ...]) -> None:
    import importlib

    for name in names:
        try:
            importlib.import_module(name)
        except ImportError:   # not installed here: the task that needs it says so
            pass


def _set_environ(values: dict) -> None:
    for k, v in values.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = str(v)


def map_in_order(client, function: Callable, jobs: Sequence[tuple], progress: Progress = NO_PROGRESS,
                 on_result: Optional[Callable[[int, object], None]] = None,
                 priorities: Optional[Sequence[int]] = None) -> List[object]:
    """[function(*job) for job in jobs] computed by the client's workers, in the order of `jobs`;
    progress as they finish, Canceled (the rest cancelled) when the user stops. An exception of a
    job is raised here, after the others were cancelled. `priorities`: jobs of higher ones start
    first (default: in order)."""
    from distributed import as_completed

    priorities = [0] * len(jobs) if priorities is None else [int(p) for p in priorities]
    futures: List[object] = [None] * len(jobs)
    # submitted highest first too: the first few start as soon as they arrive, before the rest are known
    for k in sorted(range(len(jobs)), key=lambda k: -priorities[k]):
        futures[k] = client.submit(_in_budget, function, *_scattered(client, jobs[k]), pure=False,
                                   key=_key(function), priority=priorities[k])
    index = {f.key: k for k, f in enumerate(futures)}
    results: List[object] = [None] * len(futures)
    done = 0
    try:
        pending = as_completed(futures, with_results=False)
        while done < len(futures):
            progress.check()
            batch = pending.next_batch(block=False) or _wait_one(pending)
            for future in batch:
                k = index[future.key]
                results[k] = future.result()
                if on_result is not None:
                    on_result(k, results[k])
                done += 1
                progress.update(done / len(futures))
    except BaseException:
        client.cancel(futures)
        raise
    return results


def _key(function: Callable) -> str:
    """A task's key named after the function it runs, not after _in_budget (the dashboard's names)."""
    import uuid

    return f"{getattr(function, '__name__', 'task')}-{uuid.uuid4().hex}"


def _scattered(client, job: tuple) -> list:
    """The job's arguments, large arrays sent to the workers ahead of the task (Dask's advice for
    arguments over a megabyte: the task itself stays small for the scheduler)."""
    import numpy as np

    return [client.scatter(a) if isinstance(a, np.ndarray) and a.nbytes > SCATTER_BYTES else a for a in job]


def _wait_one(pending) -> list:
    """The next finished future, waiting at most POLL_S so that a cancel is seen."""
    import time

    deadline = time.monotonic() + POLL_S
    while time.monotonic() < deadline:
        batch = pending.next_batch(block=False)
        if batch:
            return batch
        time.sleep(0.01)
    return []


__all__ = ["cores", "dask_client", "dask_client_after", "knn_workers", "map_in_order", "one_blas_thread",
           "task_threads", "thread_budget", "worker_python"]
