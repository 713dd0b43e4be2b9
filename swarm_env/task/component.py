"""What the components of an episode share: a name, equality by value, and one context to read.

A component is a reward (``swarm_env.task.rewards``), an observation encoding
(``swarm_env.task.observations``), an action type (``swarm_env.task.actions``) or a start
topology (``swarm_env.task.topologies``). Each option that selects one (``reward=``,
``obs_mode=``, ``action_type=``, ``topology=``) takes a registered name or an instance, and the
options resolve it once (``resolve``, from ``swarm_env.options.EnvOptions``).

Two components are equal when they are of the same class with the same parameters (their public
attributes), so options holding instances stay equal to themselves after a pickle, as they travel
to worker processes. A reward reads the swarms it measures from one ``Context``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env import checks

__all__ = ["Component", "Context", "resolve"]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    return bool(a == b)


class Component:
    """The base of rewards, encodings and action types: a ``name`` (the option's value that
    selects a registered one) and equality by class and ``params``."""

    name = "component"

    def params(self) -> dict[str, Any]:
        """The parameters that make this component what it is: its public attributes (those set
        in its constructor); a private one (``_cache``) is not one."""
        return {k: v for k, v in vars(self).items() if not k.startswith("_")}

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        a, b = self.params(), other.params()
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)

    def __hash__(self) -> int:
        return hash((type(self), self.name))

    def __repr__(self) -> str:
        shown = (f"{k}={v!r}" for k, v in self.params().items() if not isinstance(v, np.ndarray))
        return f"{type(self).__name__}({', '.join(shown)})"


def resolve(option: str, value: Any, registry: dict, base: type, build=None) -> Any:
    """The component ``value`` names in ``registry``, or ``value`` itself if it is an instance
    of ``base``; ``build(registered)`` makes the instance from a registered entry (a class, for
    the registries of classes). ValueError naming ``option`` and the choices otherwise."""
    if isinstance(value, base):
        return value
    if isinstance(value, str) and value in registry:
        found = registry[value]
        return found if build is None else build(found)
    raise ValueError(
        f"{option} must be one of {', '.join(map(repr, registry))} or an instance of "
        f"{base.__name__}; "
        f"got {checks.shown(value)}"
    )


@dataclass(slots=True)
class Context:
    """What a reward reads of a batch of swarms: every swarm of a state (a round), or the
    swarms being reset.

    Attributes:
        positions: ``(b, n, dim)`` float64, world units.
        view: the range view of ``positions``: what the agents sense (``core.RangeView``, or
            for large swarms ``core.SparseView``, neighbour lists).
        diameter: ``(b,)`` the largest pairwise range over V.
        visibility: V, world units.
        options: the ``EnvOptions`` of the episode.
        swarms: the rows of the state these swarms are (``slice(None)``: all of them, in a
            round; indices at a reset): index a component's own state with it.
        state: the component's own state, for the whole batch (what its ``new_state`` made),
            or None.
    """

    positions: np.ndarray
    view: Any
    diameter: np.ndarray
    visibility: float
    options: Any
    swarms: Any
    state: Any = None
