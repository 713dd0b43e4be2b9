"""Starts for large swarms (10^3 to 10^5 agents), drawn without looking at all pairs.

The classes of ``swarm_env.task.topologies.base`` test every pair of a candidate; these find
neighbours with a k-d tree (``scipy.spatial.cKDTree``, so time and memory grow with the edges,
about ``k N / 2``) and are registered beside them (``TOPOLOGIES``, ``--groups``; importing
``swarm_env.task.topologies`` imports this module), but are left out of ``"mixed"``:

===========  ====================================================================================
geometric    uniform in a disk (ball) sized for a mean degree ``k`` (default 8): the largest
             connected piece of ``ceil(1.05 N) + 8`` such points, cut to ``N`` agents in
             breadth-first order from the agent nearest the centre
lattice      the ``N`` points of a square (2-D, or ``"hex"``) or cubic (3-D) lattice nearest the
             origin, ``spacing`` (default 0.9) V apart; deterministic
blob         a dense cluster: Gaussian, spread so that an agent at its centre has about ``k``
             (default 32) neighbours, cut like ``geometric``
===========  ====================================================================================

Why the largest piece, cut in breadth-first order: a random geometric graph of 10^4 points at
mean degree 8 is rarely connected (about ``N e^-k`` = 3 points are isolated), so rejecting
disconnected draws would almost never end; its largest component holds nearly every point, and
the first ``N`` agents of a breadth-first search are connected by construction (each was found
through an earlier one) and keep the density of the draw, trimming only its rim. If the largest
piece holds fewer than ``N``, the draw is repeated with twice the margin of extra points.

The radius: with ``m`` points uniform in a disk of radius ``R`` a point away from the rim has on
average ``m V^2 / R^2`` neighbours (``m V^3 / R^3`` in a ball), so ``R = V (m / k)^(1 / dim)``;
near the rim it has fewer, and the cut trims most of the rim, so the measured mean degree is a
little below ``k`` (for ``k = 8``: 7.93 in 2-D and 7.59 in 3-D at ``N = 10^4``, 7.14 and 6.48 at
``N = 300``, one draw each). The lattice patch is connected for every ``spacing <=
MAX_SPACING`` (0.999; at exactly 1 rounding puts some lattice neighbours beyond V): each point but
the centre has a lattice neighbour strictly nearer the origin, which is kept.

Edges use the environment's visibility predicate exactly (squared range summed in coordinate
order against ``core.range_sq_threshold``): the tree only proposes pairs within slightly more
than ``V``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from swarm_env import checks
from swarm_env.sim.core import check_coordinates, range_sq_threshold, validate_visibility
from swarm_env.task.topologies.base import Topology, register_topology, uniform_in_ball

__all__ = ["LATTICES", "MAX_SPACING", "Blob", "Geometric", "Lattice", "visible_pairs"]

LATTICES = ("square", "hex", "cubic")
MAX_SPACING = 0.999
"""The largest lattice spacing, in units of V: at exactly 1 a scaled lattice's neighbours land
on either side of V by rounding, and the patch falls apart."""
_SLACK = 0.05  # extra candidates of a geometric or blob draw, as a share of N


def visible_pairs(positions: np.ndarray, visibility: float) -> np.ndarray:
    """``(E, 2)`` int64 pairs ``i < j`` of one configuration ``(n, dim)`` that see each other,
    by the environment's predicate, in time and memory linear in the edges."""
    from scipy.spatial import cKDTree

    vis_sq = range_sq_threshold(visibility)
    pairs = cKDTree(positions).query_pairs(visibility * (1 + 2.0**-40), output_type="ndarray")
    diff = positions[pairs[:, 0]] - positions[pairs[:, 1]]
    sq = diff[:, 0] * diff[:, 0]
    for k in range(1, positions.shape[1]):
        sq += diff[:, k] * diff[:, k]
    return pairs[sq <= vis_sq].astype(np.int64)


def _connected_prefix(points: np.ndarray, n: int, visibility: float) -> np.ndarray | None:
    """The first ``n`` points of a breadth-first search of the largest connected piece of
    ``points``, from its point nearest their centroid; None if that piece has fewer than ``n``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    m = points.shape[0]
    pairs = visible_pairs(points, visibility)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m)).tocsr()
    _, labels = connected_components(graph, directed=False)
    largest = np.bincount(labels).argmax()
    members = np.flatnonzero(labels == largest)
    if members.size < n:
        return None
    centre = points[members].mean(axis=0)
    root = members[np.argmin(((points[members] - centre) ** 2).sum(axis=1))]
    order = breadth_first_order(graph, root, directed=False, return_predecessors=False)
    return points[np.sort(order[:n])]  # index order: the draw's order, not the search's


class _Cut(Topology):
    """A draw of a little more than ``n`` points, cut to a connected ``n`` (module docstring)."""

    in_mixed = False

    def _points(self, rng, m: int, dim: int, vis: float) -> np.ndarray:
        raise NotImplementedError

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        checks.integer("batch", batch, 1)
        self.check(n_agents)
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        vis = validate_visibility(visibility)
        out = np.empty((batch, n_agents, dim))
        for b in range(batch):
            slack = _SLACK
            while True:
                m = math.ceil(n_agents * (1 + slack)) + 8
                kept = _connected_prefix(self._points(rng, m, dim, vis), n_agents, vis)
                if kept is not None:
                    break
                slack *= 2
            out[b] = kept
        check_coordinates(out, vis, f"topology {self.name!r}")
        return out


@dataclass(frozen=True)
class Geometric(_Cut):
    """Uniform in a disk (ball) sized for ``mean_degree`` neighbours, cut to a connected swarm."""

    name: str = "geometric"
    mean_degree: float = 8.0
    seed_offset = 5_000

    def __post_init__(self) -> None:
        if not isinstance(self.mean_degree, (int, float)) or not self.mean_degree >= 1.0:
            raise ValueError(f"mean_degree must be a number >= 1, got {self.mean_degree!r}")

    def degree_bound(self, n_agents, dim=2):
        return min(1.5 * self.mean_degree, n_agents - 1.0)  # the mean, with room for chance

    def _points(self, rng, m, dim, vis):
        return uniform_in_ball(rng, (1, m), dim, vis * (m / self.mean_degree) ** (1.0 / dim))[0]


@dataclass(frozen=True)
class Blob(_Cut):
    """A Gaussian cluster whose centre has about ``central_degree`` neighbours, cut to a
    connected swarm."""

    name: str = "blob"
    central_degree: float = 32.0
    seed_offset = 7_000

    def __post_init__(self) -> None:
        if not isinstance(self.central_degree, (int, float)) or not self.central_degree >= 1.0:
            raise ValueError(f"central_degree must be a number >= 1, got {self.central_degree!r}")

    def degree_bound(self, n_agents, dim=2):
        return min(self.central_degree, n_agents - 1.0)  # densest at the centre

    def _points(self, rng, m, dim, vis):
        # Density at the centre m / ((2 pi)^(d/2) s^d) times the volume of the unit-V ball.
        ball = math.pi if dim == 2 else 4.0 * math.pi / 3.0
        spread = vis * (m * ball / ((2 * math.pi) ** (dim / 2) * self.central_degree)) ** (1 / dim)
        return rng.standard_normal((m, dim)) * spread


@dataclass(frozen=True)
class Lattice(Topology):
    """The ``n`` lattice points nearest the origin, ``spacing`` V apart: ``kind`` ``"square"`` or
    ``"hex"`` in 2-D, ``"cubic"`` in 3-D (``None``: square in 2-D, cubic in 3-D)."""

    name: str = "lattice"
    spacing: float = 0.9
    kind: str | None = None
    in_mixed = False
    seed_offset = 6_000

    def __post_init__(self) -> None:
        if not isinstance(self.spacing, (int, float)) or not 0.0 < self.spacing <= MAX_SPACING:
            raise ValueError(
                f"spacing must lie in (0, {MAX_SPACING}] (units of V; at 1 the rounded distance "
                f"of lattice neighbours falls on either side of V), got {self.spacing!r}"
            )
        if self.kind is not None and self.kind not in LATTICES:
            raise ValueError(
                f"kind must be one of {', '.join(LATTICES)} or None, got {self.kind!r}"
            )

    def degree_bound(self, n_agents, dim=2):
        reach = 2 * math.floor(1.0 / self.spacing) + 1  # lattice points per axis within V
        return min(float(reach**dim), n_agents - 1.0)

    def _kind(self, dim: int) -> str:
        kind = self.kind or ("square" if dim == 2 else "cubic")
        if (kind == "cubic") != (dim == 3):
            raise ValueError(f"a {kind} lattice does not fit dim {dim}")
        return kind

    def points(self, n: int, dim: int) -> np.ndarray:
        """The ``n`` points in units of V, nearest the origin first (ties in index order)."""
        kind = self._kind(dim)
        side = math.ceil(n ** (1.0 / dim)) + 2
        axis = np.arange(-side, side + 1)
        grid = np.array(list(itertools.product(axis, repeat=dim)), dtype=np.float64)
        if kind == "hex":  # a (1, 0) + b (1/2, sqrt(3)/2)
            grid = grid @ np.array([[1.0, 0.0], [0.5, math.sqrt(3.0) / 2.0]])
        grid *= self.spacing
        order = np.argsort((grid**2).sum(axis=1), kind="stable")
        return grid[order[:n]]

    def sample(self, rng, batch, n_agents, dim=2, visibility=1.0):
        checks.integer("batch", batch, 1)
        self.check(n_agents)
        vis = validate_visibility(visibility)
        pos = np.broadcast_to(self.points(n_agents, dim) * vis, (batch, n_agents, dim)).copy()
        check_coordinates(pos, vis, f"topology {self.name!r}")
        return pos


for _cls in (Geometric, Lattice, Blob):
    register_topology(_cls)
