"""What the components of an episode share: a name, equality by value, one registration rule.

A component is a reward (``swarm_env.task.rewards``), a penalty (``swarm_env.task.penalties``),
an observation encoding (``swarm_env.task.observations``), an action type
(``swarm_env.task.actions``) or a start topology (``swarm_env.task.topologies``). Every registry
maps a name to a class (``register``: each ``register_*`` takes the class and is a class
decorator too). Each option that selects one (``reward=``, ``penalty=``, ``obs_mode=``,
``action_type=``, ``topology=``) takes a registered name, which the options build once
(``resolve``, ``build``: ``cls.from_options(options)`` where the class reads options, else
``cls()``, the class with its defaults), or an instance, which keeps its own parameters.

Two components are equal when they are of the same class with the same parameters (their public
attributes), so options holding instances stay equal to themselves after a pickle, as they travel
to worker processes. A reward reads the swarms it measures from one ``Context``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env import checks

__all__ = ["Component", "Context", "build", "check_choice", "register", "resolve"]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.shape(a) == np.shape(b) and bool(np.array_equal(a, b))
    return bool(a == b)


class Component:
    """The base of rewards, penalties, encodings and action types.

    A subclass sets ``name`` and is registered (the class) with its kind's ``register_*``.
    Instances compare equal by class and ``params``.

    Attributes:
        name: the option's value that selects the registered class.
    """

    name = "component"

    def params(self) -> dict[str, Any]:
        """The parameters that make this component what it is.

        Returns:
            Its public attributes (those set in its constructor) by name; a private one
            (``_cache``) is not one.
        """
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


def build(cls: type, options: Any = None) -> Any:
    """An instance of the registered class ``cls``: ``cls.from_options(options)`` where the
    class reads options (encodings, action types), else ``cls()`` (its defaults).

    Args:
        cls: a class of a registry (a ``Component`` or ``Topology`` subclass).
        options: the ``EnvOptions`` (or any object with the fields ``from_options`` reads).

    Returns:
        The component the name of ``cls`` selects.
    """
    from_options = getattr(cls, "from_options", None)
    if from_options is not None and options is not None:
        return from_options(options)
    return cls()


def register(registry: dict, cls: Any, base: type, kind: str) -> Any:
    """Add the class ``cls`` to ``registry`` under its ``name``: the one rule of every registry
    (rewards, penalties, encodings, action types, topologies; the policies of ``baselines``).

    Args:
        registry: the registry (a dict of classes by name).
        cls: a subclass of ``base`` with a ``name`` of its own.
        base: the base class of the registry's members.
        kind: what a member is called in errors (``"reward"``).

    Returns:
        ``cls`` itself, so that ``register_*`` is a class decorator too.

    Raises:
        ValueError: ``cls`` is not a subclass of ``base`` (an instance is given to the option
            directly, not registered), has no string name, or its name is taken.
    """
    if not (isinstance(cls, type) and issubclass(cls, base)):
        what = (
            f"an instance of {type(cls).__name__} (give an instance to the option directly, "
            "or register its class)"
            if isinstance(cls, base)
            else checks.shown(cls)
        )
        raise ValueError(f"register_{kind.split()[0]} takes a {base.__name__} subclass, got {what}")
    name: Any = getattr(cls, "name", None)  # checks.register refuses a name that is no string
    return checks.register(registry, name, cls, kind)


def resolve(option: str, value: Any, registry: dict, base: type, options: Any = None) -> Any:
    """The component an option's value selects.

    Args:
        option: the option's name, for the error.
        value: an instance of ``base`` (returned as it is) or a name of ``registry``.
        registry: the classes by name.
        base: the base class of the registry's members.
        options: what a registered class is built from (``build``).

    Returns:
        ``value`` itself, or the registered class built from ``options``.

    Raises:
        ValueError: ``value`` is neither, naming ``option`` and the choices.
    """
    check_choice(option, value, registry, base)
    return value if isinstance(value, base) else build(registry[value], options)


def check_choice(option: str, value: Any, registry: dict, base: type) -> None:
    """Check that an option's value selects a component, building nothing.

    Args:
        option: the option's name, for the error.
        value: an instance of ``base`` or a name of ``registry``.
        registry: the classes by name.
        base: the base class of the registry's members.

    Raises:
        ValueError: ``value`` is neither, naming ``option`` and the choices.
    """
    if isinstance(value, base) or (isinstance(value, str) and value in registry):
        return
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
