"""Chunks as Ray tasks on a running cluster: the other place ``swarm_env.run.workers`` maps to.

``--address HOST:PORT`` (or ``auto``) on an experiment command makes every chunk a Ray task
instead of a job for a local process (``workers.on_cluster``). Ray is imported only when the
first chunk is sent (``Cluster.connect``), so a run without ``--address`` never loads it.

What a chunk's task does
    ``fn(chunk)`` on one CPU of some node: the function and the chunk are pickled and shipped
    (a chunk carries its seeds, its options and its policy, a numpy policy for trained models;
    no torch on the workers unless the policy needs it). Every node must have this project
    installed, as the driver has (the functions are pickled by reference to their modules).

Order, bound, progress
    Results come back in chunk order; at most ``window`` tasks are in flight or finished but not
    yet handed back (``4 x`` the cluster's CPUs for the ordered map, like the local pool's
    ``4 x workers``); ``progress(1)`` is called as each task finishes.

Failures
    A task whose worker process or node dies is retried by Ray up to ``MAX_RETRIES`` times (a
    chunk draws from its own seeds, so a retry computes the same result). A chunk that still
    fails, or whose function raises, ends the map with ``ClusterError`` naming the chunk, and
    the tasks still in flight are cancelled: a result never misses a chunk silently. Ctrl-C
    (``KeyboardInterrupt``) cancels them the same way.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import socket
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

__all__ = ["MAX_RETRIES", "Cluster", "ClusterError", "check_address"]

MAX_RETRIES = 3
"""How often Ray reruns a chunk whose worker died (a process killed, a node lost)."""

WAIT_S = 0.25
"""The longest a cluster map waits for a task before it looks whether Ctrl-C was pressed."""


@contextlib.contextmanager
def _sigint_to(flags: list):
    """While inside, SIGINT appends to ``flags`` instead of raising (main thread only; elsewhere
    nothing changes, as Python only lets the main thread set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: flags.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class ClusterError(Exception):
    """The cluster could not be joined, or a chunk failed there; the message is one line."""


def check_address(address: str, timeout: float = 5.0) -> None:
    """ValueError unless ``address`` is ``auto`` or ``HOST:PORT`` with something listening there.

    ``auto`` is Ray's: the cluster this machine's ``ray start`` joined, or ``RAY_ADDRESS``;
    whether there is one shows when the run connects.
    """
    if address == "auto":
        return
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address {address!r}: expected HOST:PORT of a Ray head node or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ValueError(
            f"--address {address}: no Ray cluster reachable there ({err.strerror or err}); "
            "start one with `ray start --head` and pass the address it prints"
        ) from None


def _loopback(address: str) -> bool:
    host = address.rpartition(":")[0]
    try:
        return socket.gethostbyname(host).startswith("127.")
    except OSError:
        return False


def _run_chunk(fn: Callable, chunk):
    """The task: one chunk (a module-level function, so workers import it by name)."""
    return fn(chunk)


def _reason(err: BaseException) -> str:
    """One line of why a task failed: the chunk's own exception, or Ray's (a worker lost)."""
    cause = getattr(err, "cause", None)  # RayTaskError: the exception the function raised
    if isinstance(cause, BaseException):
        err = cause
    text = str(err).strip().splitlines()
    first = next((line.strip() for line in text if line.strip()), "")
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


class Cluster:
    """A Ray cluster the chunks run on, joined on first use (``connect``)."""

    def __init__(self, address: str):
        self.address = address
        # Ray's module and the remote task once joined (Ray ships no types: what it gives is Any).
        self._ray: Any = None
        self._task: Any = None
        self._cpus = 1
        self._nodes = 0

    def connect(self) -> None:
        """Join the cluster (once); ``ClusterError`` if that fails."""
        if self._ray is not None:
            return
        import logging

        try:
            import ray
        except ImportError:
            from swarm_env.install import extra_hint

            raise ClusterError(
                f"--address needs Ray on this machine and the cluster's: {extra_hint('rllib')}"
            ) from None
        # A head given by a loopback address runs on this machine, registered under its
        # reachable IP (``ray start`` replaces 127.0.0.1 by it): the driver must join that node.
        local = {}
        if _loopback(self.address):
            from ray._private.services import resolve_ip_for_localhost

            local["_node_ip_address"] = resolve_ip_for_localhost("127.0.0.1")
        try:
            ray.init(
                address=self.address,
                logging_level=logging.ERROR,
                log_to_driver=False,
                configure_logging=False,
                **local,
            )
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise ClusterError(
                f"--address {self.address}: cannot join the cluster ({err})"
            ) from None
        self._ray = ray
        self._task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(
            _run_chunk
        )
        resources = ray.cluster_resources()
        self._cpus = max(1, int(resources.get("CPU", 1)))
        self._nodes = sum(1 for node in ray.nodes() if node.get("Alive"))

    def cpus(self) -> int:
        """The cluster's CPUs (joining it if need be): how many chunks run at a time."""
        self.connect()
        return self._cpus

    def describe(self) -> dict:
        """Where a run ran, for its manifest: the address, Ray's version, nodes and CPUs."""
        if self._ray is None:
            return {"ray": self.address}
        return {
            "ray": self.address,
            "ray_version": self._ray.__version__,
            "nodes": self._nodes,
            "cpus": self._cpus,
        }

    def close(self) -> None:
        """Leave the cluster (the driver's tasks end with it)."""
        if self._ray is not None:
            self._ray.shutdown()
            self._ray = self._task = None

    def imap(
        self, fn: Callable, chunks: Sequence, window: int, progress=None, hold_all: bool = False
    ) -> Iterator:
        """``fn(c) for c in chunks`` as tasks, yielded in order; at most ``window`` tasks in
        flight (``hold_all``: not counting the finished ones, all of which are then held).

        Ctrl-C is caught by a handler that only records it, checked after every wait of at most
        ``WAIT_S``: a SIGINT that arrived inside Ray's wait did not always raise
        ``KeyboardInterrupt`` there (on a loaded machine the run went on to its end). The
        handler is in place only while the map waits: while the caller works on a yielded
        result, Ctrl-C raises there at once, as it would without a cluster."""
        self.connect()
        ray = self._ray
        pending: dict = {}  # task ref -> chunk index
        results: dict[int, object] = {}
        submitted = 0
        interrupted: list = []
        try:
            for index in range(len(chunks)):
                with _sigint_to(interrupted):  # not around the yield: the caller's own Ctrl-C
                    while index not in results and not interrupted:
                        held = len(pending) + (0 if hold_all else len(results))
                        while submitted < len(chunks) and held < window:
                            pending[self._task.remote(fn, chunks[submitted])] = submitted
                            submitted += 1
                            held += 1
                        ready, _ = ray.wait(list(pending), num_returns=1, timeout=WAIT_S)
                        for ref in ready:
                            k = pending.pop(ref)
                            results[k] = self._get(ref, k, len(chunks), fn)
                            if progress:
                                progress(1)
                if interrupted:
                    raise KeyboardInterrupt
                yield results.pop(index)
        finally:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - a task that ended meanwhile
                    pass

    def _get(self, ref, index: int, total: int, fn: Callable):
        try:
            return self._ray.get(ref)
        except self._ray.exceptions.RayError as err:
            if isinstance(fn, functools.partial) and fn.args:  # partial(run_chunk, f): name f
                fn = fn.args[0]
            what = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', fn)}"
            raise ClusterError(
                f"chunk {index + 1} of {total} ({what}) failed on the cluster at {self.address} "
                f"(retried up to {MAX_RETRIES} times if its worker died): {_reason(err)}"
            ) from None
