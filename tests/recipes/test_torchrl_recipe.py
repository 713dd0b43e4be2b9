"""examples/torchrl_recipe.py at a tiny size, in the venv with the ``recipes`` extra (``.ci/run``
runs this folder there): TorchRL's spec check on the wrapped env, the episode's end at
``max_cycles`` as a truncation, a shared actor, a centralised critic, GAE bootstrapping at the
cut, and a PPO update that changes the networks with finite losses."""

import importlib.util
import math
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("torchrl", reason="the recipes extra: pip install -e '.[recipes]'")

from torchrl.envs.utils import check_env_specs  # noqa: E402

# TorchRL 0.15's own weight updaters deprecate their base class when it imports them.
pytestmark = pytest.mark.filterwarnings("ignore:Creating .*WeightUpdater:DeprecationWarning")
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "torchrl_recipe.py"
ENV = {"n_agents": 6, "topology": "sparse", "max_cycles": 5, "history": 1, "reward": "local"}


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("torchrl_recipe", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def tiny(recipe):
    """Two iterations of 10 rounds (two 5-round episodes each), two epochs of two minibatches."""
    args = recipe.Args(
        env=ENV, iterations=2, frames_per_batch=10, epochs=2, minibatch_size=5, hidden=16
    )

    def initial():  # the networks `train` starts from: the same seed, the same draws
        torch.manual_seed(args.seed)
        actor, critic = recipe.make_actor_critic(recipe.make_env(args), args)
        return [p.detach().clone() for p in (*actor.parameters(), *critic.parameters())]

    before = initial()
    assert all(torch.equal(a, b) for a, b in zip(before, initial(), strict=True))
    return args, before, recipe.train(args, log=lambda line: None)


def test_the_wrapped_env_passes_torchrls_spec_check_and_groups_the_agents(recipe):
    env = recipe.make_env(recipe.Args(env=ENV))
    check_env_specs(env)  # raises on any mismatch between the specs and real steps
    assert env.group_map == {"agent": [f"agent_{i}" for i in range(6)]}
    assert env.observation_spec["agent", "observation"].shape == (6, 14)


def test_an_episode_ends_at_max_cycles_by_truncation(recipe):
    env = recipe.make_env(recipe.Args(env=ENV))
    rollout = env.rollout(12, break_when_any_done=False)  # auto-resets after each episode
    done = rollout["next", "done"].squeeze(-1)
    assert done.nonzero().squeeze(-1).tolist() == [4, 9]  # the 5th round of each episode
    assert rollout["next", "truncated"].squeeze(-1).tolist() == done.tolist()
    assert not rollout["next", "terminated"].any()
    assert (rollout["next", "agent", "truncated"].squeeze(-1) == done[:, None]).all()


def test_the_actor_is_shared_and_the_critic_centralised(recipe):
    args = recipe.Args(env=ENV, hidden=16)
    env = recipe.make_env(args)
    actor, critic = recipe.make_actor_critic(env, args)
    td = env.reset()
    obs = td["agent", "observation"]
    # Every agent acts with the same weights on its own observation: the same observation
    # gives the same action distribution whichever agent holds it.
    td["agent", "observation"] = obs[:1].expand_as(obs).clone()
    loc = actor.module[0](td.clone())["agent", "loc"]
    assert torch.allclose(loc, loc[:1].expand_as(loc))
    # The critic reads every agent's observation: changing agent 0's moves agent 5's value,
    # and its parameters are shared, so with equal observations every agent's value is equal.
    values = critic(td.clone())["agent", "state_value"]
    assert torch.allclose(values, values[:1].expand_as(values))
    other = td.clone()
    other["agent", "observation"][0] += 1.0
    assert not torch.allclose(critic(other)["agent", "state_value"][5], values[5])


def test_a_tiny_run_updates_the_networks_with_finite_losses(tiny):
    args, before, result = tiny
    assert [row["rounds"] for row in result.history] == [10, 20]
    assert [row["episodes"] for row in result.history] == [2, 2]
    for row in result.history:
        for key in ("loss_objective", "loss_critic", "loss_entropy", "episode_return"):
            assert math.isfinite(row[key]), key
        assert -1 <= row["episode_return"] <= 1  # the local reward telescopes within [-1, 1]
    after = [*result.actor.parameters(), *result.critic.parameters()]
    assert len(after) == len(before)
    assert all(not torch.equal(a, b) for a, b in zip(after, before, strict=True))


def test_gae_bootstraps_the_value_at_the_max_cycles_cut(tiny):
    args, _, result = tiny
    batch = result.batch
    cut = batch["next", "truncated"].squeeze(-1)
    assert cut.tolist() == [False] * 4 + [True] + [False] * 4 + [True]
    # At the last round of an episode GAE's target is the reward plus the discounted value of
    # the next observation (a truncation, not a terminal state), not the reward alone.
    reward = batch["next", "agent", "reward"][cut]
    next_value = batch["next", "agent", "state_value"][cut]
    target = batch["value_target"][cut]
    torch.testing.assert_close(target, reward + args.gamma * next_value)
    assert (next_value.abs() > 1e-6).all()
