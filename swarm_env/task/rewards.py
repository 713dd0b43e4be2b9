"""Rewards: each a change over one round of a measured quantity, so a return telescopes.

A reward is a ``Reward``: the ``reward=`` option takes one (an instance) or the name of a class
registered in ``REWARDS`` (``register_reward``). It measures a quantity of a batch of swarms from
one ``Context`` (``measure``: one value per swarm, or per agent when ``per_agent``); the engine
hands each agent the change of that quantity over the round, so an episode's return is the final
minus the initial value. A reward that remembers something of the episode declares its own state
(``new_state``, started by ``reset`` for the swarms that begin an episode): the engine keeps it
in the swarms' state without knowing what it is. Adding one is a class (``docs/extending.md``);
what ``loss_penalty`` charges is a ``Penalty`` (``swarm_env.task.penalties``).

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

from swarm_env.sim import metrics
from swarm_env.task.component import Component, Context, register

__all__ = [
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
    Registered by name (``register_reward``), it is built with its defaults.

    Attributes:
        name: the ``reward=`` option that selects it once registered (``register_reward``).
        per_agent: ``measure`` gives ``(b, n)`` (each agent its own), else ``(b,)``.
    """

    name = "reward"
    per_agent = False

    def new_state(self, num_swarms: int, options: Any) -> Any:
        """This reward's own state, kept by the engine in ``SwarmState.reward_state``.

        Args:
            num_swarms: the swarms of the state.
            options: the ``EnvOptions`` of the episode.

        Returns:
            Anything the engine copies with the state (usually arrays, batch-first); None (the
            default) for none.
        """
        return None

    def reset(self, ctx: Context) -> None:
        """Start the episodes of the swarms of ``ctx``; the default has nothing to do.

        Args:
            ctx: the swarms that start (rows ``ctx.swarms`` of ``ctx.state``), at their start
                (``ctx.positions``, ``ctx.view``).
        """

    def measure(self, ctx: Context) -> np.ndarray:
        """The quantity for the swarms of ``ctx``.

        Args:
            ctx: the swarms measured.

        Returns:
            ``(b,)``, or ``(b, n)`` when ``per_agent``. It may be an array the engine owns (the
            ``ctx.diameter`` itself): the engine copies it.
        """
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


REWARDS: dict[str, type[Reward]] = {}
"""Reward classes by name: the values of the ``reward`` option."""


def register_reward(cls: type[Reward]) -> type[Reward]:
    """Add a reward class to ``REWARDS`` under its ``name``; a class decorator too.

    ``reward="name"`` then builds it with its defaults (``cls()``, or ``cls.from_options``
    where the class defines one); an instance given as ``reward=`` keeps its own parameters.

    Args:
        cls: a ``Reward`` subclass.

    Returns:
        ``cls``.

    Raises:
        ValueError: ``cls`` is not a ``Reward`` subclass, or its name is taken.
    """
    return register(REWARDS, cls, Reward, "reward")


for _cls in (Diameter, TreeStretch, LocalSpread):
    register_reward(_cls)
