"""Extending swarm-env: a reward, an observation encoding, an action type, a topology, a policy,
an experiment with its own ``swarm-env`` subcommand, and a training algorithm.

    python examples/extending.py

A reward, a penalty, an encoding, an action type or a topology is a class; an instance of it is
an option value as it is (``swarm_env.parallel_env(obs_mode=Nearest(k=3))``, keeping its
parameters), and after the class is registered (``register_reward(MeanDegree)``, or the same
function as a class decorator) its name works wherever the built-in names do
(``reward="mean_degree"``, the vector env, the studies, YAML configs, ``swarm-env train``),
building the class with its defaults. None of them edits the package: the engine reads
each through its interface. docs/extending.md says where each kind lives;
``tests/test_extending.py`` runs every one of them.
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import dataclass

import numpy as np

import swarm_env
from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig
from baselines.policies import Policy, make_policy, register_policy
from swarm_env.run import cli
from swarm_env.run.results import write_json
from swarm_env.task.actions import ActionType, register_action
from swarm_env.task.observations import SENTINEL, Encoding, register_encoding
from swarm_env.task.rewards import Reward, register_reward
from swarm_env.task.topologies import Topology, register_topology


# -- a reward: the change of the mean number of neighbours per agent (team reward) ------------
class MeanDegree(Reward):
    name = "mean_degree"

    def measure(self, ctx):
        return ctx.view.n_neighbors.mean(axis=1)


# -- a reward with a state of its own: each agent's distance from where it started, in V --------
class Displacement(Reward):
    name = "displacement"
    per_agent = True

    def new_state(self, num_swarms, options):  # the starts, kept by the engine for each swarm
        return np.zeros((num_swarms, options.n_agents, options.dim))

    def reset(self, ctx):  # ctx.swarms: the rows of the swarms that start an episode
        ctx.state[ctx.swarms] = ctx.positions

    def measure(self, ctx):
        moved = ctx.positions - ctx.state[ctx.swarms]
        return np.sqrt((moved * moved).sum(axis=-1)) / ctx.visibility


# -- an observation encoding with a parameter: the k nearest ranges, ascending, and the count ----
class Nearest(Encoding):
    name = "nearest"

    def __init__(self, k: int = 1):
        self.k = k
        super().__init__(low=np.r_[np.full(k, SENTINEL), 0.0], high=np.ones(k + 1))

    # By name (obs_mode="nearest") it is Nearest.from_options(options): Nearest(); a subclass
    # could read an option field here instead (as "sorted" reads max_neighbors).

    def frames(self, view, visibility):  # what the agents sense: here, all-pairs ranges
        batch, n = view.farthest.shape
        near = np.sort(np.where(view.visible, view.ranges / visibility, np.inf), axis=2)
        out = np.full((batch, n, self.k + 1), SENTINEL, dtype=np.float32)
        kept = min(self.k, n - 1)
        out[..., :kept] = np.where(np.isfinite(near[..., :kept]), near[..., :kept], SENTINEL)
        out[..., -1] = view.n_neighbors / (n - 1.0)
        return out


# -- an action type: one number, the fraction of the radius along the body x axis --------------
class Throttle(ActionType):
    name = "throttle"

    def space(self):
        import gymnasium

        return gymnasium.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)

    def stack(self, values, agents):
        return np.asarray(values, dtype=np.float64).reshape(len(agents), 1)

    def decode(self, actions, name=None):
        arr = np.asarray(actions, dtype=np.float64).reshape(-1, 1)
        if not np.isfinite(arr).all() or (arr < 0).any() or (arr > 1).any():
            row = int(np.argmax(~(np.isfinite(arr) & (arr >= 0) & (arr <= 1)).ravel()))
            who = name(row) if name else f"slot {row}"
            raise ValueError(f"action of {who} must be a number in [0, 1], got {arr[row, 0]}")
        out = np.zeros((arr.shape[0], self.dim))
        out[:, 0] = arr[:, 0]
        return out


# -- a topology: agents on a circle, neighbours ``spacing`` V apart -----------------------------
@dataclass(frozen=True)
class Ring(Topology):
    spacing: float = 0.8
    name: str = "ring"

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        radius = self.spacing * visibility / (2 * np.sin(np.pi / n_agents))
        angle = 2 * np.pi * np.arange(n_agents) / n_agents + rng.random((batch, 1))
        pos = np.zeros((batch, n_agents, dim))
        pos[..., 0], pos[..., 1] = radius * np.cos(angle), radius * np.sin(angle)
        return pos


# -- a policy (range-only): circle, turning the body-frame heading by a fixed angle each round --
class Circling(Policy):
    name = "circling"
    turn = 0.5  # radians per round

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.angle = np.zeros((batch, n))

    def act(self, obs, rng, positions=None):
        self.angle = self.angle + self.turn
        return np.stack([np.cos(self.angle), np.sin(self.angle)], axis=-1)


# -- an experiment, and its subcommand ------------------------------------------------------------
def spread_by_size(policy: str, sizes, runs: int, rounds: int, seed: int) -> dict:
    """Median final diameter of ``policy`` from ``sparse`` starts at each swarm size."""
    out = {}
    for n in sizes:
        config = StudyConfig(n_agents=n, runs=runs, rounds=rounds, groups=("sparse",), seed=seed)
        result = run_topology_study(config, progress=False, policy=make_policy(policy))
        out[str(n)] = result["groups"]["sparse"]["final_diameter"]["median"]
    return {"policy": policy, "rounds": rounds, "runs": runs, "seed": seed, "median": out}


def add_spread(sub) -> None:
    """``swarm-env spread``: a package registers it in its own pyproject.toml, as
    ``[project.entry-points."swarm_env.commands"] spread = "mypackage.module:add_spread"``."""
    p = sub.add_parser("spread", help="median final diameter against swarm size")
    p.add_argument("--policy", default="random")
    p.add_argument("--sizes", default="6,12", help="comma-separated swarm sizes [6,12]")
    p.add_argument("--runs", type=cli.positive_int, default=20)
    p.add_argument("--rounds", type=cli.positive_int, default=200)
    p.add_argument("--seed", type=cli.seed_int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_spread)


def cmd_spread(args) -> int:
    try:
        sizes = [int(t) for t in args.sizes.split(",")]
        make_policy(args.policy)
    except ValueError as err:
        raise cli.UsageError(str(err)) from None
    with cli.run_dir(args, seed=args.seed) as run:
        result = spread_by_size(args.policy, sizes, args.runs, args.rounds, args.seed)
        write_json(run.path / "spread.json", result)
    print(", ".join(f"N = {n}: {d:.3f} V" for n, d in result["median"].items()))
    return 0


# -- a training algorithm: PPO that counts its updates (any SB3 BaseAlgorithm subclass works) ----
@functools.cache
def _algorithm():
    from stable_baselines3 import PPO

    class CountingPPO(PPO):
        updates = 0

        def train(self) -> None:
            type(self).updates += 1
            super().train()

    return CountingPPO


def __getattr__(name: str):
    if name == "CountingPPO":  # built on first use: it needs the train extra
        return _algorithm()
    raise AttributeError(name)


def register_all() -> None:
    """Register the extensions (once per process)."""
    from baselines.policies import POLICIES
    from swarm_env.task.actions import ACTIONS
    from swarm_env.task.observations import OBSERVATIONS
    from swarm_env.task.rewards import REWARDS
    from swarm_env.task.topologies import TOPOLOGIES

    if "mean_degree" not in REWARDS:
        register_reward(MeanDegree)
    if "displacement" not in REWARDS:
        register_reward(Displacement)
    if "nearest" not in OBSERVATIONS:
        register_encoding(Nearest)
    if "throttle" not in ACTIONS:
        register_action(Throttle)
    if "ring" not in TOPOLOGIES:
        register_topology(Ring)  # by name: Ring() (spacing 0.8)
    if "circling" not in POLICIES:
        register_policy(Circling)
    try:
        from training.policy.model_file import ALGORITHMS, Algorithm, register_algorithm
    except ImportError:  # no train extra: no algorithm to add
        return
    if "counting_ppo" not in ALGORITHMS:
        register_algorithm(
            "counting_ppo", Algorithm(f"{__name__}:CountingPPO", "on_policy", "Tanh", (64, 64))
        )


def instances() -> dict:
    """The new encoding, reward and topology given as instances: no registration needed."""
    return {"obs_mode": Nearest(k=3), "reward": Displacement(), "topology": Ring(spacing=0.6)}


def vec_env_returns(num_swarms: int = 4, rounds: int = 10) -> np.ndarray:
    """The same components in the SB3 vector env (``num_swarms * n_agents`` slots): each slot's
    return over ``rounds`` rounds of full-radius moves along the body x axis."""
    from swarm_env.envs.sb3 import make_vec_env

    vec = make_vec_env(num_swarms, n_agents=8, max_cycles=rounds, **instances())
    vec.seed(0)
    vec.reset()
    total = np.zeros(vec.num_envs)
    for _ in range(rounds):
        _, rewards, _, _ = vec.step(np.tile([1.0, 0.0], (vec.num_envs, 1)))
        total += rewards
    return total


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # --help; no options
    register_all()
    env = swarm_env.parallel_env(
        n_agents=8,
        topology="ring",
        obs_mode="nearest",
        action_type="throttle",
        reward="mean_degree",
        max_cycles=20,
    )
    obs, infos = env.reset(seed=0)
    total = 0.0
    while env.agents:
        actions = {a: np.ones(1, np.float32) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        total += rewards["agent_0"]
    info = infos["agent_0"]
    print(f"observation of agent_0: {obs['agent_0'].tolist()}")
    print(f"return (change of mean degree): {total:+.3f}")
    print(f"edges lost: {info['edges_lost']}, connected: {info['connected']}")
    env = swarm_env.parallel_env(n_agents=8, max_cycles=20, **instances())
    obs, _ = env.reset(seed=0)
    print(f"Nearest(k=3) of agent_0 at the start: {np.round(obs['agent_0'], 3).tolist()}")
    try:
        returns = vec_env_returns()
    except ImportError:  # the vector env needs the train extra (Stable-Baselines3)
        returns = None
    if returns is not None:
        print(f"vector env, mean displacement after 10 rounds: {returns.mean():.3f} V")
    spread = spread_by_size("circling", (6, 12), runs=10, rounds=100, seed=0)
    print(
        "circling, median final diameter: "
        + ", ".join(f"N = {n}: {d:.3f} V" for n, d in spread["median"].items())
    )


if __name__ == "__main__":
    main()
