"""The options of the environment, validated once and shared by every adapter.

``EnvOptions`` is a frozen dataclass holding everything that defines an episode: the model (agents,
visibility radius, dimension, tolerance band), the start (topology), its length, and the rules a
learner sees (observation encoding, action type, reward). The PettingZoo environment, the vector
environment and the engine under both take exactly these keywords; ``EnvOptions.from_kwargs``
turns keywords into options, a TypeError for an unknown keyword and a ValueError naming the
option and what it accepts for a bad value. Lengths are in world units (the units of
``visibility``) unless stated.

Each option is declared once, as a field with its default, its help text and its bounds
(``option``, ``Option``). The declaration is the one source of what the others show: the
signature and the docstring of ``swarm_env.parallel_env``, the keys of a training config's
``env:`` block, the help of the CLI flags that set options, and (checked by a test) the table of
options in ``docs/environment.md``. A new option is one field here and one row in that table.
"""

from __future__ import annotations

import dataclasses
import inspect
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env import memory as size_model
from swarm_env.sim.backend import BACKENDS, choose_backend
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import uses_grid, validate_visibility
from swarm_env.sim.dynamics import (
    MAX_NOISE_MARGIN,
    MAX_RANGE_NOISE,
    NOISE_MODELS,
    Dynamics,
)
from swarm_env.task.actions import ACTIONS, ActionType
from swarm_env.task.component import build, check_choice, resolve
from swarm_env.task.observations import OBSERVATIONS, Encoding
from swarm_env.task.penalties import PENALTIES, Penalty, penalty_help
from swarm_env.task.rewards import REWARDS, Reward
from swarm_env.task.topologies import (
    SAMPLINGS,
    TOPOLOGIES,
    Topology,
    check_sampling,
    get_topology,
)

__all__ = [
    "LARGE_SWARM_SLOTS",
    "MAX_LOSS_PENALTY",
    "MIXED",
    "Components",
    "EnvOptions",
    "Option",
    "option",
]

MIXED = "mixed"
"""The ``topology`` that draws one of the possible named classes per episode."""

LARGE_SWARM_SLOTS = 64
"""The default ``max_neighbors`` of a large swarm (from ``core.GRID_MIN_AGENTS`` agents; below it
the default is every neighbour, ``n_agents - 1``): the ``sorted`` observation keeps the farthest
64 ranges, so it is never thousands of numbers by default."""

MAX_COUNT = 2**63 - 1
"""The largest value of an integer option (``n_agents``, ``max_cycles``, ``bins``, ...): numpy's
int64. Memory refuses far less (``check_memory``); this bound keeps a 5000-digit integer from the
Python API a one-line ValueError like any other."""

MAX_LOSS_PENALTY = 1000.0
"""The largest ``loss_penalty``: the diameter reward moves by about 1 (units of V) a round at most,
so 1000 per edge already outweighs it a thousandfold; more only drowns the diameter's signal in
float32 rewards (and 1e308 overflows them to infinity)."""
_LOSS_WHY = (
    "the diameter reward changes by about 1 (units of V) a round at most, so a larger penalty "
    "only drowns it (and overflows float32 rewards)"
)

MAX_PADDED_SLOTS = 1024
"""``max_neighbors`` may exceed ``n_agents - 1`` (the extra slots always padding) up to this many:
swarms of several sizes then share one observation size (``swarm_env.envs.sb3.MixedSizeVecEnv``)."""


def _choice(name: str, value: Any, choices) -> Any:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(
            f"{name} must be one of {', '.join(map(repr, choices))}; got {checks.shown(value)}"
        )
    return value


def flag(name: str, value: Any) -> bool:
    """``value`` as a bool if it is one (numpy's included); ValueError naming ``name`` if not."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {checks.shown(value)}")
    return bool(value)


def _device(name: str, value: Any) -> str:
    """A torch device's name, checked for its form only (torch parses it, where chosen)."""
    if not isinstance(value, str) or not value.strip():
        raise ValueError(
            f"{name} must be a torch device name such as 'cpu' or 'cuda', got {checks.shown(value)}"
        )
    return value.strip()


def _dim(name: str, value: Any) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value not in (2, 3):
        raise ValueError(f"{name} must be 2 or 3 (an integer), got {checks.shown(value)}")
    return int(value)


@dataclass(frozen=True)
class Option:
    """The declaration of one option (``EnvOptions``): its help text and its bounds.

    ``low`` (an integer >= ``low``) and ``choices`` (one of these names) are the generic checks,
    and also what the CLI and the docs show. ``choices`` may be a registry (a dict): it is read
    when an option is checked, so a name registered later is accepted. ``check(name, value)``,
    where given, decides instead (returning the checked value, or a ValueError naming the
    option), with a message of its own; ``choices`` then only tells the CLI what it accepts. An
    option with none of them is checked by ``EnvOptions.__post_init__`` together with the
    options it depends on.
    """

    help: str
    low: int | None = None
    choices: Any = None
    check: Callable[[str, Any], Any] | None = None

    def validate(self, name: str, value: Any) -> Any:
        """``value`` checked against the declared bounds (unchanged if none is declared)."""
        if self.check is not None:
            return self.check(name, value)
        if self.low is not None:
            value = checks.integer(name, value, self.low)
            if value > MAX_COUNT:  # int64's largest: a count past it indexes nothing
                raise ValueError(
                    f"{name} must be at most 2**63 - 1 (numpy's int64), got {checks.shown(value)}"
                )
            return value
        if self.choices is not None:
            return _choice(name, value, tuple(self.choices))
        return value

    def accepts(self) -> str:
        """What the generic bounds accept, in words: the ``choices`` where there are some, else ""
        where a ``check`` of its own decides (``help`` says what it accepts)."""
        if self.choices is not None:  # the names, also where a check of its own decides
            return "one of " + ", ".join(map(repr, self.choices))
        if self.check is not None:
            return ""
        if self.low is not None:
            return f"an integer >= {self.low}"
        return ""


def option(default: Any, help: str, **bounds: Any) -> Any:
    """A field of ``EnvOptions`` with its default, help text and bounds (``Option``)."""
    return field(default=default, metadata={"option": Option(help, **bounds)})


def _component(registry: dict, base: type):
    """The declared check of a component option: an instance of ``base`` as it is, else a name
    of ``registry`` (read when checked: names registered later count); ``__post_init__``
    resolves both, once."""

    def check(name: str, value: Any) -> Any:
        check_choice(name, value, registry, base)  # ValueError naming the choices and the base
        return value

    return check


@dataclass(frozen=True)
class Components:
    """The components of an episode, resolved once from the options: what the engine uses.

    Attributes:
        topologies: the classes a start is drawn from (one; several for ``"mixed"``), each
            drawing its candidates by the ``sampling`` option.
        encoding: the observation encoding (``obs_mode``).
        action: the action type (``action_type``), for the options' ``dim``.
        reward: the reward (``reward``).
        penalty: what ``loss_penalty`` charges (``penalty``).
    """

    topologies: tuple[Topology, ...]
    encoding: Encoding
    action: ActionType
    reward: Reward
    penalty: Penalty


@dataclass(frozen=True)
class EnvOptions:
    """Every option of an episode, each declared once with its help text and bounds.

    Build with ``EnvOptions.from_kwargs(**kwargs)`` (validates, and refuses unknown keywords)
    or ``EnvOptions(**kwargs)``; ``EnvOptions()`` holds the defaults. ``EnvOptions.help(name)``
    and ``EnvOptions.declaration(name)`` are what the environment's signature and docstring,
    the CLI flags and the training configs read.

    The components (``topology``, ``obs_mode``, ``action_type``, ``reward``, ``penalty``) are
    each a registered name (the class, built once: ``cls.from_options(options)`` or ``cls()``)
    or an instance (a ``Topology``, an ``Encoding``, an ``ActionType`` for the options' ``dim``,
    a ``Reward``, a ``Penalty``), which keeps its own parameters; the fields keep what was given
    (names stay names, for YAML and the command line) and ``components`` holds them resolved.
    Options compare equal when their fields do (instances by class and parameters, so a
    pickled copy is equal).

    Attributes:
        n_agents ... device: the options, in declaration order (``keywords()``); each one's
            help is ``help(name)``. ``max_neighbors`` is resolved (``None`` becomes
            ``n_agents - 1``, at most 64 in a large swarm).
        band: the ``ToleranceBand`` of ``band_margin`` and ``band_lock`` (derived).
        dynamics: the ``Dynamics`` of the noise, activation and shield options (derived).
        components: the resolved components (``Components``, derived).

    Raises:
        ValueError: a bad value, naming the option and what it accepts; options that
            contradict each other; one swarm of them would not fit in the memory available.
        TypeError: ``from_kwargs`` with an unknown keyword.
    """

    n_agents: int = option(10, "number of agents", low=2)
    visibility: float = option(
        1.0,
        "the visibility radius V, world units, a real number in [1e-100, 1e100]",
        check=lambda _, value: validate_visibility(value),
    )
    dim: int = option(2, "2 (plane) or 3 (space)", choices=(2, 3), check=_dim)
    topology: str | Topology = option(
        "sparse",
        "the starting class: a name of swarm_env.task.topologies.TOPOLOGIES, a Topology, or "
        "'mixed' (one of the named classes possible for n_agents, drawn uniformly per episode)",
    )
    sampling: str = option(
        SAMPLINGS[0],
        "where complete and the random-connected classes draw their candidates: 'disk' (the "
        "disk or ball of their radius R) or 'square' (half-side R, a cube in 3-D; the paper's "
        "protocol); path is the same either way",
        choices=SAMPLINGS,
        check=lambda _, value: check_sampling(value),
    )
    max_cycles: int = option(200, "rounds before truncation", low=1)
    obs_mode: str | Encoding = option(
        "sorted",
        "the observation encoding: a name of OBSERVATIONS or an Encoding",
        choices=OBSERVATIONS,
        check=_component(OBSERVATIONS, Encoding),
    )
    max_neighbors: int | None = option(
        None,
        "range slots of 'sorted', in [1, max(n_agents - 1, 1024)] (None: n_agents - 1, at most "
        "64 in a large swarm); slots beyond n_agents - 1 are always padding (one size for "
        "swarms of several sizes)",
    )
    bins: int = option(16, "range bins of 'histogram'", low=1)
    history: int = option(0, "frames and own requests remembered", low=0)
    action_type: str | ActionType = option(
        "vector",
        "the action type: a name of ACTIONS or an ActionType (for the options' dim)",
        choices=ACTIONS,
        check=_component(ACTIONS, ActionType),
    )
    n_directions: int = option(8, "headings of 'discrete'", low=1)
    compass: bool = option(False, "True puts every body frame on the world frame", check=flag)
    reward: str | Reward = option(
        "diameter",
        "the reward: a name of REWARDS or a Reward",
        choices=REWARDS,
        check=_component(REWARDS, Reward),
    )
    band_margin: float = option(
        DEFAULT_BAND.margin,
        "the tolerance band's margin, subtracted from every radius (units of V)",
    )
    band_lock: float = option(
        DEFAULT_BAND.lock,
        "the tolerance band's lock: the radius below which an agent is locked (units of V)",
    )
    range_noise: float = option(
        Dynamics.range_noise,
        f"sigma, units of V, in [0, {MAX_RANGE_NOISE:g}]: each agent measures each visible "
        "neighbour's range with this noise, every round, independently",
    )
    noise_model: str = option(
        Dynamics.noise_model,
        "additive gaussian, multiplicative, or quantized to a resolution of sigma",
        choices=NOISE_MODELS,
    )
    noise_margin: float = option(
        Dynamics.noise_margin,
        f"kappa, in [0, {MAX_NOISE_MARGIN:g}] with kappa sigma < 1: the robust radius is "
        "(V - measured d_max - kappa sigma V) / 2",
    )
    activation: float | str = option(
        Dynamics.activation,
        "each agent moves each round with this probability in (0, 1], or 'sequential': one "
        "agent per round",
    )
    shield: bool = option(
        Dynamics.shield,
        "every step capped at the agent's certified radius; off: no cap, an agent moves its "
        "request times max_step and edges can break",
        check=flag,
    )
    max_step: float | None = option(
        Dynamics.max_step,
        "the step without the shield, in (0, 1] (units of V; None: 0.5); only with shield=False",
    )
    loss_penalty: float = option(
        0.0,
        f"subtracted from the reward per visibility edge lost, in [0, {MAX_LOSS_PENALTY:g}] "
        "(only where edges can be lost; what counts as a loss: penalty)",
        check=lambda name, value: checks.bounded(name, value, MAX_LOSS_PENALTY, _LOSS_WHY),
    )
    penalty: str | Penalty = option(
        "losses",
        penalty_help(),
        choices=PENALTIES,
        check=_component(PENALTIES, Penalty),
    )
    backend: str = option(
        "numba",
        "what steps the swarms: 'numba' (compiled kernels on the CPU; neighbour lists in large "
        "swarms) or 'torch' (all pairs on torch tensors on device, the same results; "
        "needs torch)",
        choices=BACKENDS,
    )
    device: str = option(
        "cpu",
        "the torch device of backend='torch' ('cpu', 'cuda', 'cuda:1', ...); any other than "
        "'cpu' implies backend='torch'",
        check=_device,
    )
    band: ToleranceBand = field(init=False, repr=False, compare=False)
    dynamics: Dynamics = field(init=False, repr=False, compare=False)
    components: Components = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: the checked values replace the given ones
        for f in dataclasses.fields(self):  # the declared bounds, in declaration order
            if f.init:
                set_(self, f.name, f.metadata["option"].validate(f.name, getattr(self, f.name)))
        if self.device != "cpu":  # a device is torch's
            set_(self, "backend", "torch")
        topologies = tuple(self._topologies())  # checks the topology and that it holds n_agents
        slots = self.max_neighbors
        if slots is None:  # every neighbour in a small swarm, the farthest 64 in a large one
            slots = self.n_agents - 1
            if uses_grid(self.n_agents, self.dim):
                slots = min(slots, LARGE_SWARM_SLOTS)
        # More slots than neighbours pad every frame: one frame size for swarms of several sizes.
        top = max(self.n_agents - 1, MAX_PADDED_SLOTS)
        set_(self, "max_neighbors", checks.integer("max_neighbors", slots, 1, top))
        # After max_neighbors and bins, which a registered encoding may read (building one
        # allocates nothing of its frame's size: the memory is checked below).
        encoding = resolve("obs_mode", self.obs_mode, OBSERVATIONS, Encoding, self)
        action = resolve("action_type", self.action_type, ACTIONS, ActionType, self)
        type(action).check_dim(self.dim)
        if action.dim != self.dim:
            raise ValueError(
                f"action_type {action!r} acts in dim = {action.dim}, the options' dim is {self.dim}"
            )
        reward = resolve("reward", self.reward, REWARDS, Reward, self)
        penalty = resolve("penalty", self.penalty, PENALTIES, Penalty, self)
        set_(self, "components", Components(topologies, encoding, action, reward, penalty))
        try:
            band = ToleranceBand(margin=self.band_margin, lock=self.band_lock)
        except ValueError as err:
            raise ValueError(f"band_margin / band_lock: {err}") from None
        set_(self, "band", band)
        dynamics = Dynamics(**{name: getattr(self, name) for name in Dynamics.names()})
        for name, value in dynamics.options().items():
            set_(self, name, value)
        set_(self, "dynamics", dynamics)
        if self.loss_penalty == 0.0 and penalty != build(PENALTIES[self.default("penalty")]):
            raise ValueError(f"penalty={self.penalty!r} has no effect without loss_penalty > 0")
        if self.loss_penalty > 0.0 and dynamics.exact:
            raise ValueError(
                "loss_penalty has no effect: with exact ranges and the shield on no edge is ever "
                "lost; give range_noise > 0 or shield=False"
            )
        self.check_memory()

    def observation_size(self) -> int:
        """The length of one agent's observation (``swarm_env.memory.observation_size``):
        ``history + 1`` frames of the encoding (its ``frame_size``) and ``history`` requests."""
        frame = self.components.encoding.frame_size
        return size_model.observation_size(frame, self.history, self.dim)

    def memory(self) -> int:
        """Estimated bytes one swarm of these options holds (``swarm_env.memory.env_bytes``)."""
        return size_model.env_bytes(self, self._backend())

    def check_memory(self) -> None:
        """Check that one swarm of these options fits in the memory available now
        (``swarm_env.memory.check_env``).

        Raises:
            ValueError: it does not, naming the sizes.
        """
        size_model.check_env(self, self._backend())

    def _backend(self) -> Any:
        return choose_backend(
            self.n_agents,
            self.dim,
            self.visibility,
            self.band,
            self.dynamics.exact,
            self.backend,
            self.device,
        )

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

    @classmethod
    def declaration(cls, name: str) -> Option:
        """The declaration of option ``name`` (its help text and bounds); KeyError if unknown."""
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        return fields[name].metadata["option"]

    @classmethod
    def default(cls, name: str) -> Any:
        """The default of option ``name`` as declared (``max_neighbors``: None)."""
        return {f.name: f.default for f in dataclasses.fields(cls) if f.init}[name]

    @classmethod
    def help(cls, name: str) -> str:
        """The help text of option ``name``, with what its bounds accept."""
        spec = cls.declaration(name)
        accepts = spec.accepts()
        return f"{spec.help}; {accepts}" if accepts else spec.help

    @classmethod
    def signature(cls) -> list[inspect.Parameter]:
        """The options as keyword-only parameters with their defaults and types."""
        return [
            inspect.Parameter(
                f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=f.type
            )
            for f in dataclasses.fields(cls)
            if f.init
        ]

    @classmethod
    def docs(cls) -> str:
        """One bullet per option, ``- ``name`` (default): help``: a docstring's Arguments."""
        return "\n".join(
            f"- ``{name}`` ({cls.default(name)!r}): {cls.help(name)}." for name in cls.keywords()
        )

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
            for name, cls in TOPOLOGIES.items():
                if not cls.in_mixed:
                    continue
                candidate = get_topology(name)
                try:
                    candidate.check(self.n_agents)
                except ValueError:
                    continue
                out.append(candidate.with_sampling(self.sampling))
            return out
        if not isinstance(self.topology, (str, Topology)):
            raise ValueError(
                f"topology must be one of {', '.join(TOPOLOGIES)}, '{MIXED}' or a Topology; "
                f"got {checks.shown(self.topology)}"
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
