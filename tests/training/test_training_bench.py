"""``swarm-env bench --training``: the PPO training throughput of the shipped settings, the
suite of the training layer (``training.bench``) found through ``swarm_env.bench_suites``."""

import json

import pytest

from swarm_env.run.cli import main

ROW_FIELDS = {"component", "setting", "agent_steps_per_s", "steps", "seconds"}


def _fake_suite(seconds, report):
    rows = [
        {
            "component": "train",
            "setting": "sparse-n10",
            "agent_steps_per_s": 60_000.0,
            "steps": 1000,
            "seconds": seconds,
        },
        {
            "component": "train",
            "setting": "any-n-ppo",
            "agent_steps_per_s": 18_000.0,
            "steps": 1000,
            "seconds": seconds,
        },
    ]
    for row in rows:
        report(row)
    return rows


def test_bench_training_prints_the_ratio_and_writes_the_rows(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("swarm_env.run.bench.bench_suite", lambda name: _fake_suite)
    out = tmp_path / "t.json"
    assert main(["bench", "--training", "--seconds", "0.5", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "any-n-ppo / sparse-n10: 0.30" in printed and "sparse-n10" in printed
    assert [row["setting"] for row in json.loads(out.read_text())] == ["sparse-n10", "any-n-ppo"]


def test_bench_training_without_the_suite_is_one_line_naming_the_extra(monkeypatch, capsys):
    monkeypatch.setattr("swarm_env.run.bench.bench_suite", lambda name: None)
    assert main(["bench", "--training"]) == 2
    captured = capsys.readouterr()
    assert len(captured.err.strip().splitlines()) == 1 and captured.out == ""
    assert "train extra" in captured.err and 'pip install "swarm-env[train]"' in captured.err


def test_bench_training_and_large_together_are_refused(capsys):
    assert main(["bench", "--training", "--large"]) == 2
    assert "one of --large and --training" in capsys.readouterr().err


def test_the_train_suite_is_the_training_layers_entry_point():
    from swarm_env.run.bench import bench_suite
    from training.bench import run_training_bench  # imports no torch until it runs

    assert bench_suite("train") is run_training_bench
    assert bench_suite("no-such-suite") is None


@pytest.mark.slow
def test_the_training_suite_at_a_tiny_size_gives_a_row_per_setting():
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")
    from training.bench import SETTINGS, run_training_bench

    seen = []
    tiny = (
        "num_swarms=1",
        "hyperparams.n_steps=8",
        "hyperparams.batch_size=16",
        "hyperparams.n_epochs=1",
    )
    rows = run_training_bench(seconds=0.01, report=seen.append, overrides=tiny)
    assert rows == seen and [row["setting"] for row in rows] == list(SETTINGS)
    assert SETTINGS == ("sparse-n10", "any-n-ppo")
    for row in rows:
        assert set(row) == ROW_FIELDS and row["component"] == "train"
        assert row["steps"] > 0 and row["seconds"] > 0 and row["agent_steps_per_s"] > 0
    # One rollout at least: 1 swarm of 10 agents x 8 steps; 1 swarm of each of 6..32 x 8.
    assert rows[0]["steps"] % 80 == 0 and rows[1]["steps"] % (88 * 8) == 0


def test_policy_bench_rows_time_the_shipped_models_without_torch(monkeypatch):
    """``swarm-env bench --policies`` (``training.bench.run_policy_bench``): one short row per
    model, size and forward."""
    import training.bench as bench

    monkeypatch.setattr(bench, "POLICY_SIZES", (10, 30))
    rows = bench.run_policy_bench(seconds=0.01, runs=2)
    assert [(r["model"], r["forward"], r["n_agents"]) for r in rows] == [
        ("sparse-n10", "blas", 10),
        ("sparse-n10", "fixed", 10),
        ("any-n", "blas", 10),
        ("any-n", "fixed", 10),
        ("any-n", "blas", 30),
        ("any-n", "fixed", 30),
    ]
    assert all(r["agent_steps_per_s"] > 0 and 0 < r["policy_share"] <= 1 for r in rows)
