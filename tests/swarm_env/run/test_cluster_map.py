"""The cluster side of the worker layer without a cluster: ``--address`` is checked before any
work, a run without it says in its manifest that it ran here, and ``Cluster.imap`` (on a
stand-in for Ray that finishes tasks out of order) keeps the order, the bound, the progress and
the one-line failure. The real cluster is tests/cluster's (the rllib venv)."""

import json

import pytest

from swarm_env.run import workers
from swarm_env.run.cli import main
from swarm_env.run.cluster import Cluster, ClusterError, check_address


@pytest.mark.parametrize("address", ["", "nohost", "host:", ":6379", "host:port", "nan"])
def test_a_malformed_address_is_refused_before_any_work(address, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["topology", "--address", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected HOST:PORT of a Ray head node or auto" in err[0]
    assert not out.exists()


def test_auto_is_left_to_ray():
    check_address("auto")  # no error: Ray finds the cluster when the run connects


def test_a_local_run_says_so_in_its_manifest(tmp_path):
    """(That it imports no Ray is checked in a fresh process, in tests/cluster.)"""
    args = ["topology", "--runs", "4", "--rounds", "3", "--groups", "sparse", "--no-progress"]
    assert main([*args, "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "manifest.json").read_text())["where"] == "local"
    with workers.on_cluster(None):  # no address: nothing changes
        assert workers.where() == "local" and workers.local_workers(1) == 1


class _Ref:
    def __init__(self, value):
        self.value = value


class _FakeRay:
    """What ``Cluster.imap`` uses of Ray: tasks finish one per ``wait``, newest first (or oldest
    first with ``newest_first`` False)."""

    class exceptions:
        class RayError(Exception):
            pass

    def __init__(self):
        self.in_flight: list[_Ref] = []
        self.cancelled: list[_Ref] = []
        self.most = 0
        self.newest_first = True

    def remote(self, fn, chunk):
        try:
            ref = _Ref(fn(chunk))
        except Exception as err:  # what ray.get raises for a task that raised
            failure = self.exceptions.RayError("task failed")
            failure.cause = err
            ref = _Ref(failure)
        self.in_flight.append(ref)
        self.most = max(self.most, len(self.in_flight))
        return ref

    def wait(self, refs, num_returns, timeout=None):
        ref = refs[-1] if self.newest_first else refs[0]
        self.in_flight.remove(ref)
        return [ref], []

    def get(self, ref):
        if isinstance(ref.value, Exception):
            raise ref.value
        return ref.value

    def cancel(self, ref, force):
        self.cancelled.append(ref)


def _cluster() -> tuple[Cluster, _FakeRay]:
    cluster, fake = Cluster("10.0.0.1:6379"), _FakeRay()
    cluster._ray, cluster._task = fake, fake  # joined: connect() returns at once
    return cluster, fake


def test_cluster_imap_yields_in_order_within_its_window():
    cluster, fake = _cluster()
    done = []
    out = list(cluster.imap(lambda x: x * x, list(range(50)), 8, done.append))
    assert out == [x * x for x in range(50)] and done == [1] * 50
    assert fake.most <= 8 and fake.cancelled == []


def test_a_failed_chunk_is_named_and_the_rest_cancelled():
    cluster, fake = _cluster()

    def fail_on_three(x):
        if x == 3:
            raise ZeroDivisionError("three\nand more lines")
        return x

    with pytest.raises(ClusterError) as err:
        list(cluster.imap(fail_on_three, list(range(20)), 6))
    assert str(err.value).startswith("chunk 4 of 20 (")
    assert str(err.value).endswith("ZeroDivisionError: three") and "\n" not in str(err.value)
    assert fake.cancelled  # the tasks still in flight were cancelled


def test_leaving_the_map_early_cancels_what_is_in_flight():
    """Ctrl-C (or any exception in the caller) while results come: the tasks sent are cancelled."""
    cluster, fake = _cluster()
    fake.newest_first = False
    results = cluster.imap(lambda x: x, list(range(20)), 6)
    assert next(results) == 0
    with pytest.raises(KeyboardInterrupt):
        results.throw(KeyboardInterrupt)
    assert len(fake.cancelled) == len(fake.in_flight) > 0


def test_a_chunk_failing_on_the_cluster_ends_the_command_in_one_line(tmp_path, monkeypatch, capsys):
    """``main`` with ``--address``: the chunk's failure is one line, status 1, nothing written."""
    import contextlib

    cluster, fake = _cluster()
    cluster._cpus = 2
    sent = []

    def fail_third(fn, chunk):
        sent.append(chunk)
        if len(sent) == 3:
            raise MemoryError("the node ran out")
        return fn(chunk)

    def send(fn, chunk):  # the third chunk sent fails on its node
        return _FakeRay.remote(fake, lambda c: fail_third(fn, c), chunk)

    fake.remote = send

    @contextlib.contextmanager
    def on_this_cluster(address):
        workers._CLUSTER[0] = cluster
        try:
            yield
        finally:
            workers._CLUSTER[0] = None

    monkeypatch.setattr(workers, "on_cluster", on_this_cluster)
    out = tmp_path / "o"
    args = ["topology", "--runs", "100", "--rounds", "3", "--no-progress", "--address", "auto"]
    assert main([*args, "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "chunk 3 of 10 (baselines.experiments.study.simulate_chunk)" in err[0]
    assert "MemoryError: the node ran out" in err[0]
    assert err[0].endswith(
        "nothing of this run was written; " + f"{out} still holds no earlier run"
    )
    assert not (out / "manifest.json").exists() and not (out / "topology.json").exists()


def test_ctrl_c_inside_a_wait_is_recorded_and_raised_after_it():
    """Ray's wait could swallow a SIGINT: the map's handler records it, the map raises it."""
    import os
    import signal

    cluster, fake = _cluster()
    waits, handlers = [], []
    plain_wait = fake.wait

    def wait(refs, num_returns, timeout=None):
        waits.append(1)
        handlers.append(signal.getsignal(signal.SIGINT))
        if len(waits) == 3:
            os.kill(os.getpid(), signal.SIGINT)  # handled at once, on this (the main) thread
        return plain_wait(refs, num_returns, timeout)

    fake.wait = wait
    fake.newest_first = False  # chunk k is ready after wait k + 1
    before = signal.getsignal(signal.SIGINT)
    results = cluster.imap(lambda x: x, list(range(20)), 6)
    assert next(results) == 0
    # Between two results the caller's own handler is back: its Ctrl-C raises where it works.
    assert signal.getsignal(signal.SIGINT) is before and handlers[0] is not before
    with pytest.raises(KeyboardInterrupt):
        list(results)
    assert len(waits) == 3  # raised after the wait it arrived in, not at the end of the run
    assert fake.cancelled and signal.getsignal(signal.SIGINT) is before
