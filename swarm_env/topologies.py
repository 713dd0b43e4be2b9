"""Initial configurations, batched and deterministic under a ``numpy.random.Generator``.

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
(``swarm_env.core.COORDINATE_BOUND``); a class whose parameters would leave it is a ValueError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_env import _kernels, checks
from swarm_env.core import (
    as_positions,
    check_coordinates,
    range_sq_threshold,
    validate_visibility,
)
from swarm_env.metrics import n_components

__all__ = [
    "TOPOLOGIES",
    "Complete",
    "Path",
    "RandomConnected",
    "Topology",
    "custom_positions",
    "get_topology",
    "initial_positions",
    "register_topology",
]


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
    _kernels.scale_directions(direction, length, out)
    return out


class Topology:
    """A named way to draw initial configurations."""

    name: str

    def check(self, n_agents: int) -> None:
        """Raise ValueError if this class cannot produce ``n_agents`` agents."""

    def sample(
        self,
        rng: np.random.Generator,
        batch: int,
        n_agents: int,
        dim: int = 2,
        visibility: float = 1.0,
    ) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Complete(Topology):
    """Uniform in a disk (ball) of ``radius`` (units of V); radius <= 1/2: every pair visible."""

    radius: float = 0.2
    name: str = "complete"

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        _check_size(batch, n_agents, dim)
        vis = validate_visibility(visibility)
        pos = uniform_in_ball(rng, (batch, n_agents), dim, self.radius * vis)
        check_coordinates(pos, vis, f"topology {self.name!r}")
        return pos


@dataclass(frozen=True)
class Path(Topology):
    """A straight line on the x axis centred at the origin, ``spacing`` (units of V) apart.

    With spacing in (1/2, 1] the visibility graph is exactly the path. Needs no randomness.
    """

    spacing: float = 0.9
    name: str = "path"

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        _check_size(batch, n_agents, dim)
        vis = validate_visibility(visibility)
        pos = np.zeros((batch, n_agents, dim))
        pos[:, :, 0] = (np.arange(n_agents) - (n_agents - 1) / 2.0) * self.spacing * vis
        check_coordinates(pos, vis, f"topology {self.name!r}")
        return pos


@dataclass(frozen=True)
class RandomConnected(Topology):
    """Uniform in a disk (ball) of ``radius`` (units of V), kept when the visibility graph is
    connected and its edge density lies in ``density`` (inclusive)."""

    name: str
    radius: float
    density: tuple[float, float]
    max_candidates: int = 2_000_000

    def check(self, n_agents: int) -> None:
        # A connected graph has at least n - 1 edges: density >= 2 / n.
        if 2.0 / n_agents > self.density[1]:
            need = math.ceil(2.0 / self.density[1])
            raise ValueError(
                f"topology {self.name!r} needs n_agents >= {need}: a connected graph on "
                f"{n_agents} agents has edge density >= 2/{n_agents} = {2.0 / n_agents:.3f}, "
                f"above the class window {[float(v) for v in self.density]}"
            )

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        _check_size(batch, n_agents, dim)
        self.check(n_agents)
        vis = validate_visibility(visibility)
        vis_sq = range_sq_threshold(vis)
        lo, hi = self.density
        pairs = n_agents * (n_agents - 1) / 2.0
        # Candidates lie within radius * V of the origin: checked once, not per candidate.
        check_coordinates(np.array([self.radius * vis]), vis, f"topology {self.name!r}")
        kept: list[np.ndarray] = []
        have = tried = 0
        while have < batch:
            if tried >= self.max_candidates:
                rate = have / tried
                raise RuntimeError(
                    f"topology {self.name!r}: only {have} of {batch} configurations of "
                    f"{n_agents} agents in dim {dim} accepted after {tried} candidates "
                    f"(acceptance rate {rate:.2e}); widen the density window or the radius"
                )
            size = int(min(max(64, 2 * (batch - have)), 8192, self.max_candidates - tried))
            cand = uniform_in_ball(rng, (size, n_agents), dim, self.radius * vis)
            edges = np.empty(size, dtype=np.int64)
            _kernels.edge_counts(cand, vis_sq, edges)
            density = edges / pairs
            ok = (density >= lo) & (density <= hi)
            if ok.any():  # connectivity only where the density fits (the costly check)
                connected = np.empty(int(ok.sum()), dtype=np.bool_)
                _kernels.is_connected(np.ascontiguousarray(cand[ok]), vis_sq, connected)
                ok[ok] = connected
            kept.append(cand[ok][: batch - have])
            have += len(kept[-1])
            tried += size
        return np.concatenate(kept, axis=0)


TOPOLOGIES: dict[str, Topology] = {
    "complete": Complete(),
    "path": Path(),
    "sparse": RandomConnected("sparse", 1.8, (0.05, 0.35)),
    "medium": RandomConnected("medium", 1.1, (0.35, 0.65)),
    "dense": RandomConnected("dense", 0.84, (0.65, 0.95)),
}


def register_topology(topology: Topology) -> Topology:
    """Add ``topology`` to ``TOPOLOGIES`` under its ``name`` (ValueError if the name is taken);
    it is then a ``topology`` option of the environments and a group of the studies."""
    if not isinstance(topology, Topology):
        raise ValueError(f"register_topology takes a Topology, got {type(topology).__name__}")
    if topology.name == "mixed":
        raise ValueError("'mixed' is the option that draws among the topologies, not a name")
    return checks.register(TOPOLOGIES, topology.name, topology, "topology")


def get_topology(topology: str | Topology) -> Topology:
    """Look a topology up by name (or pass one through); ValueError naming the choices."""
    if isinstance(topology, Topology):
        return topology
    try:
        return TOPOLOGIES[topology]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown topology {topology!r}; choose one of {', '.join(TOPOLOGIES)}"
        ) from None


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
    ``|x| <= COORDINATE_BOUND * V`` (``swarm_env.core``), or when a swarm's visibility graph is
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
