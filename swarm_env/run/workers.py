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

Progress inside a chunk: with ``weights`` (each chunk's work in the caller's units, e.g. its
runs) the maps call ``progress`` with amounts of those units as they come, not 1 per chunk: a
chunk's ``fn`` calls ``report_progress(amount)`` as it goes (here or in a worker process,
whence the amounts come back through a queue, at most a few a second), and when the chunk ends
the map adds what the chunk had not reported of its weight; so a bar moves within the first
chunk and ends at the sum of the weights. Nothing of it reaches the results. On a cluster the
amounts come per chunk only (its weight, as it ends).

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
from typing import Any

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
    "report_progress",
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


_REPORT: list = [None]
"""Where ``report_progress`` sends amounts in this process: None (nowhere), or a function of
``(amount)`` that the running map set for the chunk it runs."""

REPORT_EVERY = 0.25
"""Seconds between a worker's progress messages (the amounts in between are summed)."""


def report_progress(amount: float) -> None:
    """Inside a chunk's ``fn``: ``amount`` more of the chunk's weight is done (``map_chunks``'
    ``weights``). Does nothing where no map with weights runs the chunk (a cluster, a direct
    call)."""
    sink = _REPORT[0]
    if sink is not None:
        sink(amount)


class _Throttled:
    """A worker's sink for one chunk: sums the amounts and puts ``(index, sum)`` on the queue at
    most every ``REPORT_EVERY`` seconds."""

    def __init__(self, queue, index: int):
        self.queue, self.index = queue, index
        self.pending, self.last = 0.0, time.monotonic()

    def __call__(self, amount: float) -> None:
        self.pending += amount
        now = time.monotonic()
        if now - self.last >= REPORT_EVERY:
            self.queue.put((self.index, self.pending))
            self.pending, self.last = 0.0, now


_QUEUE: list = [None]
"""The progress queue of this worker process (set by its pool's initializer), or None."""


def _init_worker(parent: int, queue) -> None:
    _exit_with_parent(parent)
    _QUEUE[0] = queue


def _run_reporting(fn: Callable, index: int, chunk):
    """``run_chunk(fn, chunk)`` in a worker, its ``report_progress`` amounts sent to the map
    (tagged with the chunk's ``index``) through the pool's queue."""
    queue = _QUEUE[0]
    _REPORT[0] = None if queue is None else _Throttled(queue, index)
    try:
        return run_chunk(fn, chunk)
    finally:
        _REPORT[0] = None


class _Progress:
    """The parent's side of a map with ``weights``: each chunk's reported amounts passed on to
    ``progress`` as they come (from this process or a queue read by a thread), and at its end
    the rest of its weight; amounts that arrive after a chunk ended are dropped."""

    def __init__(self, progress: Callable[[float], None], weights: Sequence[float]):
        self.progress, self.weights = progress, [float(w) for w in weights]
        self.reported = [0.0] * len(self.weights)
        self.done = [False] * len(self.weights)
        self.lock = threading.Lock()
        self.queue: Any = None  # a SimpleQueue of the pool's context, once started
        self.thread: threading.Thread | None = None

    def add(self, index: int, amount: float) -> None:
        with self.lock:  # progress is called under it: one caller at a time (a bar's update)
            if self.done[index]:
                return
            amount = min(amount, self.weights[index] - self.reported[index])
            if amount > 0.0:
                self.reported[index] += amount
                self.progress(amount)

    def finish(self, index: int) -> None:
        with self.lock:
            if self.done[index]:
                return
            self.done[index] = True
            rest = self.weights[index] - self.reported[index]
            if rest > 0.0:
                self.progress(rest)

    def local(self, index: int) -> Callable[[float], None]:
        return lambda amount: self.add(index, amount)

    def start_queue(self, ctx):
        """A queue for worker processes and a thread here that reads it (``stop`` ends it)."""
        queue = self.queue = ctx.SimpleQueue()

        def read() -> None:
            while True:
                item = queue.get()
                if item is None:
                    return
                self.add(*item)

        self.thread = threading.Thread(target=read, name="chunk-progress", daemon=True)
        self.thread.start()
        return queue

    def stop(self) -> None:
        if self.thread is not None:
            self.queue.put(None)
            self.thread.join(timeout=5.0)
            self.thread = None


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


def process_pool(workers: int, tracker: _Progress | None = None) -> ProcessPoolExecutor:
    """A process pool whose workers exit when this process dies (even by ``kill -9``); with
    ``tracker``, its workers send their chunks' progress to it through a queue."""
    ctx = pool_context()
    queue = None if tracker is None else tracker.start_queue(ctx)
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(os.getpid(), queue),
    )


def _tracker(progress, weights, chunks) -> _Progress | None:
    if progress is None or weights is None:
        return None
    if len(weights) != len(chunks):
        raise ValueError(f"{len(weights)} weights for {len(chunks)} chunks")
    return _Progress(progress, weights)


def _on_cluster_progress(progress, tracker: _Progress | None):
    """What a cluster's map calls per finished chunk: ``progress(1)``, or with weights the
    mean weight (the cluster reports no chunk's index; the total is the same)."""
    if progress is None or tracker is None:
        return progress
    mean = sum(tracker.weights) / max(1, len(tracker.weights))
    return lambda k: progress(k * mean)


def imap_chunks(
    fn: Callable,
    chunks: Sequence,
    workers: int,
    progress: Callable[[float], None] | None = None,
    weights: Sequence[float] | None = None,
) -> Iterator:
    """``fn(c) for c in chunks``, yielded in order, on up to ``workers`` processes.

    ``workers`` is capped to the number of chunks and of usable cores (1: in this process).
    At most ``4 * workers`` chunks are submitted or finished-but-not-yet-yielded at a time, so
    memory holds a bounded number of results however many chunks there are. ``progress`` gets
    1 per chunk, or with ``weights`` amounts of them as the chunks report them
    (``report_progress``; the module's docstring).
    """
    workers = effective_workers(checks.integer("workers", workers, 1), len(chunks))
    return _imap(fn, chunks, workers, progress, _tracker(progress, weights, chunks))


def _local_chunk(fn: Callable, chunk, index: int, tracker: _Progress | None):
    """``run_chunk`` in this process, its ``report_progress`` amounts passed to ``tracker``."""
    if tracker is None:
        return run_chunk(fn, chunk)
    _REPORT[0] = tracker.local(index)
    try:
        return run_chunk(fn, chunk)
    finally:
        _REPORT[0] = None


def _ended(progress, tracker: _Progress | None, index: int) -> None:
    if tracker is not None:
        tracker.finish(index)
    elif progress:
        progress(1)


def _imap(fn: Callable, chunks: Sequence, workers: int, progress, tracker=None) -> Iterator:
    cluster = _CLUSTER[0]
    if cluster is not None:
        on_chunk = _on_cluster_progress(progress, tracker)
        yield from cluster.imap(partial(run_chunk, fn), chunks, 4 * workers, on_chunk)
        return
    if workers == 1:
        for index, chunk in enumerate(chunks):
            result = _local_chunk(fn, chunk, index, tracker)
            _ended(progress, tracker, index)
            yield result
        return
    window = 4 * workers
    pool = process_pool(workers) if tracker is None else process_pool(workers, tracker)
    try:
        pending: dict[int, Future] = {}
        submitted = 0
        for index in range(len(chunks)):
            while submitted < len(chunks) and submitted - index < window:
                pending[submitted] = pool.submit(_run_reporting, fn, submitted, chunks[submitted])
                submitted += 1
            result = pending.pop(index).result()
            _ended(progress, tracker, index)
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if tracker is not None:
            tracker.stop()


def map_chunks(
    fn: Callable,
    chunks: Sequence,
    workers: int,
    progress: Callable[[float], None] | None = None,
    weights: Sequence[float] | None = None,
) -> list:
    """``[fn(c) for c in chunks]``, in order, on up to ``workers`` processes (see
    ``imap_chunks``: capped to the chunks and the cores; 1: in this process; ``weights``: the
    progress within chunks)."""
    return list(imap_chunks(fn, chunks, workers, progress, weights))


def map_all_chunks(
    fn: Callable,
    chunks: Sequence,
    workers: int,
    progress: Callable[[float], None] | None = None,
    weights: Sequence[float] | None = None,
) -> list:
    """``[fn(c) for c in chunks]``, in order, on up to ``workers`` processes, each chunk started
    as soon as a worker is free and ``progress(1)`` called as each one ends (in any order; with
    ``weights``, amounts as the chunks report them, ``imap_chunks``).

    ``map_chunks`` keeps at most ``4 * workers`` chunks ahead of the first unfinished one, so
    one long chunk at the front stalls the other workers; here nothing waits for it, and every
    result is held until the last (the caller's memory, as a list of all results needs).
    """
    workers = effective_workers(checks.integer("workers", workers, 1), len(chunks))
    tracker = _tracker(progress, weights, chunks)
    cluster = _CLUSTER[0]
    if cluster is not None:
        on_chunk = _on_cluster_progress(progress, tracker)
        return list(
            cluster.imap(partial(run_chunk, fn), chunks, 2 * workers, on_chunk, hold_all=True)
        )
    if workers == 1:
        return list(_imap(fn, chunks, 1, progress, tracker))
    from concurrent.futures import as_completed

    results: list = [None] * len(chunks)
    pool = process_pool(workers) if tracker is None else process_pool(workers, tracker)
    try:
        futures = {pool.submit(_run_reporting, fn, k, chunk): k for k, chunk in enumerate(chunks)}
        for future in as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            _ended(progress, tracker, k)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        if tracker is not None:
            tracker.stop()
    return results


def default_workers() -> int:
    """Both cores where there are two or more."""
    return max(1, min(2, os.cpu_count() or 1))
