"""Sizes that cannot run here are refused before any work; worker counts are capped.

Every refusal is one line on stderr and status 2, and must come at once: the sizes below would
take hours or terabytes if any work started first.
"""

import json
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from swarm_env.memory import check_fits, format_bytes
from swarm_env.run import workers
from swarm_env.run.cli import main


@pytest.mark.parametrize(
    "args",
    [
        ["topology", "--runs", "1000000000"],
        ["topology", "--rounds", "1000000000"],
        ["topology", "--n-agents", "100000"],
        ["evaluate", "--policy", "tumble", "--rounds", "1000000000"],
        ["two-agent", "--rounds", "1000000000"],
        ["bellman", "--cells", "1000000"],
    ],
)
def test_cli_refuses_what_cannot_fit_in_memory(args, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(args + ["--out", str(out)] + (["--no-progress"] if args[0] != "bellman" else []))
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "would need about" in err and "is available" in err and "TiB" in err
    assert not out.exists()  # refused before the output folder was even made


def test_check_fits_names_both_figures():
    with pytest.raises(ValueError, match=r"X would need about 2 GiB .* only 1 GiB is available"):
        check_fits(2 * 2**30, "X", available=2**30)
    check_fits(2**30, "X", available=2**30)  # exactly what is there: fine
    assert format_bytes(1536) == "1.5 KiB" and format_bytes(3 * 2**40) == "3 TiB"


def test_two_agent_memory_does_not_grow_with_runs():
    from baselines.experiments.two_agent import two_agent_memory

    assert two_agent_memory(10**9, 100) < 64 * 2**20  # chunks are folded in as they come
    assert two_agent_memory(10**6, 10**9) > 2**40  # but every round is held


def test_train_config_refuses_too_many_swarms():
    pytest.importorskip("stable_baselines3")
    from training.sb3.config_file import load_config
    from training.sb3.rules import ConfigError

    with pytest.raises(ConfigError, match=r"num_swarms: 100,000,000 swarms .* would need about"):
        load_config("training/configs/ppo.yaml", "sparse-n10", ["num_swarms=100000000"])
    cfg, _ = load_config("training/configs/ppo.yaml", "sparse-n10", [])
    assert cfg.num_swarms == 64


@pytest.mark.slow
def test_workers_are_capped_to_chunks_and_cores(tmp_path, monkeypatch):
    monkeypatch.setattr(workers, "usable_cores", lambda: 2)
    assert workers.effective_workers(100, 10) == 2
    assert workers.effective_workers(100, 1) == 1
    rc = main(
        [
            "topology",
            "--n-agents",
            "6",
            "--runs",
            "10",
            "--rounds",
            "20",
            "--groups",
            "complete",
            "--workers",
            "100",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    assert json.loads((tmp_path / "topology.json").read_text())["workers"] == 1  # one chunk


class _CountingPool(ThreadPoolExecutor):
    """A thread pool that counts the tasks submitted to it."""

    def __init__(self, *args, **kwargs):
        super().__init__(max_workers=2)
        self.submitted = 0

    def submit(self, fn, *args):
        self.submitted += 1
        return super().submit(fn, *args)


def test_map_chunks_keeps_a_bounded_number_of_chunks_in_flight(monkeypatch):
    pools = []

    def make(workers):
        pools.append(_CountingPool())
        return pools[-1]

    monkeypatch.setattr(workers, "usable_cores", lambda: 2)
    monkeypatch.setattr(workers, "process_pool", make)
    ahead = []  # chunks submitted but not yet handed to the caller, at each result
    for consumed, value in enumerate(workers.imap_chunks(lambda x: x * x, list(range(100)), 2), 1):
        ahead.append(pools[0].submitted - consumed)
        assert value == (consumed - 1) ** 2
    assert len(ahead) == 100 and max(ahead) < 4 * 2


_OTHERS = {"done": 0}
_OTHERS_DONE = threading.Condition()


def _square_after_others(x: int) -> int:
    """Chunk 0 returns only once the 29 others have (10 s at most, then it fails)."""
    with _OTHERS_DONE:
        if x == 0:
            assert _OTHERS_DONE.wait_for(lambda: _OTHERS["done"] == 29, timeout=10)
        else:
            _OTHERS["done"] += 1
            _OTHERS_DONE.notify_all()
    return x * x


def test_map_all_chunks_hands_out_every_chunk_while_a_long_one_runs(monkeypatch):
    """Chunk 0 ends last (it waits for every other chunk); map_chunks would stall behind it with
    its window, map_all_chunks runs all the others meanwhile and returns the results in order."""
    pools = []

    def make(workers):
        pools.append(_CountingPool())
        return pools[-1]

    monkeypatch.setattr(workers, "usable_cores", lambda: 2)
    monkeypatch.setattr(workers, "process_pool", make)
    _OTHERS["done"] = 0
    done = []
    out = workers.map_all_chunks(_square_after_others, list(range(30)), 2, done.append)
    assert out == [x * x for x in range(30)] and done == [1] * 30
    assert pools[0].submitted == 30
    assert workers.map_all_chunks(_square_after_others, [3, 4], 1) == [9, 16]  # in this process


def test_map_chunks_rejects_bad_workers_before_any_work():
    calls = []
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            workers.map_chunks(calls.append, [1, 2], bad)
    assert calls == []


@pytest.mark.parametrize("seconds", ["nan", "-1", "0", "inf", "-inf", "x", "1e308", "86401"])
def test_bench_seconds_must_be_positive_and_at_most_a_day(seconds, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--seconds", seconds])
    assert exc.value.code == 2
    assert "seconds in (0, 86400] (a day at most)" in capsys.readouterr().err


def test_bench_json_folder_refused_before_measuring(tmp_path, capsys):
    assert main(["bench", "--json", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert "is a folder" in captured.err and captured.out == ""  # no row was measured


def test_bench_json_unwritable_at_the_end_is_one_line(tmp_path, monkeypatch, capsys):
    row = {
        "component": "core",
        "n_agents": 10,
        "batch": 1,
        "workers": 1,
        "agent_steps_per_s": 1.0,
        "env_steps_per_s": 0.1,
    }

    def fake_bench(workers, seconds, report):
        report(row)
        return [row]

    def denied(path, data):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr("swarm_env.run.bench.run_bench", fake_bench)
    monkeypatch.setattr("swarm_env.run.bench_command.write_json", denied)
    assert main(["bench", "--json", str(tmp_path / "b.json")]) == 1
    captured = capsys.readouterr()
    assert len(captured.err.strip().splitlines()) == 1
    assert "Permission denied" in captured.err and "rows are printed above" in captured.err
    assert "core" in captured.out
