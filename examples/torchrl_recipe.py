"""MAPPO-style PPO on swarm-env with TorchRL: one actor shared by every agent, a centralised critic.

    python examples/torchrl_recipe.py [--iterations 10] [--frames-per-batch 200] [--seed 0]

Needs the ``recipes`` extra (TorchRL and TensorDict; ``docs/recipes.md``).
TorchRL's ``PettingZooWrapper`` takes ``swarm_env.parallel_env(...)`` as it is:

- the wrapped env passes TorchRL's ``check_env_specs``; TorchRL groups ``agent_0`` ...
  ``agent_<n-1>`` by name into one group ``"agent"``, so a step's tensordict holds
  ``("agent", "observation")`` of shape ``[n_agents, obs]``, ``("agent", "action")``,
  ``("agent", "reward")`` and the per-agent ``done`` / ``terminated`` / ``truncated`` (and the
  env's infos under ``("agent", "info")``);
- the actor is one MLP shared by every agent (``MultiAgentMLP(share_params=True)``,
  decentralised: each agent acts on its own range-only observation) with a ``TanhNormal`` over
  the ``Box(-1, 1)`` request;
- the critic is centralised, the "MA" of MAPPO: each agent's value reads every agent's
  observation (``centralised=True``), during training only; acting stays range-only;
- GAE reads the per-agent ``done`` and ``terminated``: a ``max_cycles`` cut is a truncation, so
  the value is bootstrapped there, not taken as the end of the task;
- ``ClipPPOLoss`` with Adam, a few epochs of minibatches over each collected batch.

Each iteration collects ``frames_per_batch`` rounds of one swarm (``n_agents`` agent steps
each) and prints the losses and the mean return of the episodes that ended.
``tests/recipes/test_torchrl_recipe.py`` runs it at a tiny size. A budget this small learns
little; it shows the wiring, not a result.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from dataclasses import dataclass, field

try:
    import torch
    from tensordict.nn import TensorDictModule, set_composite_lp_aggregate
    from tensordict.nn.distributions import NormalParamExtractor
    from torchrl.collectors import Collector
    from torchrl.data.replay_buffers import ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.storages import LazyTensorStorage
    from torchrl.envs import RewardSum, TransformedEnv
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators
except ImportError as missing:  # without the recipes extra: say what to install
    if __name__ != "__main__":
        raise
    INSTALL = 'pip install -c constraints.txt -e ".[recipes]" (docs/recipes.md)'
    if {"-h", "--help"} & set(sys.argv[1:]):  # the docstring is the usage
        print(f"{__doc__}\n(needs the recipes extra, not installed: {INSTALL})")
        sys.exit(0)
    sys.exit(f"{sys.argv[0]}: {missing}; it needs the recipes extra: {INSTALL}")


import swarm_env

GROUP = "agent"
"""TorchRL's group of ``agent_0`` ... ``agent_<n-1>`` (``PettingZooWrapper`` groups by name)."""


@dataclass
class Args:
    """One run of the recipe."""

    env: dict = field(
        default_factory=lambda: {
            "n_agents": 6,
            "topology": "sparse",
            "max_cycles": 20,
            "history": 1,
            "reward": "local",
        }
    )
    """Options of ``swarm_env.parallel_env``."""
    iterations: int = 10
    """Collect-and-update rounds."""
    frames_per_batch: int = 200
    """Rounds of the swarm collected per iteration (TorchRL counts steps of the whole env)."""
    epochs: int = 4
    """Passes of PPO over each batch."""
    minibatch_size: int = 50
    """Rounds per minibatch."""
    hidden: int = 64
    """Width of the two hidden layers of the actor and of the critic."""
    lr: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    """GAE's lambda."""
    clip_epsilon: float = 0.2
    entropy_coeff: float = 1e-3
    max_grad_norm: float = 1.0
    seed: int = 0
    """Seeds torch and the environment's resets."""


def make_env(args: Args) -> TransformedEnv:
    """``swarm_env.parallel_env(**args.env)`` in TorchRL's ``PettingZooWrapper``, with each
    agent's episode return summed into ``("agent", "episode_reward")``."""
    with warnings.catch_warnings():
        # TorchRL warns for every PettingZoo but the 1.24.3 it is tested with.
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = PettingZooWrapper(swarm_env.parallel_env(**args.env), seed=args.seed)
    return TransformedEnv(
        env, RewardSum(in_keys=[(GROUP, "reward")], out_keys=[(GROUP, "episode_reward")])
    )


def make_actor_critic(env, args: Args) -> tuple[ProbabilisticActor, TensorDictModule]:
    """The shared, decentralised actor and the shared, centralised critic."""
    n_agents = len(env.group_map[GROUP])
    n_obs = env.observation_spec[GROUP, "observation"].shape[-1]
    action_spec = env.full_action_spec_unbatched[GROUP, "action"]
    actor_net = torch.nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=n_obs,
            n_agent_outputs=2 * action_spec.shape[-1],
            n_agents=n_agents,
            centralised=False,
            share_params=True,
            depth=2,
            num_cells=args.hidden,
            activation_class=torch.nn.Tanh,
        ),
        NormalParamExtractor(),  # the last dimension split into a mean and a positive scale
    )
    actor = ProbabilisticActor(
        TensorDictModule(
            actor_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "loc"), (GROUP, "scale")]
        ),
        spec=env.full_action_spec_unbatched,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
    )
    critic_net = MultiAgentMLP(
        n_agent_inputs=n_obs,
        n_agent_outputs=1,
        n_agents=n_agents,
        centralised=True,
        share_params=True,
        depth=2,
        num_cells=args.hidden,
        activation_class=torch.nn.Tanh,
    )
    critic = TensorDictModule(
        critic_net, in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")]
    )
    return actor, critic


@dataclass
class Result:
    """What a run leaves: a row of statistics per iteration, the modules, the last batch."""

    history: list[dict] = field(default_factory=list)
    actor: ProbabilisticActor | None = None
    critic: TensorDictModule | None = None
    batch: object = None
    """The last collected tensordict (``[frames_per_batch]`` rounds), advantages included."""


def train(args: Args, log=print) -> Result:
    """Collect, estimate advantages with GAE, update with PPO: ``args.iterations`` times."""
    set_composite_lp_aggregate(False).set()  # per-agent log-probabilities, as the loss reads them
    torch.manual_seed(args.seed)
    env = make_env(args)
    actor, critic = make_actor_critic(env, args)
    collector = Collector(
        env,
        actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames_per_batch * args.iterations,
        auto_register_policy_transforms=False,  # the actor keeps no state: no InitTracker
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=args.minibatch_size,
    )
    loss_module = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=args.clip_epsilon,
        entropy_coeff=args.entropy_coeff,
        normalize_advantage=False,  # not across the agent dimension
    )
    loss_module.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    optimiser = torch.optim.Adam(loss_module.parameters(), args.lr)
    result = Result(actor=actor, critic=critic)
    for i, batch in enumerate(collector):
        with torch.no_grad():
            loss_module.value_estimator(
                batch,
                params=loss_module.critic_network_params,
                target_params=loss_module.target_critic_network_params,
            )
        buffer.extend(batch.reshape(-1))
        losses = []
        for _ in range(args.epochs):
            for _ in range(args.frames_per_batch // args.minibatch_size):
                parts = loss_module(buffer.sample())
                loss = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), args.max_grad_norm)
                optimiser.step()
                optimiser.zero_grad()
                losses.append({k: v.item() for k, v in parts.items() if k.startswith("loss_")})
        collector.update_policy_weights_()
        done = batch["next", GROUP, "done"]
        returns = batch["next", GROUP, "episode_reward"][done]
        row = {
            "iteration": i + 1,
            "rounds": (i + 1) * args.frames_per_batch,
            "episodes": int(batch["next", "done"].sum()),
            "episode_return": float(returns.mean()) if returns.numel() else float("nan"),
            **{k: sum(x[k] for x in losses) / len(losses) for k in losses[0]},
        }
        result.history.append(row)
        log(
            f"iteration {row['iteration']}: {row['episodes']} episodes ended, mean return "
            f"{row['episode_return']:+.4f}, losses: objective {row['loss_objective']:+.4f}, "
            f"critic {row['loss_critic']:.4f}, entropy {row['loss_entropy']:+.4f}"
        )
    result.batch = batch
    collector.shutdown()
    env.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = Args()
    for name in ("iterations", "frames_per_batch", "seed"):
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=int, default=getattr(defaults, name)
        )
    parsed = parser.parse_args()
    args = dataclasses.replace(defaults, **vars(parsed))
    last = train(args).history[-1]
    print(
        f"{last['iteration']} iterations, {last['rounds']:,} rounds of one swarm of "
        f"{args.env['n_agents']} agents; mean return of the last iteration's episodes "
        f"{last['episode_return']:+.4f} (nothing saved)"
    )


if __name__ == "__main__":
    main()
