"""Extending swarm-env: a new reward, observation encoding, action type, topology and policy.

    python examples/extending.py

Each extension is a class and one registration call; after it, the name works wherever the
built-in ones do (``swarm_env.parallel_env(reward=...)``, the vector env, ``evaluate``). The
README's "Extending" section says where each kind lives; ``tests/test_extending.py`` runs this
file and checks what it prints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import swarm_env
from swarm_env.actions import ActionType, register_action
from swarm_env.observations import Encoding, register_encoding
from swarm_env.rewards import Reward, register_reward
from swarm_env.topologies import Topology, register_topology


# -- a reward: the change of the mean number of neighbours per agent (team reward) ------------
class MeanDegree(Reward):
    name = "mean_degree"

    def measure(self, positions, view, diameter, tree, visibility):
        return view.n_neighbors.mean(axis=1)


# -- an observation encoding: the nearest range and the neighbour count -------------------------
class Nearest(Encoding):
    name = "nearest"

    def __init__(self, n_agents: int):
        super().__init__(n_agents, low=np.zeros(2), high=np.ones(2))

    def frames(self, view, visibility):
        batch, n = view.farthest.shape
        ranges = np.where(view.visible, view.ranges, np.inf).min(axis=2)
        nearest = np.where(view.n_neighbors > 0, ranges / visibility, 0.0)
        count = view.n_neighbors / (n - 1.0)
        return np.stack([nearest, count], axis=-1).astype(np.float32)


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


# -- a topology: agents on a circle, neighbours 0.8 V apart -------------------------------------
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


def register_all() -> None:
    """Register the four extensions (once per process)."""
    from swarm_env.actions import ACTIONS
    from swarm_env.observations import OBSERVATIONS
    from swarm_env.rewards import REWARDS
    from swarm_env.topologies import TOPOLOGIES

    if "mean_degree" not in REWARDS:
        register_reward(MeanDegree())
    if "nearest" not in OBSERVATIONS:
        register_encoding(Nearest)
    if "throttle" not in ACTIONS:
        register_action(Throttle)
    if "ring" not in TOPOLOGIES:
        register_topology(Ring())


def main() -> None:
    register_all()
    env = swarm_env.parallel_env(
        n_agents=8, topology="ring", obs_mode="nearest", action_type="throttle",
        reward="mean_degree", max_cycles=20,
    )  # fmt: skip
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


if __name__ == "__main__":
    main()
