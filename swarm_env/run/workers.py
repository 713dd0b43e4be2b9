"""Worker processes for chunked experiments: in order, bounded, never orphaned.

``map_chunks(fn, chunks, workers)`` is ``[fn(c) for c in chunks]`` on up to ``workers``
processes (capped to the chunks and the usable cores; 1 runs in this process). Results come back
in chunk order, so an experiment whose chunks draw from their own seeds gives the same result for
any number of workers. ``map_all_chunks`` gives the same list but hands every chunk out as soon as
a worker is free (for chunks of very unequal cost, given costliest first), holding all results.
Workers exit when the process that started them dies, even by ``kill -9``
(``prctl(PR_SET_PDEATHSIG)`` on Linux, a parent-watching thread elsewhere).

Every chunk runs with numpy's BLAS on one thread (``run_chunk``), here, in a worker or on a
cluster: a network's forward pass is a matrix product, and BLAS sums it in another order on
another number of threads, so a learned policy's results would otherwise depend on where the
chunk ran (Ray's workers take one thread, this process as many as the cores).

Inside ``on_cluster(address)`` (what ``--address`` does for a whole command) the same functions
send the chunks to a Ray cluster instead (``swarm_env.run.cluster``): the same results in the same
order, as many chunks at a time as the cluster has CPUs (``workers`` then does not apply), and
``ClusterError`` naming a chunk that failed there. Outside it nothing imports Ray.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from functools import partial

from swarm_env import checks

__all__ = [
    "default_workers",
    "effective_workers",
    "imap_chunks",
    "local_workers",
    "map_all_chunks",
    "map_chunks",
    "on_cluster",
    "pool_context",
    "process_pool",
    "run_chunk",
    "usable_cores",
    "where",
]

_CLUSTER: list = [None]
"""The ``swarm_env.run.cluster.Cluster`` the maps send their chunks to, or None: this machine."""


@contextmanager
def on_cluster(address: str | None):
    """Inside the block, the maps run their chunks as tasks on the Ray cluster at ``address``
    (``HOST:PORT`` or ``auto``), joined when the first chunk is sent and left at the end; with
    ``address`` None, nothing changes (and Ray is not imported)."""
    if address is None:
        yield
        return
    from swarm_env.run.cluster import Cluster

    cluster = Cluster(address)
    _CLUSTER[0] = cluster
    try:
        yield
    finally:
        _CLUSTER[0] = None
        cluster.close()


def where() -> str | dict:
    """Where the chunks run, for a run's manifest: ``"local"``, or the cluster (its address, Ray's
    version, its nodes and CPUs)."""
    cluster = _CLUSTER[0]
    return "local" if cluster is None else cluster.describe()


def run_chunk(fn: Callable, chunk):
    """``fn(chunk)`` with numpy's BLAS on one thread (``threadpoolctl``), so that the result of
    a chunk does not depend on the threads of the process it runs in."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        return fn(chunk)


def pool_context():
    """Fork where the platform has it (workers inherit compiled kernels), else spawn."""
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform reports it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def effective_workers(workers: int, tasks: int) -> int:
    """``workers`` capped to the number of tasks and of usable cores (at least 1); on a cluster
    (``on_cluster``), the cluster's CPUs capped to the number of tasks."""
    cluster = _CLUSTER[0]
    if cluster is not None:
        return max(1, min(cluster.cpus(), int(tasks)))
    return max(1, min(int(workers), int(tasks), usable_cores()))


def local_workers(workers: int) -> int:
    """The worker processes a map starts on this machine, for the memory checks: ``workers``
    capped to the usable cores, or none on a cluster (the chunks' memory is on its nodes)."""
    if _CLUSTER[0] is not None:
        return 0
    return max(1, min(int(workers), usable_cores()))


_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent: int) -> None:
    """Pool initializer: end this worker when the process that started it dies.

    On Linux the kernel does it (``prctl(PR_SET_PDEATHSIG, SIGKILL)``); elsewhere, or if that
    call fails, a daemon thread polls the parent's pid every half second. Either way a worker
    whose parent died before this ran exits at once.
    """
    armed = False
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent:
        os._exit(1)
    if not armed:

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers exit when this process dies (even by ``kill -9``)."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=pool_context(),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )


def imap_chunks(
    fn: Callable, chunks: Sequence, workers: int, progress: Callable[[int], None] | None = None
) -> Iterator:
    """``fn(c) for c in chunks``, yielded in order, on up to ``workers`` processes.

    ``workers`` is capped to the number of chunks and of usable cores (1: in this process).
    At most ``4 * workers`` chunks are submitted or finished-but-not-yet-yielded at a time, so
    memory holds a bounded number of results however many chunks there are.
    """
    workers = effective_workers(checks.integer("workers", workers, 1), len(chunks))
    return _imap(fn, chunks, workers, progress)


def _imap(fn: Callable, chunks: Sequence, workers: int, progress) -> Iterator:
    cluster = _CLUSTER[0]
    if cluster is not None:
        yield from cluster.imap(partial(run_chunk, fn), chunks, 4 * workers, progress)
        return
    if workers == 1:
        for chunk in chunks:
            result = run_chunk(fn, chunk)
            if progress:
                progress(1)
            yield result
        return
    window = 4 * workers
    pool = process_pool(workers)
    try:
        pending: dict[int, Future] = {}
        submitted = 0
        for index in range(len(chunks)):
            while submitted < len(chunks) and submitted - index < window:
                pending[submitted] = pool.submit(run_chunk, fn, chunks[submitted])
                submitted += 1
            result = pending.pop(index).result()
            if progress:
                progress(1)
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def map_chunks(
    fn: Callable, chunks: Sequence, workers: int, progress: Callable[[int], None] | None = None
) -> list:
    """``[fn(c) for c in chunks]``, in order, on up to ``workers`` processes (see
    ``imap_chunks``: capped to the chunks and the cores; 1: in this process)."""
    return list(imap_chunks(fn, chunks, workers, progress))


def map_all_chunks(
    fn: Callable, chunks: Sequence, workers: int, progress: Callable[[int], None] | None = None
) -> list:
    """``[fn(c) for c in chunks]``, in order, on up to ``workers`` processes, each chunk started
    as soon as a worker is free and ``progress(1)`` called as each one ends (in any order).

    ``map_chunks`` keeps at most ``4 * workers`` chunks ahead of the first unfinished one, so
    one long chunk at the front stalls the other workers; here nothing waits for it, and every
    result is held until the last (the caller's memory, as a list of all results needs).
    """
    workers = effective_workers(checks.integer("workers", workers, 1), len(chunks))
    cluster = _CLUSTER[0]
    if cluster is not None:
        return list(
            cluster.imap(partial(run_chunk, fn), chunks, 2 * workers, progress, hold_all=True)
        )
    if workers == 1:
        return list(_imap(fn, chunks, 1, progress))
    from concurrent.futures import as_completed

    results: list = [None] * len(chunks)
    pool = process_pool(workers)
    try:
        futures = {pool.submit(run_chunk, fn, chunk): k for k, chunk in enumerate(chunks)}
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            if progress:
                progress(1)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return results


def default_workers() -> int:
    """Both cores where there are two or more."""
    return max(1, min(2, os.cpu_count() or 1))
