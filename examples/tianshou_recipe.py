"""A DQN shared by every agent on swarm-env's AEC form with Tianshou, on discrete headings.

    python examples/tianshou_recipe.py [--epochs 2] [--epoch-steps 1200] [--seed 0]

Needs the ``recipes`` extra (Tianshou; ``docs/recipes.md``). Tianshou's multi-agent tools take
PettingZoo's AEC API, one agent acting at a time:

- the environment is ``swarm_env.env(...)`` (PettingZoo's Parallel-to-AEC conversion, checking
  each action at its agent's turn) in Tianshou's ``PettingZooEnv``, with
  ``action_type="discrete"``: ``Discrete(n_directions + 1)``, 0 stays, ``k`` is heading
  ``k - 1`` of the agent's body frame at the full certified radius; DQN needs discrete actions;
- one ``DQN`` for every agent: ``MultiAgentOffPolicyAlgorithm(algorithms=[dqn] * n_agents)``.
  Its dispatcher splits each sampled batch by agent and hands each agent's share to that
  agent's algorithm, here always the same one: one Q-network learns from every agent's turns,
  with one optimiser step per agent share (so ``n_agents`` steps per gradient step of the
  trainer, and ``target_update`` counts those);
- what the AEC form means for the targets: a transition per agent turn, and the round is
  stepped when the last agent has acted, so the round's rewards (every agent's, one column
  each) arrive on the last agent's turn and the other turns carry zeros. A one-step target of an
  earlier agent would never see its own reward; ``n_step_return_horizon = n_agents`` makes each
  agent's target span one round, from its turn to its own next turn: its reward of that round,
  discounted by the turns left in it, plus ``gamma ** n_agents`` times the (double-DQN) value
  of its own next observation. Tianshou bootstraps at a truncation and not at a termination;
- an episode is ``max_cycles * n_agents`` turns and ends by truncation (agents never die here).

Each epoch collects ``epoch_steps`` turns from ``train_envs`` swarms with epsilon-greedy
exploration, updates the Q-network, and then plays ``test_episodes`` greedy episodes; the
returns are per agent, averaged over the agents (``multi_agent_return_reduction``).
``tests/recipes/test_tianshou_recipe.py`` runs it at a tiny size. A budget this small learns
little; it shows the wiring, not a result.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import dataclass, field

import numpy as np

try:
    import torch
    from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm
    from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, CollectStats, InfoStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.env.pettingzoo_env import PettingZooEnv
    from tianshou.trainer import OffPolicyTrainerParams
    from tianshou.utils.net.common import Net
except ImportError as missing:  # without the recipes extra: say what to install
    if __name__ != "__main__":
        raise
    INSTALL = 'pip install -c constraints.txt -e ".[recipes]" (docs/recipes.md)'
    if {"-h", "--help"} & set(sys.argv[1:]):  # the docstring is the usage
        print(f"{__doc__}\n(needs the recipes extra, not installed: {INSTALL})")
        sys.exit(0)
    sys.exit(f"{sys.argv[0]}: {missing}; it needs the recipes extra: {INSTALL}")


import swarm_env


@dataclass
class Args:
    """One run of the recipe. Step counts are agent turns (one action of one agent)."""

    env: dict = field(
        default_factory=lambda: {
            "n_agents": 6,
            "topology": "sparse",
            "max_cycles": 20,
            "history": 1,
            "action_type": "discrete",
            "n_directions": 8,
            "reward": "local",
        }
    )
    """Options of ``swarm_env.env`` (``action_type`` must stay ``"discrete"``)."""
    epochs: int = 2
    epoch_steps: int = 1200
    """Turns collected per epoch."""
    collect_steps: int = 60
    """Turns collected between updates (all training swarms together)."""
    updates_per_step: float = 0.1
    """Trainer's gradient steps per turn collected (each an optimiser step per agent share)."""
    batch_size: int = 64
    """Turns sampled per gradient step, split by agent."""
    buffer_size: int = 20_000
    hidden: int = 64
    """Width of the Q-network's two hidden layers."""
    lr: float = 1e-3
    gamma: float = 0.99
    """Discount per agent turn (``gamma ** n_agents`` a round)."""
    eps_train: float = 0.2
    """Epsilon-greedy exploration while collecting."""
    target_update: int = 100
    """Optimiser steps between copies to the target network."""
    train_envs: int = 2
    test_episodes: int = 2
    seed: int = 0
    """Seeds torch, numpy and the swarms' resets (test swarms from ``seed + 1000``)."""


def make_env(args: Args) -> PettingZooEnv:
    """``swarm_env.env(**args.env)`` (the AEC form) in Tianshou's ``PettingZooEnv``."""
    return PettingZooEnv(swarm_env.env(**args.env))


def make_algorithm(env: PettingZooEnv, args: Args) -> MultiAgentOffPolicyAlgorithm:
    """One DQN (a ``Net`` Q-network with a target network) for all of ``env``'s agents."""
    net = Net(
        state_shape=env.observation_space.shape,
        action_shape=int(env.action_space.n),
        hidden_sizes=[args.hidden, args.hidden],
    )
    policy = DiscreteQLearningPolicy(
        model=net, action_space=env.action_space, eps_training=args.eps_train, eps_inference=0.0
    )
    dqn = DQN(
        policy=policy,
        optim=AdamOptimizerFactory(lr=args.lr),
        gamma=args.gamma,
        n_step_return_horizon=len(env.agents),  # one round: from a turn to the agent's next
        target_update_freq=args.target_update,
    )
    return MultiAgentOffPolicyAlgorithm(algorithms=[dqn] * len(env.agents), env=env)


@dataclass
class Result:
    """What a run leaves: Tianshou's statistics, the algorithm and its collectors."""

    info: InfoStats
    algorithm: MultiAgentOffPolicyAlgorithm
    training_collector: Collector
    test_collector: Collector


def train(args: Args, progress: bool = True) -> Result:
    """Fill the buffer with an episode of each training swarm, then ``args.epochs`` epochs of
    Tianshou's off-policy trainer."""
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    algorithm = make_algorithm(make_env(args), args)
    training_envs = DummyVectorEnv([lambda: make_env(args) for _ in range(args.train_envs)])
    test_envs = DummyVectorEnv([lambda: make_env(args)])
    training_envs.seed(args.seed)
    test_envs.seed(args.seed + 1000)
    training_collector = Collector[CollectStats](
        algorithm,
        training_envs,
        VectorReplayBuffer(args.buffer_size, args.train_envs),
        exploration_noise=True,
    )
    test_collector = Collector[CollectStats](algorithm, test_envs)
    # One whole episode per training swarm first: the trainer starts new episodes when it
    # starts, and a partial one would stay in the buffer as a trajectory without an end.
    training_collector.reset()
    training_collector.collect(n_episode=args.train_envs)
    info = algorithm.run_training(
        OffPolicyTrainerParams(
            training_collector=training_collector,
            test_collector=test_collector,
            max_epochs=args.epochs,
            epoch_num_steps=args.epoch_steps,
            collection_step_num_env_steps=args.collect_steps,
            test_step_num_episodes=args.test_episodes,
            batch_size=args.batch_size,
            update_step_num_gradient_steps_per_sample=args.updates_per_step,
            multi_agent_return_reduction=lambda returns: returns.mean(axis=1),
            show_progress=progress,
            verbose=progress,
        )
    )
    return Result(info, algorithm, training_collector, test_collector)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = Args()
    for name in ("epochs", "epoch_steps", "seed"):
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=int, default=getattr(defaults, name)
        )
    result = train(dataclasses.replace(defaults, **vars(parser.parse_args())))
    info = result.info
    print(
        f"{info.train_step:,} turns collected, {info.update_step:,} update steps, "
        f"{info.timing.total_time:.1f} s; best greedy test return {info.best_reward:+.4f} "
        f"(one agent's, the mean over agents and over {defaults.test_episodes} episodes)"
    )


if __name__ == "__main__":
    main()
