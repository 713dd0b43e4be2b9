"""Rewards: each a change over one round of a measured quantity, so a return telescopes.

A reward is a ``Reward``: the ``reward=`` option takes one (an instance) or the name of one
registered in ``REWARDS``. It measures a quantity of a batch of swarms from one ``Context``
(``measure``: one value per swarm, or per agent when ``per_agent``); the engine hands each agent
the change of that quantity over the round, so an episode's return is the final minus the
initial value. A reward that remembers something of the episode declares its own state
(``new_state``, started by ``reset`` for the swarms that begin an episode): the engine keeps it
in the swarms' state without knowing what it is. Adding one is a class (``docs/extending.md``).

================  =========  ======================================================================
name              per agent  quantity
================  =========  ======================================================================
``diameter``      no         the normalised diameter: the largest pairwise range over V
``tree_stretch``  no         the mean length, in V, of the edges of the spanning tree of the
                             initial graph (BFS from agent 0, ``metrics.spanning_tree``; the
                             tree is the reward's own state)
``local``         yes        the agent's mean range, in V, to the neighbours visible at the time
                             (the neighbour set itself may grow between the two rounds)
================  =========  ======================================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env.sim import metrics
from swarm_env.task.component import Component, Context

__all__ = [
    "PENALTIES",
    "REWARDS",
    "Diameter",
    "LocalSpread",
    "Reward",
    "TreeStretch",
    "register_reward",
]


class Reward(Component):
    """A measured quantity whose change over a round is the reward.

    Subclasses set ``name`` and ``per_agent`` and give ``measure``; one with a state of its own
    (something it remembers from the start of an episode) gives ``new_state`` and ``reset``
    too. A reward is one object for every swarm: what differs per swarm is in that state.

    Attributes:
        name: the ``reward=`` option that selects it once registered (``register_reward``).
        per_agent: ``measure`` gives ``(b, n)`` (each agent its own), else ``(b,)``.
    """

    name = "reward"
    per_agent = False

    def new_state(self, num_swarms: int, options: Any) -> Any:
        """This reward's own state for ``num_swarms`` swarms of the ``EnvOptions`` ``options``
        (kept by the engine in ``SwarmState.reward_state``, copied with it; usually arrays,
        batch-first); None (the default) for none."""
        return None

    def reset(self, ctx: Context) -> None:
        """Start the episodes of the swarms of ``ctx`` (rows ``ctx.swarms`` of ``ctx.state``)
        from their start (``ctx.positions``, ``ctx.view``). The default has nothing to do."""

    def measure(self, ctx: Context) -> np.ndarray:
        """The quantity for the swarms of ``ctx``: ``(b,)``, or ``(b, n)`` when ``per_agent``.
        It may be an array the engine owns (the ``ctx.diameter`` itself): the engine copies it."""
        raise NotImplementedError


class Diameter(Reward):
    name = "diameter"

    def measure(self, ctx):
        return ctx.diameter


class TreeStretch(Reward):
    """Its state: the spanning tree of each swarm's initial graph, ``(B, n - 1, 2)`` edges."""

    name = "tree_stretch"

    def new_state(self, num_swarms, options):
        return np.zeros((num_swarms, options.n_agents - 1, 2), dtype=np.int64)

    def reset(self, ctx):
        ctx.state[ctx.swarms] = metrics.spanning_tree(ctx.positions, ctx.visibility)

    def measure(self, ctx):
        tree = ctx.state[ctx.swarms]
        return metrics.tree_lengths(ctx.positions, tree).mean(axis=1) / ctx.visibility


class LocalSpread(Reward):
    name = "local"
    per_agent = True

    def measure(self, ctx):
        view = ctx.view  # each view sums in its own order (the bits of the all-pairs sum kept)
        return view.range_sums() / np.maximum(view.n_neighbors, 1) / ctx.visibility


PENALTIES = ("losses", "net_losses", "disconnected")
"""What ``loss_penalty`` charges (the ``penalty`` option), where edges can be lost: every edge
lost in the round; the growth of the start's edges that are missing (a re-formed edge pays its
loss back, so an edge flickering at the boundary costs nothing); every round the graph is
disconnected. Per agent with a per-agent reward (its own edges; disconnection charges every
agent), else per swarm."""

REWARDS: dict[str, Reward] = {}
"""Rewards by name: the values of the ``reward`` option."""


def register_reward(reward: Reward) -> Reward:
    """Add ``reward`` (an instance) to ``REWARDS`` under its ``name`` (ValueError if the name is
    taken); ``reward="name"`` then selects it."""
    if not isinstance(reward, Reward):
        raise ValueError(f"register_reward takes a Reward instance, got {reward!r}")
    return checks.register(REWARDS, reward.name, reward, "reward")


for _reward in (Diameter(), TreeStretch(), LocalSpread()):
    register_reward(_reward)
