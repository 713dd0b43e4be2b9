"""The options of the environment, validated once and shared by every adapter.

``EnvOptions`` is a frozen dataclass holding everything that defines an episode: the model (agents,
visibility radius, dimension, tolerance band), the start (topology), its length, and the rules a
learner sees (observation encoding, action type, reward). The PettingZoo environment, the vector
environment and the engine under both take exactly these keywords; ``EnvOptions.from_kwargs``
turns keywords into options, a TypeError for an unknown keyword and a ValueError naming the
option and what it accepts for a bad value. Lengths are in world units (the units of
``visibility``) unless stated.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import uses_grid, validate_visibility
from swarm_env.sim.dynamics import Dynamics
from swarm_env.task.actions import ACTIONS, ActionType
from swarm_env.task.component import resolve
from swarm_env.task.observations import OBSERVATIONS, Encoding
from swarm_env.task.rewards import REWARDS, Reward
from swarm_env.task.topologies import TOPOLOGIES, Topology, check_sampling, get_topology

__all__ = ["LARGE_SWARM_SLOTS", "MIXED", "Components", "EnvOptions"]

MIXED = "mixed"
"""The ``topology`` that draws one of the possible named classes per episode."""

LARGE_SWARM_SLOTS = 64
"""The default ``max_neighbors`` of a large swarm (from ``core.GRID_MIN_AGENTS`` agents; below it
the default is every neighbour, ``n_agents - 1``): the ``sorted`` observation keeps the farthest
64 ranges, so it is never thousands of numbers by default."""

MAX_PADDED_SLOTS = 1024
"""``max_neighbors`` may exceed ``n_agents - 1`` (the extra slots always padding) up to this many:
swarms of several sizes then share one observation size (``swarm_env.envs.sb3.MixedSizeVecEnv``)."""


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool if it is one (numpy's included); ValueError naming ``name`` if not."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


@dataclass(frozen=True)
class Components:
    """The components of an episode, resolved once from the options: what the engine uses.

    Attributes:
        topologies: the classes a start is drawn from (one; several for ``"mixed"``), each
            drawing its candidates by the ``sampling`` option.
        encoding: the observation encoding (``obs_mode``).
        action: the action type (``action_type``), for the options' ``dim``.
        reward: the reward (``reward``).
    """

    topologies: tuple[Topology, ...]
    encoding: Encoding
    action: ActionType
    reward: Reward


@dataclass(frozen=True)
class EnvOptions:
    """Every option of an episode. See ``swarm_env.envs.pettingzoo.RangeOnlyDispersion`` for each.

    Build with ``EnvOptions.from_kwargs(**kwargs)`` (validates) or ``EnvOptions()`` (defaults);
    ``max_neighbors`` is resolved (``None`` becomes ``n_agents - 1``).

    The components (``topology``, ``obs_mode``, ``action_type``, ``reward``) are each a
    registered name or an instance (a ``Topology``, an ``Encoding``, an ``ActionType`` for the
    options' ``dim``, a ``Reward``); the fields keep what was given (names stay names, for YAML
    and the command line) and ``components`` holds them resolved, once. Options compare equal
    when their fields do (instances by class and parameters, so a pickled copy is equal).
    """

    n_agents: int = 10
    visibility: float = 1.0
    dim: int = 2
    topology: str | Topology = "sparse"
    sampling: str = "disk"
    max_cycles: int = 200
    obs_mode: str | Encoding = "sorted"
    max_neighbors: int | None = None
    bins: int = 16
    history: int = 0
    action_type: str | ActionType = "vector"
    n_directions: int = 8
    compass: bool = False
    reward: str | Reward = "diameter"
    band_margin: float = DEFAULT_BAND.margin
    band_lock: float = DEFAULT_BAND.lock
    range_noise: float = 0.0
    noise_model: str = "gaussian"
    noise_margin: float = 0.0
    activation: float | str = 1.0
    shield: bool = True
    max_step: float | None = None
    loss_penalty: float = 0.0
    band: ToleranceBand = field(init=False, repr=False, compare=False)
    dynamics: Dynamics = field(init=False, repr=False, compare=False)
    components: Components = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the checked values replace the given ones
        set_(self, "n_agents", checks.integer("n_agents", self.n_agents, 2))
        set_(self, "visibility", validate_visibility(self.visibility))
        dim = self.dim
        if not isinstance(dim, numbers.Integral) or isinstance(dim, bool) or dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3 (an integer), got {dim!r}")
        set_(self, "dim", int(dim))
        check_sampling(self.sampling)
        topologies = tuple(self._topologies())  # checks the topology and that it holds n_agents
        set_(self, "max_cycles", checks.integer("max_cycles", self.max_cycles, 1))
        slots = self.max_neighbors
        if slots is None:  # every neighbour in a small swarm, the farthest 64 in a large one
            slots = self.n_agents - 1
            if uses_grid(self.n_agents, self.dim):
                slots = min(slots, LARGE_SWARM_SLOTS)
        # More slots than neighbours pad every frame: one frame size for swarms of several sizes.
        top = max(self.n_agents - 1, MAX_PADDED_SLOTS)
        set_(self, "max_neighbors", checks.integer("max_neighbors", slots, 1, top))
        set_(self, "bins", checks.integer("bins", self.bins, 1))
        # After max_neighbors and bins, which a registered encoding may read (building one
        # allocates nothing of its frame's size: the memory is checked below).
        encoding = resolve("obs_mode", self.obs_mode, OBSERVATIONS, Encoding, self._build)
        set_(self, "history", checks.integer("history", self.history, 0))
        if not isinstance(self.action_type, ActionType):
            resolve("action_type", self.action_type, ACTIONS, ActionType)  # the name first
        set_(self, "n_directions", checks.integer("n_directions", self.n_directions, 1))
        action = resolve("action_type", self.action_type, ACTIONS, ActionType, self._build)
        type(action).check_dim(self.dim)
        if action.dim != self.dim:
            raise ValueError(
                f"action_type {action!r} acts in dim = {action.dim}, the options' dim is {self.dim}"
            )
        set_(self, "compass", flag("compass", self.compass))
        reward = resolve("reward", self.reward, REWARDS, Reward)
        set_(self, "components", Components(topologies, encoding, action, reward))
        try:
            band = ToleranceBand(margin=self.band_margin, lock=self.band_lock)
        except ValueError as err:
            raise ValueError(f"band_margin / band_lock: {err}") from None
        set_(self, "band", band)
        dynamics = Dynamics(**{name: getattr(self, name) for name in Dynamics.names()})
        for name, value in dynamics.options().items():
            set_(self, name, value)
        set_(self, "dynamics", dynamics)
        set_(self, "loss_penalty", checks.nonnegative("loss_penalty", self.loss_penalty))
        if self.loss_penalty > 0.0 and dynamics.exact:
            raise ValueError(
                "loss_penalty has no effect: with exact ranges and the shield on no edge is ever "
                "lost; give range_noise > 0 or shield=False"
            )
        self.check_memory()

    def _build(self, cls: type) -> Any:
        """A registered component class built from these options (``cls.from_options``)."""
        return cls.from_options(self)

    def observation_size(self) -> int:
        """The length of one agent's observation: ``history + 1`` frames of the encoding
        (``max_neighbors + 1`` numbers for ``sorted``, ``bins + 2`` for ``histogram``) and
        ``history`` past requests."""
        frame = self.components.encoding.frame_size
        return frame * (self.history + 1) + self.history * self.dim

    def memory(self) -> int:
        """Estimated bytes one swarm of these options holds: per agent a few float32 copies of
        its observation (the frames, the history, the dict a step returns, the space's bounds)
        and its neighbour lists; the all-pairs range matrices below the grid's size."""
        n = self.n_agents
        per_agent = 8 * 4 * self.observation_size() + 24 * 8 * self.dim
        pairs = 0 if uses_grid(n, self.dim) else 6 * 8 * n * n
        neighbours = 16 * n * min(n - 1, 32)  # index and range of about 8 to 32 neighbours
        return n * per_agent + pairs + neighbours

    def check_memory(self) -> None:
        """ValueError naming the sizes if one swarm of these options would not fit in the memory
        available now (``bins=10**9`` would allocate gigabytes before any other refusal)."""
        from swarm_env.memory import check_fits

        what = f"an environment of n_agents={self.n_agents}"
        if self.obs_mode == "histogram":
            what += f", bins={self.bins}"
        elif self.obs_mode == "sorted":
            what += f", max_neighbors={self.max_neighbors}"
        else:
            what += f", obs_mode={self.obs_mode!r} ({self.components.encoding.frame_size} a frame)"
        check_fits(self.memory(), what + f" and history={self.history}")

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvOptions:
        """Options from keywords; TypeError naming an unknown keyword, ValueError a bad value."""
        known = cls.keywords()
        unknown = sorted(set(kwargs) - set(known))
        if unknown:
            raise TypeError(
                f"unknown option(s) {', '.join(map(repr, unknown))}; the options are "
                f"{', '.join(known)}"
            )
        return cls(**kwargs)

    @classmethod
    def keywords(cls) -> tuple[str, ...]:
        """The option names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)

    def as_dict(self) -> dict[str, Any]:
        """The options as keywords (``from_kwargs(**o.as_dict()) == o``)."""
        return {name: getattr(self, name) for name in self.keywords()}

    def replace(self, **changes: Any) -> EnvOptions:
        """A copy with ``changes`` applied and validated (``max_neighbors`` re-resolved when
        ``n_agents`` changes and ``max_neighbors`` is not given)."""
        values = self.as_dict()
        if "n_agents" in changes and "max_neighbors" not in changes:
            values["max_neighbors"] = None
        values.update(changes)
        return type(self).from_kwargs(**values)

    def _topologies(self) -> list[Topology]:
        """The classes a start is drawn from: one, or every named class that can hold
        ``n_agents`` for ``"mixed"`` (one drawn uniformly per episode), each drawing its
        candidates by ``sampling``."""
        if self.topology == MIXED:
            out = []
            for candidate in TOPOLOGIES.values():
                if not candidate.in_mixed:
                    continue
                try:
                    candidate.check(self.n_agents)
                except ValueError:
                    continue
                out.append(candidate.with_sampling(self.sampling))
            return out
        if not isinstance(self.topology, (str, Topology)):
            raise ValueError(
                f"topology must be one of {', '.join(TOPOLOGIES)}, '{MIXED}' or a Topology; "
                f"got {self.topology!r}"
            )
        try:
            chosen = get_topology(self.topology)
        except ValueError as err:
            raise ValueError(f"topology: {err} or '{MIXED}'") from None
        chosen.check(self.n_agents)
        try:
            return [chosen.with_sampling(self.sampling)]
        except ValueError as err:
            raise ValueError(f"sampling: {err}") from None
