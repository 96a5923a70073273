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
from typing import Callable, Iterator, List, Optional, Sequence

from .errors import RoofReconError
from .progress import NO_PROGRESS, Progress

POLL_S = 0.2          # how often a wait looks at the cancel button
SCATTER_BYTES = 1_000_000   # arrays above this go to the workers by scatter, not inside the task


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


@contextmanager
def dask_client(address: Optional[str] = None, workers: Optional[int] = None) -> Iterator[object]:
    """A Dask client: of the scheduler at `address` (tcp://host:8786), or of a LocalCluster of
    `workers` processes (default: one per core) with one thread each, closed on exit."""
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
    multiprocessing.set_executable(worker_python())
    saved = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = "ignore::DeprecationWarning"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            cluster = LocalCluster(n_workers=workers or cores(), threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR)
    finally:
        if saved is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = saved
    with cluster, Client(cluster) as client:
        yield client


def map_in_order(client, function: Callable, jobs: Sequence[tuple], progress: Progress = NO_PROGRESS,
                 on_result: Optional[Callable[[int, object], None]] = None) -> List[object]:
    """[function(*job) for job in jobs] computed by the client's workers, in the order of `jobs`;
    progress as they finish, Canceled (the rest cancelled) when the user stops. An exception of a
    job is raised here, after the others were cancelled."""
    from distributed import as_completed

    futures = [client.submit(function, *_scattered(client, job), pure=False) for job in jobs]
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


__all__ = ["cores", "dask_client", "map_in_order", "one_blas_thread", "worker_python"]
