"""Penalties: what ``loss_penalty`` charges each round, where edges can be lost.

A penalty is a ``Penalty``: the ``penalty=`` option takes the name of a class registered in
``PENALTIES`` (``register_penalty``) or an instance. Each round the engine subtracts
``loss_penalty`` times its ``charge`` from the reward, in the reward's shape: per agent with a
per-agent reward, else per swarm.

================  ==================================================================================
name              charge
================  ==================================================================================
``losses``        every edge lost in the round (a re-formed edge is free)
``net_losses``    the growth of the start's edges that are missing (a re-formed edge pays its loss
                  back, so an edge flickering at the boundary costs nothing)
``disconnected``  1 for every round the visibility graph is disconnected (every agent, if per agent)
================  ==================================================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env.task.component import Component, register

__all__ = [
    "PENALTIES",
    "Disconnected",
    "Losses",
    "NetLosses",
    "Penalty",
    "penalty_help",
    "register_penalty",
]


class Penalty(Component):
    """What ``loss_penalty`` charges a round: a count per swarm, or per agent.

    A subclass sets ``name`` and ``summary`` and gives ``charge``. Registered by name
    (``register_penalty``), it is built with its defaults (``cls()``).

    Attributes:
        name: the ``penalty=`` option that selects it once registered.
        summary: what it charges, in words (the option's help lists it).
    """

    name = "penalty"
    summary = ""

    def charge(self, state: Any, result: Any, per_agent: bool) -> np.ndarray:
        """The charge of the round just made, once per round.

        Args:
            state: the engine's ``SwarmState`` after the round: ``edges``, ``degrees``,
                ``agent_losses``, ``connected``, ``start_edges`` and ``missing`` (the
                penalty's own counter, which it may update in place).
            result: the round's ``core.StepResult`` (``edges_lost``, ``edges_gained``).
            per_agent: the reward is per agent.

        Returns:
            ``(B, n)`` (or broadcastable to it) when ``per_agent``, else ``(B,)``.
        """
        raise NotImplementedError


class Losses(Penalty):
    name = "losses"
    summary = "every edge lost in the round (a re-formed edge is free)"

    def charge(self, state, result, per_agent):
        return state.agent_losses if per_agent else result.edges_lost


class NetLosses(Penalty):
    """The growth of the start's edges now missing (negative when an edge re-forms), so a run's
    charges sum to the edges missing at its end, however often one flickered."""

    name = "net_losses"
    summary = (
        "the growth of the edges missing below the start's count (a re-formed edge pays its "
        "loss back)"
    )

    def charge(self, state, result, per_agent):
        now = state.degrees if per_agent else state.edges
        missing = np.maximum(state.start_edges - now, 0)
        charge = missing - state.missing
        state.missing[...] = missing
        return charge


class Disconnected(Penalty):
    name = "disconnected"
    summary = "every round the visibility graph is disconnected"

    def charge(self, state, result, per_agent):
        cut = (~state.connected).astype(np.float64)
        return cut[:, None] if per_agent else cut


PENALTIES: dict[str, type[Penalty]] = {}
"""Penalty classes by name: the values of the ``penalty`` option."""


def register_penalty(cls: type[Penalty]) -> type[Penalty]:
    """Add a penalty class to ``PENALTIES`` under its ``name``; a class decorator too.

    Args:
        cls: a ``Penalty`` subclass.

    Returns:
        ``cls``.

    Raises:
        ValueError: ``cls`` is not a ``Penalty`` subclass, or its name is taken.
    """
    return register(PENALTIES, cls, Penalty, "penalty")


for _cls in (Losses, NetLosses, Disconnected):
    register_penalty(_cls)


def penalty_help() -> str:
    """The ``penalty`` option's help: each registered penalty and what it charges."""
    return "what loss_penalty charges: " + "; ".join(
        f"{name!r} {cls.summary}" for name, cls in PENALTIES.items()
    )
