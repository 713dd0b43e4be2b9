"""Worker processes for chunked experiments: in order, bounded, never orphaned.

``map_chunks(fn, chunks, workers)`` is ``[fn(c) for c in chunks]`` on up to ``workers``
processes (capped to the chunks and the usable cores; 1 runs in this process). Results come back
in chunk order, so an experiment whose chunks draw from their own seeds gives the same result for
any number of workers. ``map_all_chunks`` gives the same list but hands every chunk out as soon as
a worker is free (for chunks of very unequal cost, given costliest first), holding all results.
Workers exit when the process that started them dies, even by ``kill -9``
(``prctl(PR_SET_PDEATHSIG)`` on Linux, a parent-watching thread elsewhere).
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

from swarm_env import checks

__all__ = [
    "default_workers",
    "effective_workers",
    "imap_chunks",
    "map_all_chunks",
    "map_chunks",
    "pool_context",
    "process_pool",
    "usable_cores",
]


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
    """``workers`` capped to the number of tasks and of usable cores (at least 1)."""
    return max(1, min(int(workers), int(tasks), usable_cores()))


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
        max_workers=workers, mp_context=pool_context(), initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )  # fmt: skip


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
    if workers == 1:
        for chunk in chunks:
            result = fn(chunk)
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
                pending[submitted] = pool.submit(fn, chunks[submitted])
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
    if workers == 1:
        return list(_imap(fn, chunks, 1, progress))
    from concurrent.futures import as_completed

    results: list = [None] * len(chunks)
    pool = process_pool(workers)
    try:
        futures = {pool.submit(fn, chunk): k for k, chunk in enumerate(chunks)}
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
