"""examples/tianshou_recipe.py at a tiny size, in the venv with the ``recipes`` extra (``.ci/run``
runs this folder there): one DQN for every agent on the AEC form, the episode's end at
``max_cycles`` as a truncation, the round's rewards on the last agent's turn, each agent's
n-step target spanning one round to its own next turn, and an update with finite losses."""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("tianshou", reason="the recipes extra: pip install -e '.[recipes]'")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "tianshou_recipe.py"
N, ROUNDS = 6, 5
ENV = {
    "n_agents": N,
    "topology": "sparse",
    "max_cycles": ROUNDS,
    "history": 1,
    "action_type": "discrete",
    "n_directions": 8,
    "reward": "local",
}
TURNS = N * ROUNDS  # an episode's agent turns


@pytest.fixture(scope="module")
def recipe():
    spec = importlib.util.spec_from_file_location("tianshou_recipe", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def tiny(recipe):
    """Two training swarms, 60 turns after a first collection of 32, 6 gradient steps per 30
    turns collected, one greedy test episode."""
    args = recipe.Args(
        env=ENV,
        epochs=1,
        epoch_steps=60,
        collect_steps=30,
        updates_per_step=0.2,
        batch_size=16,
        hidden=16,
        target_update=5,
        test_episodes=1,
    )

    def initial():  # the Q-network `train` starts from: the same seeds, the same draws
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        algorithm = recipe.make_algorithm(recipe.make_env(args), args)
        return [p.detach().clone() for p in algorithm.get_algorithm("agent_0").policy.parameters()]

    before = initial()
    assert all(torch.equal(a, b) for a, b in zip(before, initial(), strict=True))
    return args, before, recipe.train(args, progress=False)


def test_one_dqn_acts_and_learns_for_every_agent(tiny):
    _, before, result = tiny
    algorithm = result.algorithm
    agents = [f"agent_{i}" for i in range(N)]
    dqns = {id(algorithm.get_algorithm(a)) for a in agents}
    assert len(dqns) == 1 and len(set(map(id, algorithm.policy.policies.values()))) == 1
    dqn = algorithm.get_algorithm("agent_0")
    assert dqn.n_step == N
    after = list(dqn.policy.parameters())
    assert all(not torch.equal(a, b) for a, b in zip(after, before, strict=True))
    from tianshou.utils.torch_utils import policy_within_training_step, torch_train_mode

    with policy_within_training_step(algorithm.policy), torch_train_mode(algorithm.policy):
        # sample_size 0: the whole buffer, so every agent's turns are in the batch
        stats = algorithm.update(buffer=result.training_collector.buffer, sample_size=0)
    losses = stats.get_loss_stats_dict()
    assert sorted(losses) == sorted(f"{a}/loss" for a in agents)  # each agent's turns, one net
    assert all(math.isfinite(v) for v in losses.values())
    assert result.info.train_step >= 60 and result.info.update_step >= 2


def _swarm_0(result):
    """The first training swarm's transitions, in the order they were played."""
    buffer = result.training_collector.buffer
    n = len(buffer.buffers[0])
    return buffer, np.arange(n), buffer.buffers[0][np.arange(n)]


def test_episodes_end_at_max_cycles_by_truncation_and_rewards_land_on_the_last_turn(tiny):
    _, _, result = tiny
    _, turns, data = _swarm_0(result)
    assert len(turns) >= 2 * TURNS
    ids = np.asarray(data.obs.agent_id)
    assert (ids == np.array([f"agent_{t % N}" for t in turns])).all()  # turns in agent order
    ends = np.flatnonzero(data.done)
    assert (ends == np.arange(TURNS - 1, len(turns), TURNS)).all()  # every max_cycles rounds
    assert data.truncated[ends].all() and not data.terminated.any()
    rewards = np.asarray(data.rew)
    assert rewards.shape == (len(turns), N)  # every agent's reward at every turn
    last = ids == f"agent_{N - 1}"
    assert (rewards[~last] == 0).all() and (rewards[last] != 0).any()
    # the greedy test episode: one episode of TURNS turns, each agent's return in [-1, 1]
    stats = result.test_collector.collect(n_episode=1, reset_before_collect=True)
    assert stats.lens.tolist() == [TURNS]
    assert np.all(np.abs(stats.returns) <= 1)


def test_an_agents_target_spans_one_round_to_its_own_next_turn(tiny):
    args, _, result = tiny
    buffer, turns, data = _swarm_0(result)
    dqn = result.algorithm.get_algorithm("agent_0")
    # agent_0's turns (the first of each round) before the last round of their episode
    starts = turns[(turns % N == 0) & (turns % TURNS < TURNS - N)]
    targets = result.algorithm._preprocess_batch(buffer[starts], buffer, starts)
    rewards = np.asarray(data.rew)
    with torch.no_grad():
        next_q = dqn._target_q(buffer, starts + N - 1).numpy()  # Q of obs_next: agent_0's next
    assert (np.asarray(buffer[starts + N - 1].obs_next.agent_id) == "agent_0").all()
    want = args.gamma ** (N - 1) * rewards[starts + N - 1, 0] + args.gamma**N * next_q
    got = targets["agent_0"].returns.numpy().reshape(-1)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
