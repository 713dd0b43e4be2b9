"""The fixed-order forward (``training.policy.fixed_forward``, ``ModelPolicy(forward="fixed")``):
the same bits as plain float32 arithmetic op by op, no FMA in its machine code, outputs of a
row independent of the batch, and pinned evaluations of the shipped models."""

import math

import numpy as np
import pytest
from numba import njit

from baselines.experiments.study import simulate_chunk, study_chunks
from baselines.experiments.study_config import StudyConfig
from training.policy import fixed_forward as ff
from training.policy.model_policy import ModelPolicy, run_features

F = np.float32


def _plain_dense(x, w, b, act):
    """``_dense`` in interpreted numpy float32 scalars: each ``*`` and ``+`` rounded on its own,
    in the kernel's order (the bias, then input by input)."""
    out = []
    for row in x:
        acc = [F(v) for v in b]
        for i, v in enumerate(row):
            for o in range(len(acc)):
                acc[o] = F(acc[o] + F(F(v) * F(w[i, o])))
        if act == 1:
            acc = [ff._tanh32.py_func(a) for a in acc]
        out.append(acc)
    return np.array(out, dtype=np.float32)


def test_dense_kernel_matches_plain_float32_arithmetic_bit_for_bit():
    rng = np.random.default_rng(3)
    steps = ff.dense_layers([(rng.normal(size=(9, 5)), rng.normal(size=9)), "Tanh"])
    w, b, act, _ = steps[0]
    x = rng.normal(size=(6, 5)).astype(np.float32) * 2
    ours = ff.fixed_forward(steps, x)
    with np.errstate(over="ignore"):
        plain = _plain_dense(x, w, b, act)
    assert ours.dtype == np.float32 and np.array_equal(ours.view(np.uint32), plain.view(np.uint32))


def test_tanh_is_accurate_and_matches_its_python_source():
    x = np.concatenate([np.linspace(-12, 12, 4001), [0.0, -0.0, 0.625, -0.625, 9.0, 30.0]])
    x = x.astype(np.float32)
    ours = ff.fixed_tanh(x)
    exact = np.array([math.tanh(float(v)) for v in x])
    ulp = np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)
    assert (np.abs(ours - exact) <= 2 * ulp).all()
    plain = np.array([ff._tanh32.py_func(v) for v in x[::37]], dtype=np.float32)
    assert np.array_equal(ours[::37].view(np.uint32), plain.view(np.uint32))


def test_dense_kernel_has_no_fused_multiply_add():
    """Without fastmath LLVM must not contract ``a * b + c`` (the same source and flags, not
    cached: numba does not show the machine code of a cached kernel)."""
    kernel = njit(nogil=True, boundscheck=False, error_model="numpy")(ff._dense.py_func)
    rng = np.random.default_rng(0)
    ((w, b, act, slope),) = ff.dense_layers([(rng.normal(size=(8, 4)), rng.normal(size=8)), "Tanh"])
    kernel(np.ones((2, 4), np.float32), w, b, act, slope, np.empty((2, 8), np.float32))
    asm = kernel.inspect_asm(kernel.signatures[0]).lower()
    assert not any(op in asm for op in ("vfmadd", "vfmsub", "vfnmadd", "vfnmsub"))


@pytest.mark.parametrize("model", ["any-n", "sparse-n10"])
def test_a_rows_outputs_do_not_depend_on_the_batch(model, monkeypatch):
    policy = ModelPolicy.load(f"training/models/{model}", forward="fixed")
    rng = np.random.default_rng(1)
    policy.reset(8, 30 if model == "any-n" else 10, 2, rng)
    x = np.abs(rng.normal(size=(200, policy.obs_size))) * 0.3
    x[:, ::3] = -1.0 if model == "any-n" else x[:, ::3]
    whole = policy._act(x, rng)
    monkeypatch.setattr(ff, "BLOCK", 7)
    parts = np.concatenate([policy._act(x[k : k + 13], rng) for k in range(0, len(x), 13)])
    assert np.array_equal(whole, parts)
    if model == "any-n":
        features = run_features(policy.actor["features"], x, "fixed")
        assert features.shape[0] == len(x)


PINNED = {  # final_diameter of runs 0-2, sparse group, N = 10, 150 rounds, under forward="fixed"
    "any-n": ["0x1.c0dcddc7f6c78p+1", "0x1.c2ba509f1814fp+1", "0x1.f742fd2c8eff2p+1"],
    "sparse-n10": ["0x1.032586c983d14p+2", "0x1.aa4211d313b20p+1", "0x1.e8a8f00e8d9c3p+1"],
}


@pytest.mark.parametrize("model", sorted(PINNED))
def test_the_fixed_forward_pins_an_evaluation_to_the_last_bit(model):
    """These bits hold on any x86-64 CPU and thread count (no BLAS, no libm, no FMA)."""
    policy = ModelPolicy.load(f"training/models/{model}", forward="fixed")
    config = StudyConfig(runs=3, rounds=150, n_agents=10, groups=("sparse",))
    result = simulate_chunk(study_chunks(config, policy)[0])
    assert [float(v).hex() for v in result["runs"]["final_diameter"]] == PINNED[model]


def test_forward_is_checked():
    with pytest.raises(ValueError, match="forward must be one of"):
        ModelPolicy.load("training/models/any-n", forward="fast")


def test_evaluate_runs_a_shipped_model_under_the_fixed_forward(tmp_path, capsys):
    import json

    from swarm_env.run.cli import main

    args = ["evaluate", "--topology", "sparse", "--runs", "2", "--rounds", "20", "--no-progress"]
    out = tmp_path / "fixed"
    assert main([*args, "--policy", "any-n", "--forward", "fixed", "--out", str(out)]) == 0
    assert json.loads((out / "evaluate.json").read_text())["policy"].endswith("(forward=fixed)")
    code = main([*args, "--policy", "tumble", "--forward", "fixed", "--out", str(tmp_path / "t")])
    assert (
        code != 0 and "--forward fixed is for shipped or trained models" in capsys.readouterr().err
    )


@pytest.mark.slow
def test_the_committed_evaluation_reproduces_as_the_docs_say():
    """The shipped ``sparse-n10/evaluate_fresh`` rerun under the default (BLAS) forward on
    another CPU (here: 84 of its first 100 runs differ in their last bits): most runs agree to
    1e-6, a few move further where a last bit flips a step (up to 0.05 V), and the medians
    agree to 1e-6. On the machine that made it every run is identical; the fixed forward gives
    the same bits on every CPU (above)."""
    import csv

    from baselines.experiments.study import run_topology_study

    committed = list(
        csv.DictReader(open("training/models/sparse-n10/evaluate_fresh/evaluate_runs.csv"))
    )
    config = StudyConfig(n_agents=10, runs=100, rounds=200, seed=20260101, groups=("sparse",))
    policy = ModelPolicy.load("training/models/sparse-n10")
    rerun = run_topology_study(config, progress=False, policy=policy)["per_run"]["sparse"]
    here = np.array(rerun["final_diameter"])
    there = np.array([float(r["final_diameter"]) for r in committed[:100]])
    close = np.abs(here - there) <= 1e-6 * there
    assert close.mean() >= 0.8 and np.abs(here - there).max() <= 0.05
    assert abs(np.median(here) - np.median(there)) <= 1e-6
