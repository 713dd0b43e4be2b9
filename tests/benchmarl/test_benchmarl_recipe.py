"""examples/benchmarl_recipe.py at a tiny size, in the venv with the ``benchmarl`` extra
(``.ci/run`` runs this folder there; elsewhere it is skipped): the batched TorchRL env the task
builds (``swarm_env.envs.torchrl.SwarmTorchRLEnv``) passes TorchRL's spec check and steps as
``parallel_env`` does on BenchMARL's TorchRL (< 0.12; ``tests/recipes/test_torchrl_env.py``
checks it on 0.15), the task gives BenchMARL the specs it reads, one iteration of MAPPO and of
MASAC trains, and the numpy export acts as the torch actor."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("benchmarl", reason="the benchmarl extra (docs/recipes.md)")

import torch  # noqa: E402
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type  # noqa: E402

import swarm_env  # noqa: E402
from swarm_env.envs.torchrl import SwarmTorchRLEnv  # noqa: E402
from swarm_env.task.actions import unit_requests  # noqa: E402
from training.policy import numpy_policy  # noqa: E402
from training.policy.model_policy import _forward, biased_softplus  # noqa: E402

pytestmark = pytest.mark.filterwarnings(
    "ignore::DeprecationWarning", "ignore::UserWarning", "ignore::FutureWarning"
)
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "benchmarl_recipe.py"
ENV = {"n_agents": 6, "topology": "sparse", "max_cycles": 4, "history": 1, "reward": "local"}


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("benchmarl_recipe", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def test_the_batched_env_passes_torchrls_spec_check(recipe):
    env = SwarmTorchRLEnv(3, seed=0, **ENV)
    check_env_specs(env)
    assert env.group_map == {"agent": [f"agent_{i}" for i in range(6)]}
    td = env.reset()
    assert td["agent", "observation"].shape == (3, 6, 14)
    assert td["state"].shape == (3, 12)


@pytest.mark.parametrize("full_radius", [False, True])
def test_swarm_k_steps_as_parallel_env_seeded_seed_plus_k(recipe, full_radius):
    """Same starts, same actions (scaled to unit length with ``full_radius``): the same
    observations, rewards, state and ends, a ``max_cycles`` cut a truncation, never a
    termination."""
    env = SwarmTorchRLEnv(3, seed=11, full_radius=full_radius, **ENV)
    td = env.reset()
    singles = [swarm_env.parallel_env(**ENV) for _ in range(3)]
    obs = [e.reset(seed=11 + k)[0] for k, e in enumerate(singles)]
    rng = np.random.default_rng(0)
    for step in range(ENV["max_cycles"]):
        for k, e in enumerate(singles):
            want = np.stack([obs[k][a] for a in e.possible_agents])
            np.testing.assert_array_equal(td["agent", "observation"][k].numpy(), want)
            np.testing.assert_array_equal(td["state"][k].numpy(), e.state())
        actions = rng.uniform(-1, 1, size=(3, 6, 2)).astype(np.float32)
        td["agent", "action"] = torch.as_tensor(actions)
        td = env.step(td)["next"]
        sent = unit_requests(actions.astype(np.float64)) if full_radius else actions
        for k, e in enumerate(singles):
            obs[k], rewards, terms, truncs, _ = e.step(
                {a: sent[k, i] for i, a in enumerate(e.possible_agents)}
            )
            got = td["agent", "reward"][k, :, 0].numpy()
            want = np.array([rewards[a] for a in e.possible_agents], dtype=np.float32)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)
            last = step == ENV["max_cycles"] - 1
            assert bool(td["truncated"][k]) == last == all(truncs.values())
            assert not td["terminated"][k] and not any(terms.values())
            assert bool(td["done"][k]) == last


def test_a_partial_reset_restarts_only_the_swarms_named(recipe):
    env = SwarmTorchRLEnv(2, seed=5, **ENV)
    td = env.reset()
    td["agent", "action"] = torch.full((2, 6, 2), 0.5)
    moved = env.step(td)["next"].clone()
    again = env.reset(moved.clone().set("_reset", torch.tensor([[True], [False]])))
    first = SwarmTorchRLEnv(2, seed=5, **ENV).reset()
    assert not torch.equal(moved["state"][0], first["state"][0])
    assert torch.equal(again["state"][1], moved["state"][1])  # not restarted
    assert not torch.equal(again["state"][0], moved["state"][0])  # a new start


def test_every_task_gives_benchmarl_unbatched_group_specs_and_the_state(recipe):
    for member in recipe.SwarmEnvTask:
        task = member.load()
        n = task.config["n_agents"]
        assert member.setting in ("sparse-n10", "mixed-n6", "mixed-n16")
        env = task.get_env_fun(2, True, 0, "cpu")()
        assert isinstance(env, SwarmTorchRLEnv)  # the package's env
        assert task.observation_spec(env)["agent"].shape == (n,)
        assert set(task.observation_spec(env).keys()) == {"agent"}
        assert task.state_spec(env)["state"].shape == (2 * n,)
        assert task.action_spec(env)["agent", "action"].shape == (n, 2)
        assert task.max_steps(env) == 200
    with pytest.raises(ValueError, match="unknown setting 'dense-n3'"):
        recipe.task_of("dense-n3")


TINY = {
    "num_envs": 2,
    "on_policy_frames_per_batch": 40,
    "on_policy_minibatch_iters": 1,
    "on_policy_minibatch_size": 20,
    "off_policy_frames_per_batch": 40,
    "off_policy_optimizer_steps": 2,
    "off_policy_batch_size": 16,
    "off_policy_memory": 200,
    "frames": 40,
    "off_policy_frames": 40,
    "hidden": (8, 8),
    "eval_runs": 4,
    "eval_rounds": 20,
}


@pytest.fixture(scope="module", params=["mappo", "masac"])
def trained(recipe, request, tmp_path_factory):
    """One iteration of ``algorithm`` on sparse-n10, with the actor's parameters before it."""
    out = tmp_path_factory.mktemp(request.param)
    args = recipe.Args(out=out, **TINY)
    experiment = recipe.make_experiment(args, request.param, "sparse-n10", 0, out / "benchmarl")
    before = [p.detach().clone() for p in experiment.group_policies["agent"].parameters()]
    experiment.run()
    return request.param, experiment, before, args


@pytest.mark.slow
def test_one_iteration_trains_the_shared_actor(trained):
    algorithm, experiment, before, _ = trained
    assert experiment.total_frames == 40
    after = list(experiment.group_policies["agent"].parameters())
    assert len(after) == len(before) == 6  # three linear layers, one set for all agents
    assert all(not torch.equal(a, b) for a, b in zip(after, before, strict=True))
    assert all(torch.isfinite(a).all() for a in after)


@pytest.mark.slow
def test_the_numpy_export_acts_as_the_torch_actor(recipe, trained, tmp_path):
    """Deterministic actions (``tanh(loc)``) and scales equal the torch actor's, to float32's
    precision, on the same observations; the export loads through ``load_policy``'s loader."""
    algorithm, experiment, _, _ = trained
    recipe.export_actor(experiment, algorithm, "sparse-n10", tmp_path)
    policy = numpy_policy.load(tmp_path)
    assert policy.meta["algo"] == f"benchmarl_{algorithm}"
    assert policy.options["n_agents"] == 10 and policy.actor["kind"] == "squashed"
    assert policy.full_radius and "full_radius" not in policy.options  # the task's, not the env's
    td = SwarmTorchRLEnv(4, seed=3, **experiment.task.config).reset()
    assert "full_radius" in experiment.task.config
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        out = experiment.group_policies["agent"](td.clone())
    x = td["agent", "observation"].numpy().reshape(40, -1).astype(np.float64)
    want = out["agent", "action"].numpy().reshape(40, 2)
    assert np.abs(want).max() > 0.01  # a real action, not all zeros
    np.testing.assert_allclose(policy._act(x, None), want, rtol=0, atol=1e-5)
    scale = biased_softplus(_forward(policy.actor["log_std"], _forward(policy.actor["body"], x)))
    np.testing.assert_allclose(scale, out["agent", "scale"].numpy().reshape(40, 2), atol=1e-5)


@pytest.mark.slow
def test_the_evaluation_pairs_the_export_with_random_and_centroid(recipe, trained, tmp_path):
    algorithm, experiment, _, args = trained
    recipe.export_actor(experiment, algorithm, "sparse-n10", tmp_path)
    row = recipe.evaluate_export(tmp_path, args)
    assert row["group"] == "sparse"
    assert math.isfinite(row["median_final_diameter"]) and math.isfinite(row["random_median"])
    lo, hi = row["difference_ci95"]
    assert lo <= row["median_difference"] <= hi
    full = {**row, "algorithm": algorithm, "setting": "sparse-n10", "seed": 0}
    full.update(agent_steps_per_s=1000.0, train_wall_s=2.0)
    line = recipe.table([full]).splitlines()[2]
    assert line.startswith(f"| {algorithm} | sparse-n10 | 1 | ")
    # The best seed's export is copied where `swarm-env leaderboard --models` finds it.
    out = tmp_path / "out"
    rows = []
    for seed, difference in ((0, -0.5), (1, 0.25)):
        folder = out / "sparse-n10" / algorithm / f"seed{seed}"
        recipe.export_actor(experiment, algorithm, f"seed {seed}", folder)  # told apart by it
        rows.append({**full, "seed": seed, "median_difference": difference})
    (kept,) = recipe.keep_best(rows, out)
    assert kept == out / "best" / f"sparse-n10-{algorithm}"
    assert numpy_policy.load(kept).meta["setting"] == "seed 1"
    from baselines.experiments.leaderboard_entries import discover_models

    assert discover_models(out / "best") == [kept]


def test_the_torch_backend_puts_the_envs_state_beside_the_policy(recipe, tmp_path):
    """``--backend torch`` (on a GPU, ``--device cuda``): BenchMARL's env keeps its swarms in
    tensors on its device, with the same data as the numba one."""
    from swarm_env.envs.torch_swarms import TorchSwarms

    args = recipe.Args(out=tmp_path, backend="torch", **TINY)
    experiment = recipe.make_experiment(args, "mappo", "sparse-n10", 0, tmp_path / "benchmarl")
    env = experiment.env_func()
    assert env.resident and isinstance(env.swarms, TorchSwarms)
    assert experiment.config.sampling_device == "cpu"
    numba = recipe.make_experiment(
        recipe.Args(out=tmp_path, **TINY), "mappo", "sparse-n10", 0, tmp_path / "b2"
    ).env_func()
    assert not numba.resident
    a, b = numba.reset(), env.reset()
    for key in (("agent", "observation"), "state"):
        assert torch.equal(a[key], b[key])
