"""Rewards: each a change over one round of a measured quantity, so a return telescopes.

A reward is a ``Reward`` subclass registered by name in ``REWARDS``. It measures a quantity of a
batch of swarms (``measure``: one value per swarm, or per agent when ``per_agent``); the engine
hands each agent the change of that quantity over the round, so an episode's return is the final
minus the initial value. Adding one is a class and a line here (``docs/extending.md``).

================  =========  ======================================================================
name              per agent  quantity
================  =========  ======================================================================
``diameter``      no         the normalised diameter: the largest pairwise range over V
``tree_stretch``  no         the mean length, in V, of the edges of the spanning tree of the
                             initial graph (BFS from agent 0, ``metrics.spanning_tree``)
``local``         yes        the agent's mean range, in V, to the neighbours visible at the time
                             (the neighbour set itself may grow between the two rounds)
================  =========  ======================================================================
"""

from __future__ import annotations

import numpy as np

from swarm_env import checks
from swarm_env.sim import metrics
from swarm_env.sim.core import RangeView, SparseView

__all__ = ["REWARDS", "Diameter", "LocalSpread", "Reward", "TreeStretch", "register_reward"]


class Reward:
    """A measured quantity whose change over a round is the reward.

    Attributes:
        name: the ``reward=`` option that selects it.
        per_agent: ``measure`` gives ``(batch, n)`` (each agent its own), else ``(batch,)``.
        uses_tree: needs the spanning tree of the initial graph (the engine keeps it).
    """

    name = "reward"
    per_agent = False
    uses_tree = False

    def measure(
        self,
        positions: np.ndarray,
        view: RangeView | SparseView,
        diameter: np.ndarray,
        tree: np.ndarray | None,
        visibility: float,
    ) -> np.ndarray:
        """The quantity for swarms ``positions`` ``(batch, n, dim)`` with their range ``view``
        and normalised ``diameter`` ``(batch,)``, already computed by the engine."""
        raise NotImplementedError


class Diameter(Reward):
    name = "diameter"

    def measure(self, positions, view, diameter, tree, visibility):
        return diameter


class TreeStretch(Reward):
    name = "tree_stretch"
    uses_tree = True

    def measure(self, positions, view, diameter, tree, visibility):
        return metrics.tree_lengths(positions, tree).mean(axis=1) / visibility


class LocalSpread(Reward):
    name = "local"
    per_agent = True

    def measure(self, positions, view, diameter, tree, visibility):
        return view.range_sums() / np.maximum(view.n_neighbors, 1) / visibility


REWARDS: dict[str, Reward] = {}
"""Rewards by name: the values of the ``reward`` option."""


def register_reward(reward: Reward) -> Reward:
    """Add ``reward`` to ``REWARDS`` under its ``name`` (ValueError if the name is taken)."""
    return checks.register(REWARDS, reward.name, reward, "reward")


for _reward in (Diameter(), TreeStretch(), LocalSpread()):
    register_reward(_reward)
