"""``swarm-env bench --backend``: the rows of the numba and torch cores, the one-line errors, the
entry-point-free ``python -m swarm_env.run.bench_command``, the VMAS comparison's missing-VMAS
line, and (slow) ``.ci/gpu-check --device cpu`` end to end at tiny sizes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_env.run import bench_backends
from swarm_env.run.cli import main

ROOT = Path(__file__).resolve().parents[3]
ROW_KEYS = {
    "component",
    "backend",
    "device",
    "dtype",
    "num_envs",
    "n_agents",
    "batch",
    "workers",
    "threads",
    "steps",
    "seconds",
    "agent_steps_per_s",
    "env_steps_per_s",
}


def test_a_numba_row():
    row = bench_backends.bench_backend_core("numba", 3, 6, seconds=0.01)
    assert set(row) == ROW_KEYS
    assert (row["component"], row["backend"], row["device"], row["dtype"]) == (
        "core",
        "numba",
        "cpu",
        "float64",
    )
    assert row["num_envs"] == row["batch"] == 3 and row["n_agents"] == 6
    assert row["steps"] >= 2 and row["agent_steps_per_s"] > 0


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_torch_rows_on_the_cpu(dtype):
    pytest.importorskip("torch")
    row = bench_backends.bench_backend_core("torch", 4, 10, "cpu", dtype, seconds=0.01)
    assert set(row) == ROW_KEYS
    assert (row["backend"], row["device"], row["dtype"], row["threads"]) == (
        "torch",
        "cpu",
        dtype,
        1,
    )


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--backend", "numba", "--dtype", "float32"], "float64 only"),
        (["--backend", "numba", "--device", "cuda"], "runs on the CPU"),
        (["--num-envs", "65537"], "[1, 65,536]"),
        (["--n-agents", "1001"], "[2, 1,000]"),
        (["--num-envs", "65536", "--n-agents", "60"], "pair values"),
        (["--backend", "numba", "--large"], "does not combine"),
        (["--num-envs", "4", "--training"], "does not combine"),
        (["--num-envs", "4", "--workers", "2"], "--workers does not apply"),
    ],
)
def test_bad_settings_are_one_line_errors(argv, words, capsys):
    assert main(["bench", *argv, "--seconds", "0.01"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert words in captured.err and captured.err.count("\n") == 1, captured.err


def test_cuda_without_a_gpu_is_a_one_line_error(capsys):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is here")
    assert main(["bench", "--backend", "torch", "--device", "cuda", "--seconds", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "sees no CUDA device" in err and err.count("\n") == 1


def test_torch_missing_names_the_train_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch raises ImportError
    assert main(["bench", "--backend", "torch", "--seconds", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "needs torch (the train extra)" in err and "swarm-env[train]" in err
    assert err.count("\n") == 1


def test_the_command_writes_its_rows(tmp_path, capsys):
    pytest.importorskip("torch")
    path = tmp_path / "rows.json"
    argv = ["bench", "--backend", "numba", "torch", "--num-envs", "2", "3", "--n-agents", "6"]
    argv += ["--dtype", "float64", "float32", "--seconds", "0.01", "--json", str(path)]
    assert main(argv) == 0
    rows = json.loads(path.read_text())
    # B after B; float64 numba and torch alternating, then float32 on torch only.
    got = [(r["num_envs"], r["backend"], r["dtype"]) for r in rows]
    assert got == [
        (2, "numba", "float64"),
        (2, "torch", "float64"),
        (2, "torch", "float32"),
        (3, "numba", "float64"),
        (3, "torch", "float64"),
        (3, "torch", "float32"),
    ]
    assert all(set(r) == ROW_KEYS and r["n_agents"] == 6 for r in rows)
    assert "wrote" in capsys.readouterr().out


@pytest.mark.slow
def test_the_module_runs_without_entry_points(tmp_path):
    path = tmp_path / "rows.json"
    argv = ["--num-envs", "2", "--seconds", "0.01", "--json", str(path)]
    run = subprocess.run(
        [sys.executable, "-m", "swarm_env.run.bench_command", *argv],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    assert json.loads(path.read_text())[0]["backend"] == "numba"
    bad = subprocess.run(
        [sys.executable, "-m", "swarm_env.run.bench_command", "--num-envs", "70000"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr


def test_the_vmas_comparison_without_vmas_says_how_to_install_it(monkeypatch, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "bench_vs_vmas", ROOT / "examples/bench_vs_vmas.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setitem(sys.modules, "vmas", None)
    assert module.main([]) == 2
    assert capsys.readouterr().err == module.VMAS_MISSING + "\n"
    assert "pip install vmas" in module.VMAS_MISSING


@pytest.mark.slow
def test_gpu_check_runs_end_to_end_on_the_cpu(tmp_path):
    """Slow (a subprocess, the parity tests on the CPU, the bench): ``.ci/gpu-check --device
    cpu`` at tiny sizes, with this interpreter."""
    pytest.importorskip("torch")
    if not (ROOT / ".ci/gpu-check").exists():
        pytest.skip("no .ci/gpu-check here (an sdist leaves .ci out)")
    env = dict(
        os.environ,
        GPU_CHECK_PYTHON=sys.executable,
        GPU_CHECK_SIZES="3",
        GPU_CHECK_SECONDS="0.01",
        GPU_CHECK_VMAS_SIZES="1",
        OUT=str(tmp_path / "out"),
    )
    run = subprocess.run(
        ["bash", str(ROOT / ".ci/gpu-check"), "--device", "cpu"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    out = tmp_path / "out"
    info = json.loads((out / "environment.json").read_text())
    assert info["device"] == "cpu" and info["torch"]
    rows = json.loads((out / "bench.json").read_text())
    assert [(r["backend"], r["dtype"]) for r in rows] == [
        ("numba", "float64"),
        ("torch", "float64"),
        ("torch", "float32"),
    ]
    assert (out / "parity.xml").exists()
    assert "gpu-check: passed" in (out / "gpu-check.log").read_text()


def test_the_json_path_is_checked_before_anything_is_measured(tmp_path, capsys):
    assert main(["bench", "--num-envs", "2", "--seconds", "0.01", "--json", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1


def test_the_plan_alternates_backends_and_keeps_numba_on_the_cpu():
    plan = bench_backends.plan_backend_bench(
        ["numba", "torch"], [4, 2], 10, "cuda", ["float64", "float32"]
    )
    assert plan == [
        ("numba", 4, "float64", "cpu"),
        ("torch", 4, "float64", "cuda"),
        ("torch", 4, "float32", "cuda"),
        ("numba", 2, "float64", "cpu"),
        ("torch", 2, "float64", "cuda"),
        ("torch", 2, "float32", "cuda"),
    ]
    with pytest.raises(ValueError, match="float64 only"):
        bench_backends.plan_backend_bench(["numba"], [4], 10, "cpu", ["float32"])


def test_torchrl_missing_names_the_recipes_extra(monkeypatch, capsys):
    pytest.importorskip("torch")
    monkeypatch.setitem(sys.modules, "torchrl", None)  # import torchrl raises ImportError
    assert main(["bench", "--torchrl", "--num-envs", "2", "--seconds", "0.01"]) == 2
    err = capsys.readouterr().err
    assert "needs TorchRL (the recipes extra)" in err and "swarm-env[recipes]" in err
    assert err.count("\n") == 1
