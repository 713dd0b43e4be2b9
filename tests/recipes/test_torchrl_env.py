"""The package's TorchRL env (``swarm_env.envs.torchrl``, ``swarm_env.make_torchrl_env``), in the
venv with the ``recipes`` extra (``.ci/run`` runs this folder there; elsewhere it is skipped):
TorchRL's spec check in 2-D and 3-D, for vector, angle and discrete actions and with a history;
every swarm replaying ``parallel_env`` seeded ``s + k`` bit for bit; partial resets; the device;
the torch backend's same data."""

import json

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="the recipes extra: pip install -e '.[recipes]'")

import torch  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env.envs.torch_swarms import TorchSwarms  # noqa: E402
from swarm_env.envs.torchrl import SwarmTorchRLEnv, make_torchrl_env  # noqa: E402
from swarm_env.task.actions import unit_requests  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::FutureWarning")
ENV = {"n_agents": 6, "topology": "sparse", "max_cycles": 4, "history": 1, "reward": "local"}
CASES = {
    "2d-vector": {},
    "3d-vector": {"dim": 3},
    "2d-angle": {"action_type": "angle"},
    "2d-discrete": {"action_type": "discrete"},
    "3d-discrete": {"dim": 3, "action_type": "discrete"},
    "history-3": {"history": 3, "reward": "diameter"},
}


def random_actions(env: SwarmTorchRLEnv, rng: np.random.Generator) -> np.ndarray:
    """One action per agent of every swarm, as the action spec holds them."""
    spec = env.full_action_spec["agent", "action"]
    if spec.dtype == torch.int64:
        return rng.integers(0, int(spec.space.n), size=spec.shape).astype(np.int64)
    return rng.uniform(-1, 1, size=spec.shape).astype(np.float32)


@pytest.mark.parametrize("case", CASES)
def test_the_env_passes_torchrls_spec_check(case):
    options = {**ENV, **CASES[case]}
    env = make_torchrl_env(3, seed=0, **options)
    check_env_specs(env)  # raises on any mismatch between the specs and real steps
    single = swarm_env.parallel_env(**options)
    obs_dim = single.observation_space("agent_0").shape[0]
    assert env.group_map == {"agent": [f"agent_{i}" for i in range(6)]}
    assert env.batch_size == (3,)
    td = env.reset()
    assert td["agent"].batch_size == (3, 6)
    assert td["agent", "observation"].shape == (3, 6, obs_dim)
    assert td["state"].shape == (3, 6 * options.get("dim", 2))
    assert td["done"].shape == td["terminated"].shape == td["truncated"].shape == (3, 1)
    action = env.full_action_spec["agent", "action"]
    if options.get("action_type") == "discrete":
        assert action.shape == (3, 6) and action.dtype == torch.int64
    else:
        width = 1 if options.get("action_type") == "angle" else options.get("dim", 2)
        assert action.shape == (3, 6, width) and action.dtype == torch.float32
    assert env.full_reward_spec["agent", "reward"].shape == (3, 6, 1)


@pytest.mark.parametrize(
    "case, full_radius",
    [("2d-vector", False), ("2d-vector", True), ("3d-discrete", False), ("history-3", False)],
)
def test_swarm_k_replays_parallel_env_seeded_s_plus_k_bit_for_bit(case, full_radius):
    """Same starts, same actions (scaled to unit length with ``full_radius``): the same
    observations, state, rewards (cast to float32) and ends over a whole episode, the
    ``max_cycles`` cut a truncation, never a termination."""
    options = {**ENV, **CASES[case]}
    env = make_torchrl_env(3, seed=11, full_radius=full_radius, **options)
    td = env.reset()
    singles = [swarm_env.parallel_env(**options) for _ in range(3)]
    obs = [e.reset(seed=11 + k)[0] for k, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    for step in range(options["max_cycles"]):
        for k, e in enumerate(singles):
            want = np.stack([obs[k][a] for a in e.possible_agents])
            np.testing.assert_array_equal(td["agent", "observation"][k].numpy(), want)
            np.testing.assert_array_equal(td["state"][k].numpy(), e.state())
        actions = random_actions(env, rng)
        td["agent", "action"] = torch.as_tensor(actions)
        td = env.step(td)["next"]
        sent = unit_requests(actions.astype(np.float64)) if full_radius else actions
        for k, e in enumerate(singles):
            obs[k], rewards, terms, truncs, _ = e.step(
                {a: sent[k, i] for i, a in enumerate(e.possible_agents)}
            )
            got = td["agent", "reward"][k, :, 0].numpy()
            want = np.array([rewards[a] for a in e.possible_agents], dtype=np.float32)
            np.testing.assert_array_equal(got, want)
            last = step == options["max_cycles"] - 1
            assert bool(td["truncated"][k]) == last == all(truncs.values())
            assert not td["terminated"][k] and not any(terms.values())
            assert bool(td["done"][k]) == last
    for k, e in enumerate(singles):  # the last observation too
        want = np.stack([obs[k][a] for a in e.possible_agents])
        np.testing.assert_array_equal(td["agent", "observation"][k].numpy(), want)


def test_a_partial_reset_restarts_only_the_swarms_named():
    """Swarm 0 restarts as ``parallel_env``'s next ``reset()`` (its generator goes on); swarm 1
    keeps the state it stepped to."""
    env = make_torchrl_env(2, seed=5, **ENV)
    td = env.reset()
    single = swarm_env.parallel_env(**ENV)
    single.reset(seed=5)
    td["agent", "action"] = torch.full((2, 6, 2), 0.5)
    moved = env.step(td)["next"].clone()
    single.step({a: np.full(2, 0.5, dtype=np.float32) for a in single.possible_agents})
    again = env.reset(moved.clone().set("_reset", torch.tensor([[True], [False]])))
    assert torch.equal(again["state"][1], moved["state"][1])  # not restarted
    assert torch.equal(again["agent", "observation"][1], moved["agent", "observation"][1])
    assert not torch.equal(again["state"][0], moved["state"][0])  # a new start
    obs, _ = single.reset()
    want = np.stack([obs[a] for a in single.possible_agents])
    np.testing.assert_array_equal(again["agent", "observation"][0].numpy(), want)
    np.testing.assert_array_equal(again["state"][0].numpy(), single.state())


def test_a_rollout_resets_each_swarm_after_its_cut():
    """TorchRL's own auto-reset (``rollout`` without a break): every episode is ``max_cycles``
    rounds, and the round after a cut starts afresh."""
    env = make_torchrl_env(2, seed=1, **ENV)
    rollout = env.rollout(9, break_when_any_done=False)
    assert rollout.batch_size == (2, 9)
    done = rollout["next", "done"].squeeze(-1)
    assert done.any(0).nonzero().squeeze(-1).tolist() == [3, 7]
    assert (done[:, 3] & done[:, 7]).all() and not rollout["next", "terminated"].any()
    # The observation after the cut is the next episode's first, not the cut's own.
    after_cut = rollout["agent", "observation"][:, 4]
    assert not torch.equal(after_cut, rollout["next", "agent", "observation"][:, 3])
    first = make_torchrl_env(2, seed=1, **ENV).reset()
    assert not torch.equal(after_cut, first["agent", "observation"])  # a new start


def test_the_device_holds_the_tensors():
    env = swarm_env.make_torchrl_env(2, device="cpu", seed=0, **ENV)
    assert swarm_env.make_torchrl_env is make_torchrl_env
    assert isinstance(env, SwarmTorchRLEnv) and env.device == torch.device("cpu")
    assert env.swarms.options.backend == "numba" and env.swarms.options.device == "cpu"
    td = env.rollout(3)
    assert all(t.device == torch.device("cpu") for t in td.values(True, True))
    same = make_torchrl_env(2, device=torch.device("cpu"), seed=0, **ENV).reset()
    assert torch.equal(td["state"][:, 0], same["state"])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_a_cuda_device_is_the_engines_too_and_gives_the_same_data():
    options = {**ENV, "reward": "diameter"}
    gpu = make_torchrl_env(3, device="cuda", seed=2, **options)
    cpu = make_torchrl_env(3, seed=2, **options)
    assert gpu.swarms.options.backend == "torch" and gpu.swarms.options.device == "cuda"
    assert gpu.resident and gpu.swarms.positions.device.type == "cuda"
    a, b = gpu.reset(), cpu.reset()
    rng = np.random.default_rng(3)
    for _ in range(ENV["max_cycles"]):
        assert a["agent", "observation"].device.type == "cuda"
        assert torch.equal(a["agent", "observation"].cpu(), b["agent", "observation"])
        actions = torch.as_tensor(random_actions(cpu, rng))
        a["agent", "action"], b["agent", "action"] = actions.cuda(), actions
        a, b = gpu.step(a)["next"], cpu.step(b)["next"]
        assert torch.equal(a["agent", "reward"].cpu(), b["agent", "reward"])
        assert torch.equal(a["done"].cpu(), b["done"])


RESIDENT = {
    "2d-vector-local": {},
    "2d-vector": {"reward": "diameter"},
    "3d-discrete": {"dim": 3, "action_type": "discrete", "reward": "diameter"},
    "2d-angle-histogram": {"action_type": "angle", "obs_mode": "histogram", "reward": "diameter"},
    "history-3": CASES["history-3"],
}


def same_rollouts(numba, other, steps, rng, reset_every=None):
    """Step both envs with the same random actions (as TorchRL's collectors do, restarting the
    swarms that ended) and assert every tensor equal, bit for bit."""
    a, b = numba.reset(), other.reset()
    for t in range(steps):
        for key in (("agent", "observation"), "state"):
            assert torch.equal(a[key], b[key].cpu()), (t, key)
        actions = torch.as_tensor(random_actions(numba, rng))
        a["agent", "action"], b["agent", "action"] = actions, actions.clone().to(other.device)
        (sa, a), (sb, b) = numba.step_and_maybe_reset(a), other.step_and_maybe_reset(b)
        for key in (("agent", "reward"), "done", "terminated", "truncated"):
            assert torch.equal(sa["next", key], sb["next", key].cpu()), (t, key)


@pytest.mark.parametrize("case", RESIDENT)
def test_the_torch_backend_keeps_the_state_on_the_device_with_the_same_data(case):
    options = {**ENV, **RESIDENT[case]}
    numba = make_torchrl_env(5, seed=7, **options)
    resident = make_torchrl_env(5, seed=7, backend="torch", **options)
    assert resident.resident and not numba.resident
    assert isinstance(resident.swarms, TorchSwarms)
    assert resident.swarms.options.backend == "torch"
    check_env_specs(resident)
    # Enough rounds for several max_cycles cuts (each restart drawn on the host and moved).
    same_rollouts(
        numba, make_torchrl_env(5, seed=7, backend="torch", **options), 13, np.random.default_rng(4)
    )


def test_the_resident_env_takes_full_radius_requests_as_the_numpy_one():
    numba = make_torchrl_env(4, seed=3, full_radius=True, **RESIDENT["2d-vector"], n_agents=7)
    resident = make_torchrl_env(
        4, seed=3, full_radius=True, backend="torch", **RESIDENT["2d-vector"], n_agents=7
    )
    assert resident.resident
    same_rollouts(numba, resident, 30, np.random.default_rng(5))


def test_options_the_device_does_not_cover_stay_on_the_host_and_say_so():
    options = {**ENV, "reward": "tree_stretch"}
    with pytest.warns(UserWarning, match="stays on the host.*the reward 'tree_stretch'"):
        host = make_torchrl_env(3, seed=7, backend="torch", **options)
    assert not host.resident and host.swarms.options.backend == "torch"
    same_rollouts(make_torchrl_env(3, seed=7, **options), host, 6, np.random.default_rng(4))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="full_radius applies to action_type 'vector' only"):
        make_torchrl_env(2, full_radius=True, action_type="discrete", **ENV)
    with pytest.raises(ValueError, match="num_envs"):
        make_torchrl_env(0, **ENV)
    with pytest.raises(TypeError, match="n_agent"):
        make_torchrl_env(2, n_agent=6)


@pytest.mark.slow
def test_the_bench_example_writes_its_rows(tmp_path):
    """``examples/bench_torchrl.py`` at a tiny size: one row per path, each with a rate."""
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "bench_torchrl.py"
    spec = importlib.util.spec_from_file_location("bench_torchrl", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "rows.json"
    args = ["--num-envs", "4", "--n-agents", "6", "--seconds", "0.05", "--json", str(out)]
    threads = torch.get_num_threads()
    try:
        rows = module.main(args)
    finally:
        torch.set_num_threads(threads)
    assert [r["path"] for r in rows] == ["torchrl_env", "swarm_batch", "pettingzoo_wrapper"]
    assert all(r["component"] == "torchrl" and r["agent_steps_per_s"] > 0 for r in rows)
    assert json.loads(out.read_text()) == rows


def test_the_bench_writes_a_torchrl_row_after_each_float64_core_row(tmp_path):
    from swarm_env.run.cli import main

    path = tmp_path / "rows.json"
    argv = ["bench", "--backend", "numba", "torch", "--num-envs", "3", "--n-agents", "6"]
    argv += ["--dtype", "float64", "float32", "--torchrl", "--seconds", "0.01", "--json", str(path)]
    assert main(argv) == 0
    rows = json.loads(path.read_text())
    got = [(r["component"], r["backend"], r["dtype"], r.get("resident")) for r in rows]
    assert got == [
        ("core", "numba", "float64", None),
        ("torchrl", "numba", "float64", False),
        ("core", "torch", "float64", None),
        ("torchrl", "torch", "float64", True),
        ("core", "torch", "float32", None),
    ]
    assert all(r["agent_steps_per_s"] > 0 and r["num_envs"] == 3 for r in rows)
