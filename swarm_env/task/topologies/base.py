"""The topology base class, its registry and the small-swarm starts, batched and deterministic
under a ``numpy.random.Generator``.

Every generator returns positions ``(batch, n, dim)`` in world units for a visibility radius ``V``;
lengths of the parameters are in units of ``V``. Groups by name (``TOPOLOGIES``):

===========  ====================================================================================
complete     uniform in a disk (ball in 3-D) of radius ``V / 5``: every pair is visible
path         a straight line along the x axis, consecutive agents ``0.9 V`` apart: exactly the
             consecutive edges
sparse       uniform in a disk of radius ``1.8 V``, kept if connected with density in [0.05, 0.35]
medium       uniform in a disk of radius ``1.1 V``, kept if connected with density in [0.35, 0.65]
dense        uniform in a disk of radius ``0.84 V``, kept if connected with density in [0.65, 0.95]
===========  ====================================================================================

Edge density is edges over ``n (n - 1) / 2``. Rejection sampling draws candidates in rounds and
gives up after ``max_candidates`` with an error naming the class and its acceptance rate. Every
configuration, drawn or given, lies within the coordinate bound ``|x| <= 1e5 V``
(``swarm_env.sim.core.COORDINATE_BOUND``); a class whose parameters would leave it is a ValueError.

Sampling: disk or square
------------------------
``complete`` and the random-connected classes draw their candidates by ``sampling``
(``SAMPLINGS``, a field of ``Complete`` and ``RandomConnected``): ``"disk"`` (the default, the
table above) uniform in the disk (ball) of the class radius ``R``, or ``"square"`` uniform in the
square of half-side ``R`` (in 3-D the cube ``[-R, R]^3``), with the same density window and
connectivity test. ``with_sampling(topology, sampling)`` (or ``get_topology(name, sampling)``,
or the method ``Topology.with_sampling``) returns the class sampled that way, keeping its name;
for ``"disk"`` every named class is returned as the same object, so the default draws are bit for
bit those of the classes above. ``path`` draws nothing and is returned unchanged for either
sampling; a class defined elsewhere refuses ``"square"`` unless it overrides
``Topology.with_sampling``. An unknown sampling is a ValueError naming the choices
(``check_sampling``). A ``complete`` square start stays complete: its diagonal is
``2 sqrt(dim) 0.2 V <= 0.7 V``.

The square is larger than the disk (area ``4 R^2`` against ``pi R^2``; in 3-D, volume ``8 R^3``
against ``4.19 R^3``), so its candidates are sparser and fewer land in a class window. Measured
acceptance rates (40,000 candidates per cell, one seed), disk / square:

===  ==  ==============  ==============  ==============
dim  N   sparse          medium          dense
===  ==  ==============  ==============  ==============
2    10  0.049 / 0.014   0.76 / 0.53     0.73 / 0.34
2    50  0.99 / 0.93     1.00 / 0.99     0.97 / 0.21
3    10  0.0014 / 0      0.48 / 0.029    0.46 / 0.018
3    50  0.61 / 0.0024   0.85 / 5e-5     0.46 / 0
===  ==  ==============  ==============  ==============

(0: none of the 40,000). So in 3-D the square classes often exhaust ``max_candidates`` (the
usual RuntimeError, naming the class as "(square sampling)" with its rate).

The environments' option (the ``EnvOptions`` field ``sampling``, for the PettingZoo and vector
envs) is ``swarm_env.options``'s; what it needs from here is ``with_sampling`` applied to each
class it draws from ("mixed" included, where ``path`` passes through).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from swarm_env import checks
from swarm_env.sim import kernels
from swarm_env.sim.core import (
    COORDINATE_BOUND,
    as_positions,
    check_coordinates,
    range_sq_threshold,
    validate_visibility,
)
from swarm_env.sim.metrics import n_components
from swarm_env.task.component import build, register

__all__ = [
    "TOPOLOGIES",
    "Complete",
    "Dense",
    "Medium",
    "Path",
    "RandomConnected",
    "Sparse",
    "SAMPLINGS",
    "Topology",
    "check_sampling",
    "custom_positions",
    "get_topology",
    "initial_positions",
    "register_topology",
    "uniform_in_ball",
    "uniform_in_cube",
    "with_sampling",
]

SAMPLINGS = ("disk", "square")
"""How ``complete`` and the random-connected classes draw their candidates (module docstring)."""


def check_sampling(sampling: object) -> str:
    """``sampling`` if it is one of ``SAMPLINGS``, else a ValueError naming the choices."""
    if not isinstance(sampling, str) or sampling not in SAMPLINGS:
        raise ValueError(
            f"sampling must be one of {', '.join(SAMPLINGS)}, got {checks.shown(sampling)}"
        )
    return sampling


def _check_size(batch: int, n_agents: int, dim: int) -> None:
    checks.integer("batch", batch, 1)
    checks.integer("n_agents", n_agents, 2)
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")


def uniform_in_ball(rng: np.random.Generator, shape: tuple[int, int], dim: int, radius: float):
    """Points uniform in the disk (dim 2) or ball (dim 3) of ``radius`` at the origin: a normal
    vector scaled to unit length, times ``radius * U ** (1 / dim)``."""
    direction = rng.standard_normal(shape + (dim,))
    length = radius * rng.random(shape) ** (1.0 / dim)
    out = np.empty_like(direction)
    kernels.geometry.scale_directions(direction, length, out)
    return out


def uniform_in_cube(rng: np.random.Generator, shape: tuple[int, int], dim: int, half: float):
    """Points uniform in the square (dim 2) or cube (dim 3) ``[-half, half]^dim``."""
    return rng.uniform(-half, half, shape + (dim,))


def _candidates(rng, shape, dim, radius, sampling):
    if sampling == "square":
        return uniform_in_cube(rng, shape, dim, radius)
    return uniform_in_ball(rng, shape, dim, radius)


class Topology:
    """A named way to draw initial configurations.

    A subclass sets ``name`` and gives ``sample`` (and optionally ``check``, ``degree_bound``,
    ``with_sampling`` and a batched ``sample_each``). Registered by name
    (``register_topology``), the class is built with its defaults (``cls()``); an instance
    given as ``topology=`` keeps its own parameters.

    Attributes:
        name: the ``topology=`` option, and the study group, that selects it once registered.
        in_mixed: whether the environments' ``topology="mixed"`` may draw it (the large-swarm
            starts may not).
        seed_offset: what the studies add to their seed for this class's group
            (``baselines.experiments.study_config.group_seed_offset``): the built-in groups'
            own (``complete`` 0, ``dense`` 1000, ..., ``blob`` 7000); None (the default) for
            one derived from the name (a CRC-32 of it), the same in every process and run. An
            integer >= 0 chooses it.
    """

    name: str
    in_mixed = True
    seed_offset: int | None = None

    def check(self, n_agents: int) -> None:
        """Check that this class can produce ``n_agents`` agents.

        Raises:
            ValueError: it cannot.
        """

    def degree_bound(self, n_agents: int, dim: int = 2) -> float:
        """A bound on the mean number of neighbours of an agent of a start (what memory estimates
        of neighbour lists use).

        Returns:
            ``n_agents - 1`` unless a class knows better.
        """
        return float(n_agents - 1)

    def with_sampling(self, sampling: str) -> Topology:
        """This class with its candidates drawn by ``sampling`` (``SAMPLINGS``).

        Returns:
            Itself for ``"disk"``.

        Raises:
            ValueError: ``"square"`` for a class without the option (one that does not
                override this method), or an unknown sampling.
        """
        if check_sampling(sampling) == "disk":
            return self
        raise ValueError(
            f"topology {self.name!r} ({type(self).__name__}) has no sampling option, so "
            f"sampling={sampling!r} cannot apply; it takes the default 'disk' only"
        )

    def sample(
        self,
        rng: np.random.Generator,
        batch: int,
        n_agents: int,
        dim: int = 2,
        visibility: float = 1.0,
    ) -> np.ndarray:
        """Draw ``batch`` configurations.

        Args:
            rng: the generator every draw comes from.
            batch: configurations to draw.
            n_agents: agents in each.
            dim: 2 or 3.
            visibility: V, world units.

        Returns:
            ``(batch, n_agents, dim)`` float64, world units, each connected.
        """
        raise NotImplementedError

    def sample_each(
        self, rngs: list, n_agents: int, dim: int = 2, visibility: float = 1.0
    ) -> np.ndarray:
        """One configuration per generator, ``(len(rngs), n, dim)``: row ``k`` is
        ``sample(rngs[k], 1, ...)[0]``, with the same bits and each generator left in the same
        state (what an environment resetting several swarms, each with its own generator,
        draws). This default calls ``sample`` per generator; a class may batch the work."""
        out = np.empty((len(rngs), n_agents, dim))
        for k, rng in enumerate(rngs):
            out[k] = self.sample(rng, 1, n_agents, dim, visibility)[0]
        return out


class _Sampled(Topology):
    """A class whose candidates are drawn by its ``sampling`` field (``SAMPLINGS``): a frozen
    dataclass."""

    sampling: str
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        check_sampling(self.sampling)

    def with_sampling(self, sampling: str) -> Topology:
        """This class drawn in the disk or in the square; itself if it already is."""
        if check_sampling(sampling) == self.sampling:
            return self
        return dataclasses.replace(self, sampling=sampling)


@dataclass(frozen=True)
class Complete(_Sampled, Topology):
    """Uniform in a disk (ball) of ``radius`` (units of V), or with ``sampling="square"`` in the
    square (cube) of half-side ``radius``. Every pair is visible when the region's diameter is
    at most V: ``radius <= 1/2`` for the disk, ``radius <= 1 / (2 sqrt(dim))`` for the square
    (0.354 in 2-D, 0.289 in 3-D; the default 0.2 fits both)."""

    radius: float = 0.2
    name: str = "complete"
    sampling: str = "disk"
    seed_offset = 0

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        _check_size(batch, n_agents, dim)
        vis = validate_visibility(visibility)
        pos = _candidates(rng, (batch, n_agents), dim, self.radius * vis, self.sampling)
        check_coordinates(pos, vis, f"topology {self.name!r}")
        return pos


@dataclass(frozen=True)
class Path(Topology):
    """A straight line on the x axis centred at the origin, ``spacing`` (units of V) apart.

    With spacing in (1/2, 1] the visibility graph is exactly the path. Needs no randomness.
    """

    spacing: float = 0.9
    name: str = "path"
    seed_offset = 4_000

    def degree_bound(self, n_agents: int, dim: int = 2) -> float:
        return 2.0  # exactly the consecutive edges

    def max_agents(self) -> int:
        """The longest path whose ends lie within ``COORDINATE_BOUND`` V of the origin."""
        return int(2 * COORDINATE_BOUND / self.spacing) + 1

    def check(self, n_agents: int) -> None:
        # Its ends lie at +-(n - 1) spacing / 2 V: beyond the coordinate bound past this many.
        if n_agents > self.max_agents():
            raise ValueError(
                f"topology 'path' holds at most {self.max_agents():,} agents at spacing "
                f"{self.spacing:g} V (its ends must lie within {COORDINATE_BOUND:g} V of the "
                f"origin), got n_agents={n_agents:,}; the large-swarm starts (geometric, "
                "lattice, blob) take more"
            )

    def with_sampling(self, sampling: str) -> Path:
        """Itself for either sampling: a path draws nothing, so the sampling does not apply (a
        study or a draw among all classes can then take either; an unknown name is refused)."""
        check_sampling(sampling)
        return self

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        _check_size(batch, n_agents, dim)
        vis = validate_visibility(visibility)
        pos = np.zeros((batch, n_agents, dim))
        pos[:, :, 0] = (np.arange(n_agents) - (n_agents - 1) / 2.0) * self.spacing * vis
        check_coordinates(pos, vis, f"topology {self.name!r}")
        return pos


@dataclass(frozen=True)
class RandomConnected(_Sampled, Topology):
    """Uniform in a disk (ball) of ``radius`` (units of V), or with ``sampling="square"`` in the
    square (cube) of half-side ``radius``, kept when the visibility graph is connected and its
    edge density lies in ``density`` (inclusive)."""

    name: str
    radius: float
    density: tuple[float, float]
    max_candidates: int = 2_000_000
    sampling: str = "disk"

    def degree_bound(self, n_agents: int, dim: int = 2) -> float:
        return self.density[1] * (n_agents - 1)  # the window's top

    @property
    def _label(self) -> str:
        return repr(self.name) + (" (square sampling)" if self.sampling == "square" else "")

    def check(self, n_agents: int) -> None:
        # A connected graph has at least n - 1 edges: density >= 2 / n.
        if 2.0 / n_agents > self.density[1]:
            need = math.ceil(2.0 / self.density[1])
            raise ValueError(
                f"topology {self._label} needs n_agents >= {need}: a connected graph on "
                f"{n_agents} agents has edge density >= 2/{n_agents} = {2.0 / n_agents:.3f}, "
                f"above the class window {[float(v) for v in self.density]}"
            )

    def _prepare(self, batch: int, n_agents: int, dim: int, visibility: float) -> float:
        """Check the arguments and the class's reach; the visibility as a float."""
        _check_size(batch, n_agents, dim)
        self.check(n_agents)
        vis = validate_visibility(visibility)
        # Candidates lie within radius * V of the origin in every coordinate (disk or square):
        # checked once, not per candidate.
        check_coordinates(np.array([self.radius * vis]), vis, f"topology {self._label}")
        return vis

    def _block_size(self, need: int, tried: int) -> int:
        """Candidates drawn in the next round, with ``need`` configurations still to find."""
        return int(min(max(64, 2 * need), 8192, self.max_candidates - tried))

    def _accepted(self, cand: np.ndarray, vis: float) -> np.ndarray:
        """``(len(cand),)``: which candidates are connected with a density in the window."""
        ok = np.empty(len(cand), dtype=np.bool_)
        lo, hi = self.density
        kernels.sampling.accepted(cand, range_sq_threshold(vis), float(lo), float(hi), ok)
        return ok

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        vis = self._prepare(batch, n_agents, dim, visibility)
        return self._fill(rng, batch, n_agents, dim, vis, [], 0)

    def _fill(self, rng, batch, n_agents, dim, vis, kept: list, tried: int) -> np.ndarray:
        """Rounds of candidates until ``batch`` are accepted (``kept`` so far, after ``tried``)."""
        have = sum(len(k) for k in kept)
        while have < batch:
            if tried >= self.max_candidates:
                rate = have / tried
                raise RuntimeError(
                    f"topology {self._label}: only {have} of {batch} configurations of "
                    f"{n_agents} agents in dim {dim} accepted after {tried} candidates "
                    f"(acceptance rate {rate:.2e}); widen the density window or the radius"
                )
            size = self._block_size(batch - have, tried)
            cand = _candidates(rng, (size, n_agents), dim, self.radius * vis, self.sampling)
            kept.append(cand[self._accepted(cand, vis)][: batch - have])
            have += len(kept[-1])
            tried += size
        return np.concatenate(kept, axis=0)

    def sample_each(self, rngs, n_agents, dim=2, visibility=1.0):
        """``Topology.sample_each``, batched: the first round of every generator is drawn, and
        checked in one pass; only the generators without an accepted candidate go on alone.
        Groups of generators hold at most 2^20 candidate agents."""
        vis = self._prepare(1, n_agents, dim, visibility)
        size = self._block_size(1, 0)
        if size < 1:  # no candidate allowed: sample's own error
            return super().sample_each(rngs, n_agents, dim, vis)
        out = np.empty((len(rngs), n_agents, dim))
        step = max(1, 2**20 // (size * n_agents))
        for lo in range(0, len(rngs), step):
            group = rngs[lo : lo + step]
            cand = np.stack(
                [
                    _candidates(g, (size, n_agents), dim, self.radius * vis, self.sampling)
                    for g in group
                ]
            )
            first = self._first_accepted(cand, vis)
            for k, g in enumerate(group):
                if first[k] >= 0:
                    out[lo + k] = cand[k, first[k]]
                else:
                    out[lo + k] = self._fill(g, 1, n_agents, dim, vis, [], size)[0]
        return out

    def _first_accepted(self, cand: np.ndarray, vis: float) -> np.ndarray:
        """``(k,)``: the index of each row's first accepted candidate (``cand`` ``(k, size, n,
        dim)``), -1 where none is: ``_accepted``'s test, candidate by candidate, stopping at
        each row's first (a class that accepts most candidates checks about one a row)."""
        k, size, n_agents, dim = cand.shape
        first = np.empty(k, dtype=np.int64)
        lo, hi = self.density
        flat = np.ascontiguousarray(cand).reshape(k * size, n_agents, dim)
        kernels.sampling.first_accepted(
            flat, size, range_sq_threshold(vis), float(lo), float(hi), first
        )
        return first


@dataclass(frozen=True)
class Sparse(RandomConnected):
    """``RandomConnected`` in a disk of radius 1.8 V, density in [0.05, 0.35]."""

    name: str = "sparse"
    radius: float = 1.8
    density: tuple[float, float] = (0.05, 0.35)
    seed_offset = 3_000


@dataclass(frozen=True)
class Medium(RandomConnected):
    """``RandomConnected`` in a disk of radius 1.1 V, density in [0.35, 0.65]."""

    name: str = "medium"
    radius: float = 1.1
    density: tuple[float, float] = (0.35, 0.65)
    seed_offset = 2_000


@dataclass(frozen=True)
class Dense(RandomConnected):
    """``RandomConnected`` in a disk of radius 0.84 V, density in [0.65, 0.95]."""

    name: str = "dense"
    radius: float = 0.84
    density: tuple[float, float] = (0.65, 0.95)
    seed_offset = 1_000


TOPOLOGIES: dict[str, type[Topology]] = {}
"""Topology classes by name: the values of the ``topology`` option and the studies' groups (the
large-swarm starts of ``swarm_env.task.topologies.large_starts`` register here too: the package
imports both modules)."""


def register_topology(cls: type[Topology]) -> type[Topology]:
    """Add a topology class to ``TOPOLOGIES`` under its ``name``; a class decorator too.

    It is then a ``topology`` option of the environments (built with its defaults, ``cls()``)
    and a group of the studies.

    Args:
        cls: a ``Topology`` subclass whose defaults make a start.

    Returns:
        ``cls``.

    Raises:
        ValueError: ``cls`` is not a ``Topology`` subclass, its name is ``"mixed"`` (the
            option that draws among the topologies) or is taken.
    """
    if getattr(cls, "name", None) == "mixed":
        raise ValueError("'mixed' is the option that draws among the topologies, not a name")
    return register(TOPOLOGIES, cls, Topology, "topology")


for _cls in (Complete, Path, Sparse, Medium, Dense):
    register_topology(_cls)

_BUILT: dict[type[Topology], Topology] = {}


def _named(cls: type[Topology]) -> Topology:
    """The instance a registered class's name stands for: the class with its defaults, built
    once (frozen, so one object serves every lookup)."""
    found = _BUILT.get(cls)
    if found is None:
        found = _BUILT[cls] = build(cls)
    return found


def get_topology(topology: str | Topology, sampling: str | None = None) -> Topology:
    """The topology a name selects (or the one given).

    Args:
        topology: a name of ``TOPOLOGIES`` (the class with its defaults, one object per class)
            or a ``Topology`` (returned as it is).
        sampling: None (the default) returns it as it is; ``"disk"`` or ``"square"`` returns
            it sampled that way (``with_sampling``), e.g. ``get_topology("sparse", "square")``.

    Returns:
        The topology.

    Raises:
        ValueError: an unknown name (naming the choices) or sampling.
    """
    if sampling is not None:
        check_sampling(sampling)
    if isinstance(topology, Topology):
        found = topology
    else:
        try:
            found = _named(TOPOLOGIES[topology])
        except (KeyError, TypeError):
            raise ValueError(
                f"unknown topology {topology!r}; choose one of {', '.join(TOPOLOGIES)}"
            ) from None
    return found if sampling is None else found.with_sampling(sampling)


def with_sampling(topology: str | Topology, sampling: str) -> Topology:
    """``topology`` (a class or its name) with its candidates drawn by ``sampling``: ``"disk"``
    (the classes as defined: the same object for every named class) or ``"square"``; see the
    module docstring for which classes take it. ValueError for an unknown sampling (naming the
    choices), an unknown name, or a class that has no sampling option."""
    return get_topology(topology, check_sampling(sampling))


def initial_positions(
    topology: str | Topology,
    rng: np.random.Generator,
    batch: int,
    n_agents: int,
    dim: int = 2,
    visibility: float = 1.0,
) -> np.ndarray:
    """Draw ``batch`` initial configurations of ``n_agents`` agents, ``(batch, n, dim)``."""
    return get_topology(topology).sample(rng, batch, n_agents, dim, visibility)


def custom_positions(positions: np.ndarray, visibility: float = 1.0) -> np.ndarray:
    """Validate user-given positions ``(n, dim)`` or ``(batch, n, dim)``; return a batch.

    ValueError when not finite, of the wrong shape, outside the coordinate bound
    ``|x| <= COORDINATE_BOUND * V`` (``swarm_env.sim.core``), or when a swarm's visibility graph is
    not connected (the guarantees start from a connected graph).
    """
    vis = validate_visibility(visibility)
    arr = np.asarray(positions)
    if arr.ndim == 2:
        arr = arr[None]
    pos = as_positions(arr, visibility=vis)
    comps = n_components(pos, vis)
    if (comps != 1).any():
        b = int(np.argmax(comps != 1))
        raise ValueError(
            f"positions: the visibility graph of swarm {b} is not connected "
            f"({int(comps[b])} components at visibility {vis}); G(0) must be connected"
        )
    return pos
