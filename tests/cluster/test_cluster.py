"""The experiments on a real Ray cluster (``--address``), in the rllib extra's venv (``.ci/run``
runs this folder there; without Ray it is skipped).

The module starts its own one-node cluster (``ray start --head`` on free ports, its own temp
folder, two CPUs) and stops it by its process group, never touching other Ray processes. Runs on
it must give the local run's files, byte for byte (the JSON apart from its timings, the manifest
apart from where the chunks ran); a worker killed mid-run is retried; a chunk that keeps failing
ends the run with a one-line error naming it; Ctrl-C cancels and writes nothing; a refused size
and a run without ``--address`` never import Ray."""

import csv
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[2]
MAIN = "import sys; from swarm_env.run.cli import main; sys.exit(main(sys.argv[1:]))"
TOPOLOGY = ("topology", "--runs", "100", "--rounds", "40", "--no-progress")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def address():
    """``127.0.0.1:PORT`` of a two-CPU head started here; its processes end with the module."""
    ray = Path(sys.executable).with_name("ray")
    temp = tempfile.mkdtemp(prefix="swc", dir="/tmp")  # short: Ray's socket paths must fit
    port = _free_port()
    args = [
        str(ray),
        "start",
        "--head",
        "--node-ip-address",
        "127.0.0.1",
        "--port",
        str(port),
        "--num-cpus",
        "2",
        "--include-dashboard=false",
        "--disable-usage-stats",
        "--temp-dir",
        temp,
        "--ray-client-server-port",
        str(_free_port()),
        "--dashboard-port",
        str(_free_port()),
        "--dashboard-agent-listen-port",
        str(_free_port()),
    ]
    # A session of its own: every process of this cluster is in the process group it leads.
    head = subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    output = head.communicate(timeout=120)[0]
    try:
        assert head.returncode == 0, output
        yield f"127.0.0.1:{port}"
    finally:
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(head.pid, sig)
            except ProcessLookupError:
                break
            time.sleep(2)
        shutil.rmtree(temp, ignore_errors=True)


def _swarm_env(*args, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", MAIN, *args], capture_output=True, text=True, cwd=ROOT, **kwargs
    )


def _without_timings(value):
    """A JSON value without the keys that hold wall-clock times or the command line."""
    if isinstance(value, dict):
        timings = ("seconds", "chunk_seconds", "cell_seconds", "command")
        return {k: _without_timings(v) for k, v in value.items() if k not in timings}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _csv_without_timings(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    keep = [k for k, name in enumerate(rows[0]) if name != "seconds"]
    return [[row[k] for k in keep] for row in rows]


def _page_without_timings(path: Path) -> list[str]:
    head = path.read_text().split("\n## Time\n")[0]
    return [line for line in head.splitlines() if not line.startswith("`swarm-env ")]


def _same_run(local: Path, cluster: Path, address: str) -> None:
    """The two folders hold the same files, equal but for timings and the manifest's where."""
    names = sorted(p.name for p in local.iterdir() if not p.name.startswith("."))
    assert names == sorted(p.name for p in cluster.iterdir() if not p.name.startswith("."))
    for name in names:
        a, b = local / name, cluster / name
        if name == "manifest.json":
            ma, mb = json.loads(a.read_text()), json.loads(b.read_text())
            assert ma["where"] == "local"
            assert mb["where"]["ray"] == address and mb["where"]["cpus"] == 2
            assert set(ma["files"]) == set(mb["files"])
        elif name.endswith(".json"):
            assert _without_timings(json.loads(a.read_text())) == _without_timings(
                json.loads(b.read_text())
            ), name
        elif name.endswith(".csv"):
            assert _csv_without_timings(a) == _csv_without_timings(b), name
        elif name.endswith(".md"):  # the leaderboard's page: all but its command and its times
            assert _page_without_timings(a) == _page_without_timings(b), name
        else:
            assert a.read_bytes() == b.read_bytes(), name


@pytest.mark.parametrize(
    "command",
    [
        TOPOLOGY,
        (
            "evaluate",
            "--policy",
            "sparse-n10",
            "--topology",
            "sparse,medium",
            "--runs",
            "60",
            "--rounds",
            "30",
            "--no-progress",
        ),
        (
            "leaderboard",
            "--n-agents",
            "10",
            "--groups",
            "sparse",
            "--runs",
            "8",
            "--rounds",
            "30",
            "--policies",
            "random,centroid,sparse-n10",
            "--no-progress",
        ),
    ],
    ids=["topology", "evaluate", "leaderboard"],
)
def test_a_run_on_the_cluster_equals_the_local_run_file_for_file(address, tmp_path, command):
    local = _swarm_env(*command, "--workers", "2", "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr
    remote = _swarm_env(*command, "--address", address, "--out", str(tmp_path / "cluster"))
    assert remote.returncode == 0, remote.stderr
    _same_run(tmp_path / "local", tmp_path / "cluster", address)


def _imports_ray(*args) -> tuple[int, bool]:
    """The exit status of ``main(args)`` in a fresh process, and whether Ray got imported."""
    code = (
        "import sys; from swarm_env.run.cli import main; rc = main(sys.argv[1:]); "
        "print('ray' in sys.modules); sys.exit(rc)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT
    )
    return proc.returncode, proc.stdout.strip().splitlines()[-1] == "True"


def test_a_local_run_never_imports_ray(tmp_path):
    assert _imports_ray(*TOPOLOGY, "--out", str(tmp_path / "o")) == (0, False)


def test_a_refused_size_sends_nothing_to_the_cluster(address, tmp_path):
    """The memory check refuses before the cluster is joined: Ray is not even imported."""
    args = ("topology", "--rounds", "1000000000", "--address", address, "--out", str(tmp_path))
    assert _imports_ray(*args) == (2, False)
    proc = _swarm_env(*args)
    assert "would need about" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_an_address_with_nothing_there_is_a_one_line_error(tmp_path):
    proc = _swarm_env(
        *TOPOLOGY, "--address", f"127.0.0.1:{_free_port()}", "--out", str(tmp_path / "o")
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no Ray cluster reachable" in lines[0]
    assert not (tmp_path / "o").exists()


def test_ctrl_c_cancels_the_tasks_and_writes_nothing(address, tmp_path):
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            MAIN,
            "topology",
            "--runs",
            "2000",
            "--rounds",
            "3000",
            "--address",
            address,
            "--out",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Interrupt once the bar counts a finished chunk: the run's tasks are on the cluster then.
    seen = ""
    while not re.search(r"\b[1-9][0-9]*/[0-9]+ \[", seen):
        char = proc.stderr.read(1)
        assert char, f"the run ended before any progress: {seen}"
        seen += char
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted; nothing of this run was written" in err
    assert not (out / "manifest.json").exists() and not (out / "topology.json").exists()
    # The cluster runs the next command into the same folder as if nothing had happened.
    again = _swarm_env(*TOPOLOGY, "--address", address, "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert (out / "topology.json").exists()


@pytest.fixture
def joined(address):
    """This process runs its maps on the cluster (``on_cluster``) for the test."""
    from swarm_env.run.workers import on_cluster

    with on_cluster(address):
        yield address


def test_a_killed_worker_is_retried_and_the_result_is_whole(joined, tmp_path):
    from swarm_env.run.workers import map_chunks

    marker = tmp_path / "killed"

    def square_but_die_once(chunk: int) -> int:  # pickled by value: a local function
        if chunk == 3 and not marker.exists():
            marker.touch()
            os.kill(os.getpid(), signal.SIGKILL)  # the worker process dies mid-task
        return chunk * chunk

    assert map_chunks(square_but_die_once, list(range(8)), 2) == [c * c for c in range(8)]
    assert marker.exists()  # the chunk did kill its worker once


def test_a_chunk_that_keeps_failing_is_named_in_one_line(joined):
    from swarm_env.run.cluster import MAX_RETRIES, ClusterError
    from swarm_env.run.workers import map_all_chunks, map_chunks

    def die_on_five(chunk: int) -> int:
        if chunk == 5:
            os.kill(os.getpid(), signal.SIGKILL)
        return chunk

    with pytest.raises(ClusterError) as err:
        map_chunks(die_on_five, list(range(7)), 2)
    message = str(err.value)
    assert "\n" not in message
    assert "chunk 6 of 7" in message and f"retried up to {MAX_RETRIES} times" in message
    assert "WorkerCrashedError" in message

    def raise_on_two(chunk: int) -> int:
        if chunk == 2:
            raise ArithmeticError("chunk two is bad")
        return chunk

    with pytest.raises(ClusterError, match=r"chunk 3 of 4 .*ArithmeticError: chunk two is bad"):
        map_all_chunks(raise_on_two, list(range(4)), 2)


def test_a_trained_model_runs_on_the_workers_without_torch(joined):
    """The shipped model travels as its numpy policy: the workers never import torch."""
    from baselines.experiments.study import simulate_chunk, study_chunks
    from baselines.experiments.study_config import StudyConfig
    from baselines.policies import load_policy
    from swarm_env.run.workers import map_chunks

    def simulate_without_torch(chunk):
        result = simulate_chunk(chunk)
        return result["runs"]["final_diameter"].tolist(), "torch" in sys.modules

    config = StudyConfig(n_agents=10, runs=60, rounds=20, groups=("sparse",), seed=5)
    chunks = study_chunks(config, load_policy("sparse-n10"))
    remote = map_chunks(simulate_without_torch, chunks, 2)
    assert [torch for _, torch in remote] == [False] * len(chunks)
    local = [simulate_chunk(c)["runs"]["final_diameter"].tolist() for c in chunks]
    assert [d for d, _ in remote] == local
