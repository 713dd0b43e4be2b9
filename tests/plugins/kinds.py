"""One component of each kind, defined outside the package and registered as classes (each
``register_*`` used as a class decorator). ``tests/test_plugins.py`` imports this file by path
and removes the names again."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from swarm_env.task.actions import ActionType, register_action
from swarm_env.task.observations import Encoding, register_encoding
from swarm_env.task.penalties import Penalty, register_penalty
from swarm_env.task.rewards import Reward, register_reward
from swarm_env.task.topologies import Topology, register_topology


@register_reward
class MeanFarthest(Reward):
    """The swarm's mean farthest range, in V (what the agents sense)."""

    name = "plugin_mean_farthest"

    def measure(self, ctx):
        return ctx.view.farthest.mean(axis=1) / ctx.visibility


@register_encoding
class CountAndFarthest(Encoding):
    """``[c, f]``: the neighbour count over ``n - 1`` and the farthest range over V."""

    name = "plugin_count_farthest"

    def __init__(self, scale: float = 1.0):
        self.scale = scale
        super().__init__(low=np.zeros(2), high=np.full(2, scale))

    def frames(self, view, visibility):
        n = view.farthest.shape[1]
        out = np.empty(view.farthest.shape + (2,), dtype=np.float32)
        out[..., 0] = self.scale * view.n_neighbors / (n - 1.0)
        out[..., 1] = self.scale * view.farthest / visibility
        return out


@register_topology
@dataclass(frozen=True)
class Cluster(Topology):
    """Uniform in a square of half-side ``half`` V: complete for ``half <= 0.35``."""

    name: str = "plugin_cluster"
    half: float = 0.3

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        return rng.uniform(-self.half, self.half, (batch, n_agents, dim)) * visibility


@register_penalty
class Isolated(Penalty):
    """The agents without a neighbour, once per round."""

    name = "plugin_isolated"
    summary = "every agent without a neighbour, every round"

    def charge(self, state, result, per_agent):
        alone = (state.degrees == 0).astype(np.float64)
        return alone if per_agent else alone.sum(axis=1)


@register_action
class Raw(ActionType):
    """``Box(-1, 1, (dim,))`` decoded as it is, unchecked: the engine checks it."""

    name = "plugin_raw"

    def space(self):
        return spaces.Box(-1.0, 1.0, (self.dim,), dtype=np.float32)

    def stack(self, values, agents):
        return np.asarray(values, dtype=np.float64).reshape(len(agents), self.dim)

    def decode(self, actions, name=None):
        return np.asarray(actions, dtype=np.float64)
