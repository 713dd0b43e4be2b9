"""The batch-first simulator: ranges, visibility, the certified radius and the shielded step.

Every array is float64 and batch-first: positions have shape ``(batch, n, dim)`` with ``dim`` 2
or 3, in world units (the same units as the visibility radius ``V``). Functions are pure (arrays
in, arrays out); randomness comes only from a ``numpy.random.Generator`` passed in.

The visibility predicate, used by every layer of the package, is the literal one::

    i and j see each other  <=>  i != j  and  sqrt(sum_k (p_ik - p_jk) ** 2) <= V

in float64, the sum taken in coordinate order (what ``numpy.linalg.norm(p_i - p_j) <= V``
computes). The loops evaluate it without a square root, as
``squared range <= range_sq_threshold(V)``, the largest double whose correctly rounded square
root is still <= V: the two are equivalent for every input, so an independent numpy
re-computation agrees with the core to the last ulp.

The accepted range (derived in ``swarm_env.sim.band``): ``V`` in ``[1e-100, 1e100]`` and coordinates
with ``|x| <= COORDINATE_BOUND * V = 1e5 V``. Every function that takes positions and ``V``
checks both (a ValueError naming the bound), the step included: a step moves an agent by at most
``V / 2``, so positions can drift out of the bound over many rounds, and the next step refuses
them. ``check_coordinates`` is the same check, one pass of ``max |x|``, for a caller to run itself.

Two implementations of the step, one result. Below ``GRID_MIN_AGENTS`` (128 agents per swarm, 2-D
and 3-D) ``step`` runs the all-pairs loops of ``kernels``; from it, the uniform-grid index of
``grid`` (cell lists of side ``V``, linear in ``n`` at a bounded density). Both form the same
squared ranges in the same predicate, so every output agrees bit for bit. The crossover, measured
per swarm (batches of 1, 16 and 64, 8 steps from the start, best of several starts, 2-core machine):
from uniform disk (ball) starts of mean degree 8 the grid is as fast from N = 48 (2-D) and 64 to 96
(3-D), and at N = 128 takes 0.42-0.45 (2-D) and 0.61-0.85 (3-D) of the all-pairs time; from crowded
starts it gains less or loses (at N = 128: topology ``sparse`` 0.81-0.99, ``medium`` 1.19-1.39 in
batches of 64, ``complete``, all in one cell, 1.21-1.33). ``range_view`` stays all-pairs (its
``(B, n, n)`` arrays hold every pair); ``sparse_range_view`` gives the same view as neighbour
lists (``SparseView``) from the grid, at any ``n``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from swarm_env import checks
from swarm_env.sim import grid, kernels
from swarm_env.sim.band import (
    COORDINATE_BOUND,
    DEFAULT_BAND,
    VISIBILITY_MAX,
    VISIBILITY_MIN,
    ToleranceBand,
)

__all__ = [
    "COORDINATE_BOUND",
    "VISIBILITY_MAX",
    "VISIBILITY_MIN",
    "GRID_MIN_AGENTS",
    "RangeView",
    "SparseView",
    "StepResult",
    "certified_radius",
    "check_coordinates",
    "coordinate_limit",
    "farthest_range",
    "observed_step",
    "pairwise_ranges",
    "random_directions",
    "range_view",
    "sparse_range_view",
    "step",
    "validate_visibility",
    "visibility_graph",
]


def validate_visibility(visibility: float) -> float:
    """Return ``visibility`` as a float: a real number (not a bool or a string) in
    ``[VISIBILITY_MIN, VISIBILITY_MAX] = [1e-100, 1e100]``, else ValueError."""
    if isinstance(visibility, bool) or not isinstance(visibility, numbers.Real):
        raise ValueError(
            f"visibility must be a real number (int or float), got {visibility!r} "
            f"of type {type(visibility).__name__}"
        )
    try:
        value = float(visibility)
    except OverflowError:  # an integer past a float's range (10**400)
        value = math.inf
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"visibility must be finite and > 0, got {checks.shown(visibility)}")
    if not VISIBILITY_MIN <= value <= VISIBILITY_MAX:
        raise ValueError(
            f"visibility must lie in [{VISIBILITY_MIN:g}, {VISIBILITY_MAX:g}] (outside it "
            f"squared ranges overflow or underflow in float64), got {visibility!r}"
        )
    return value


def coordinate_limit(visibility: float) -> float:
    """``COORDINATE_BOUND * V``: the largest accepted ``|coordinate|`` (world units)."""
    return COORDINATE_BOUND * validate_visibility(visibility)


def _index(index) -> tuple[int, ...]:
    return tuple(int(v) for v in index)


def _check_bound(arr: np.ndarray, limit: float, what: str, name: str) -> None:
    """ValueError unless every entry of ``arr`` is finite with ``|x| <= limit``; one pass each
    of max and min (NaN propagates through both)."""
    if arr.size == 0:
        return
    top = max(float(arr.max()), -float(arr.min()))
    if top <= limit:
        return
    finite = np.isfinite(arr)
    if not finite.all():
        bad = _index(np.argwhere(~finite)[0])
        raise ValueError(f"{name} must be finite; found {arr[bad]} at index {bad}")
    bad = _index(np.argwhere(np.abs(arr) > limit)[0])
    raise ValueError(
        f"{name} must lie within |x| <= {what} = {limit:g}, where float64 rounding stays inside "
        f"the tolerance band; found {float(arr[bad]):g} at index {bad}"
    )


def _bound_text(visibility: float) -> str:
    return f"{COORDINATE_BOUND:g} V (COORDINATE_BOUND times the visibility {visibility:g})"


def check_coordinates(positions: np.ndarray, visibility: float, name: str = "positions") -> None:
    """ValueError unless every coordinate is finite with ``|x| <= COORDINATE_BOUND * V``.

    The bound (``1e5 V``) is where the tolerance band's rounding argument holds (``band``).
    Costs one pass of ``max |x|`` over the array (any shape): cheap next to a step, so an
    environment can run it at reset and after every step.
    """
    vis = validate_visibility(visibility)
    _check_bound(
        np.asarray(positions, dtype=np.float64), COORDINATE_BOUND * vis, _bound_text(vis), name
    )


def range_sq_threshold(visibility: float) -> float:
    """Largest float64 ``s`` with ``sqrt(s) <= visibility``: ``s <= it`` iff ``sqrt(s) <= V``."""
    s = visibility * visibility
    while math.sqrt(s) > visibility:
        s = math.nextafter(s, 0.0)
    while math.sqrt(math.nextafter(s, math.inf)) <= visibility:
        s = math.nextafter(s, math.inf)
    return s


GRID_MIN_AGENTS = {2: 128, 3: 128}
"""``step`` runs on the uniform-grid index (``swarm_env.sim.grid``) from this many agents per swarm
(by ``dim``), the all-pairs kernels below it; both give the same bits. Measured crossover (module
docstring)."""


def uses_grid(n: int, dim: int) -> bool:
    """Whether ``step`` takes the grid path for swarms of ``n`` agents in ``dim`` dimensions."""
    return n >= GRID_MIN_AGENTS[dim]


def as_positions(
    positions: np.ndarray, name: str = "positions", visibility: float | None = None
) -> np.ndarray:
    """Check a ``(batch, n, dim)`` array of finite coordinates and return it as C float64.

    With ``visibility``, every coordinate must satisfy ``|x| <= COORDINATE_BOUND * V``
    (``check_coordinates``); without, ``|x| <= COORDINATE_BOUND * VISIBILITY_MAX`` (so that no
    squared range overflows). ``visibility`` itself is not validated here.
    """
    arr = np.asarray(positions)
    if arr.ndim != 3:
        raise ValueError(f"{name} must have shape (batch, n, dim), got shape {arr.shape}")
    if arr.shape[1] < 2:
        raise ValueError(f"{name} must hold n >= 2 agents per swarm, got n = {arr.shape[1]}")
    if arr.shape[2] not in (2, 3):
        raise ValueError(f"{name} must have dim 2 or 3, got dim = {arr.shape[2]}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{name} must be real numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if visibility is None:
        limit, what = COORDINATE_BOUND * VISIBILITY_MAX, "COORDINATE_BOUND * VISIBILITY_MAX"
    else:
        limit, what = COORDINATE_BOUND * visibility, _bound_text(visibility)
    _check_bound(arr, limit, what, name)
    return arr


def pairwise_ranges(positions: np.ndarray) -> np.ndarray:
    """Ranges ``||p_i - p_j||`` of every pair, shape ``(batch, n, n)``, zero on the diagonal."""
    pos = as_positions(positions)
    sq = np.empty(pos.shape[:2] + (pos.shape[1],))
    kernels.geometry.pairwise_sq_ranges(pos, sq)
    return np.sqrt(sq, out=sq)


def _pairwise_sq(pos: np.ndarray) -> np.ndarray:
    sq = np.empty(pos.shape[:2] + (pos.shape[1],))
    kernels.geometry.pairwise_sq_ranges(pos, sq)
    return sq


def visibility_graph(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Adjacency of the visibility graph, bool ``(batch, n, n)``, False on the diagonal."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    adj = _pairwise_sq(pos) <= range_sq_threshold(vis)
    idx = np.arange(pos.shape[1])
    adj[:, idx, idx] = False
    return adj


def farthest_range(positions: np.ndarray, visibility: float) -> np.ndarray:
    """``d_max``: range to each agent's farthest visible neighbour, ``(batch, n)`` (0 if none)."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    far_sq = np.empty(pos.shape[:2])
    kernels.geometry.farthest_sq(pos, range_sq_threshold(vis), far_sq)
    return np.sqrt(np.maximum(far_sq, 0.0))


def certified_radius(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> np.ndarray:
    """The shield: ``(V - d_max) / 2 - margin * V``, exactly 0 for locked agents, ``(batch, n)``."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    far_sq = np.empty(pos.shape[:2])
    kernels.geometry.farthest_sq(pos, range_sq_threshold(vis), far_sq)
    far = np.empty_like(far_sq)
    radius = np.empty_like(far_sq)
    kernels.shield.certified_radius(far_sq, vis, band.margin, band.boundary_range(vis), far, radius)
    return radius


@dataclass(frozen=True)
class RangeView:
    """What the agents of a batch of swarms sense: their ranges, from one pass over the pairs.

    Attributes:
        ranges: ``||p_i - p_j||`` of every pair ``(batch, n, n)``, world units, 0 on the diagonal.
        visible: the visibility graph ``(batch, n, n)`` bool, False on the diagonal.
        n_neighbors: ``|N_i|`` ``(batch, n)`` int.
        farthest: ``d_max`` ``(batch, n)``, world units (0 for an agent with no neighbour).
        radius: the certified radius ``(batch, n)``, world units (0 if locked).
    """

    ranges: np.ndarray
    visible: np.ndarray
    n_neighbors: np.ndarray
    farthest: np.ndarray
    radius: np.ndarray

    def apply(self, all_pairs, lists, *args):
        """``all_pairs(self, *args)``: of a computation with one form per view layout (a
        compiled kernel each), the form for all pairs; ``SparseView.apply`` calls ``lists``."""
        return all_pairs(self, *args)

    def range_sums(self) -> np.ndarray:
        """``(batch, n)``: each agent's sum of its visible ranges (numpy's sum over the row)."""
        return (self.ranges * self.visible).sum(axis=2)

    def edge_list(self, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(first, second, ranges)`` of swarm ``b``'s visible pairs ``first < second``, by
        ``first`` then ``second``: the same arrays from both view layouts."""
        first, second = np.nonzero(np.triu(self.visible[b]))
        return first, second, self.ranges[b][first, second]


def _range_view(pos: np.ndarray, vis: float, band: ToleranceBand) -> RangeView:
    batch, n = pos.shape[:2]
    view = RangeView(
        ranges=np.empty((batch, n, n)),
        visible=np.empty((batch, n, n), dtype=np.bool_),
        n_neighbors=np.empty((batch, n), dtype=np.int64),
        farthest=np.empty((batch, n)),
        radius=np.empty((batch, n)),
    )
    kernels.shield.range_view(
        pos,
        range_sq_threshold(vis),
        vis,
        band.margin,
        band.boundary_range(vis),
        view.ranges,
        view.visible,
        view.n_neighbors,
        view.farthest,
        view.radius,
    )
    return view


def range_view(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> RangeView:
    """Ranges, visibility, neighbour counts, ``d_max`` and certified radius, in one kernel call
    over all pairs, at every ``n`` (``sparse_range_view`` is the neighbour-list form).

    Each field equals, bit for bit, what ``pairwise_ranges``, ``visibility_graph``,
    ``farthest_range`` and ``certified_radius`` return (``n_neighbors`` is the graph's degree):
    an observer that needs them all, every step, pays for the pairs once.
    """
    vis = validate_visibility(visibility)
    return _range_view(as_positions(positions, visibility=vis), vis, band)


@dataclass(frozen=True)
class SparseView:
    """What the agents of a batch of swarms sense, as neighbour lists: memory linear in the
    number of visible pairs, not ``n**2`` (``sparse_range_view``).

    The layout is CSR over the whole batch. The neighbours of agent ``i`` of swarm ``b`` are
    ``neighbors[indptr[b, i]:indptr[b, i + 1]]`` (agent indices within the swarm, ascending) and
    their ranges ``ranges[indptr[b, i]:indptr[b, i + 1]]``. Offsets are global: ``indptr[0, 0] ==
    0``, ``indptr[b, n] == indptr[b + 1, 0]`` and ``indptr[-1, -1] == len(neighbors)``. Each
    visible pair appears twice, once in each endpoint's list.

    Attributes:
        indptr: ``(batch, n + 1)`` int64 offsets into ``neighbors`` and ``ranges``.
        neighbors: ``(n_pairs,)`` int64, the visible neighbours, row after row.
        ranges: ``(n_pairs,)`` float64, world units: ``RangeView.ranges[b, i, j]`` of each listed
            neighbour ``j``, bit for bit.
        n_neighbors: ``|N_i|`` ``(batch, n)`` int64 (``indptr[:, 1:] - indptr[:, :-1]``).
        farthest: ``d_max`` ``(batch, n)``, world units (0 for an agent with no neighbour).
        radius: the certified radius ``(batch, n)``, world units (0 if locked).

    ``n_neighbors``, ``farthest`` and ``radius`` equal ``RangeView``'s bit for bit, and ``visible``
    there is True exactly at the listed pairs.
    """

    indptr: np.ndarray
    neighbors: np.ndarray
    ranges: np.ndarray
    n_neighbors: np.ndarray
    farthest: np.ndarray
    radius: np.ndarray

    def neighbors_of(self, b: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(neighbours, ranges)`` of agent ``i`` of swarm ``b``: views into the flat arrays."""
        lo, hi = int(self.indptr[b, i]), int(self.indptr[b, i + 1])
        return self.neighbors[lo:hi], self.ranges[lo:hi]

    def apply(self, all_pairs, lists, *args):
        """``lists(self, *args)``: the neighbour-list form (``RangeView.apply``)."""
        return lists(self, *args)

    def range_sums(self) -> np.ndarray:
        """``(batch, n)``: each agent's sum of its listed ranges, in neighbour order (the last
        bits may differ from ``RangeView.range_sums``, numpy's pairwise sum)."""
        batch, n = self.n_neighbors.shape
        agent = np.repeat(np.arange(batch * n), self.n_neighbors.ravel())
        return np.bincount(agent, weights=self.ranges, minlength=batch * n).reshape(batch, n)

    def edge_list(self, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``RangeView.edge_list``: swarm ``b``'s visible pairs ``first < second`` and ranges."""
        lo, hi = int(self.indptr[b, 0]), int(self.indptr[b, -1])
        ends = np.repeat(np.arange(self.n_neighbors.shape[1]), self.n_neighbors[b])
        neighbors, ranges = self.neighbors[lo:hi], self.ranges[lo:hi]
        keep = ends < neighbors
        return ends[keep], neighbors[keep], ranges[keep]


def sparse_range_view(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> SparseView:
    """``range_view`` as neighbour lists (``SparseView``), on a uniform-grid index whatever ``n``:
    time and memory linear in ``n`` at a bounded density (``swarm_env.sim.grid``). The path for
    large swarms, where ``RangeView``'s ``(batch, n, n)`` arrays do not fit."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    batch, n = pos.shape[:2]
    vis_sq = range_sq_threshold(vis)
    n_neighbors = np.empty((batch, n), dtype=np.int64)
    farthest = np.empty((batch, n))
    radius = np.empty((batch, n))
    grid.view_counts(
        pos,
        vis_sq,
        vis,
        band.margin,
        band.boundary_range(vis),
        grid.REACH,
        n_neighbors,
        farthest,
        radius,
    )
    ends = np.cumsum(n_neighbors.ravel())
    indptr = np.empty((batch, n + 1), dtype=np.int64)
    indptr[:, 1:] = ends.reshape(batch, n)
    indptr[0, 0] = 0
    indptr[1:, 0] = indptr[:-1, n]
    total = int(ends[-1]) if ends.size else 0
    neighbors = np.empty(total, dtype=np.int64)
    ranges = np.empty(total)
    grid.view_fill(pos, vis_sq, vis, grid.REACH, indptr, neighbors, ranges)
    return SparseView(indptr, neighbors, ranges, n_neighbors, farthest, radius)


def random_directions(rng: np.random.Generator, batch: int, n: int, dim: int) -> np.ndarray:
    """Independent uniform unit vectors on the circle (dim 2) or sphere (dim 3).

    Shape ``(batch, n, dim)``.

    dim 2: angle ``2 pi U``. dim 3: Archimedes' construction, ``z = 2 U1 - 1`` and azimuth
    ``2 pi U2``, exactly uniform on the sphere with two uniforms and no rejection.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    out = np.empty((batch, n, dim))
    angle = rng.random((batch, n))
    angle *= 2.0 * np.pi
    if dim == 2:
        np.cos(angle, out=out[..., 0])
        np.sin(angle, out=out[..., 1])
        return out
    z = rng.random((batch, n))
    z *= 2.0
    z -= 1.0
    ring = np.sqrt(1.0 - z * z)
    np.multiply(ring, np.cos(angle), out=out[..., 0])
    np.multiply(ring, np.sin(angle), out=out[..., 1])
    out[..., 2] = z
    return out


@dataclass(frozen=True)
class StepResult:
    """Outcome of one synchronous shielded round for a batch of swarms.

    Attributes:
        positions: new positions ``(batch, n, dim)``.
        radius: the certified radius each agent had this round ``(batch, n)`` (0 if locked).
        farthest: ``d_max`` before the move ``(batch, n)``.
        farthest_next: ``d_max`` after the move ``(batch, n)``, i.e. the next round's.
        edges_lost: visibility edges lost this round ``(batch,)`` int; always 0.
        edges_gained: visibility edges gained this round ``(batch,)`` int.
        reverted: agents whose move the exact no-loss check shortened (halved, or undid)
            ``(batch,)`` int; never with the default band inside the coordinate bound.
        absorbing: whether the new configuration is absorbing ``(batch,)``: every agent locked
            or settled (``swarm_env.sim.band``; with the default band: every agent locked).
    """

    positions: np.ndarray
    radius: np.ndarray
    farthest: np.ndarray
    farthest_next: np.ndarray
    edges_lost: np.ndarray
    edges_gained: np.ndarray
    reverted: np.ndarray
    absorbing: np.ndarray

    @classmethod
    def empty(cls, positions: np.ndarray) -> StepResult:
        """Unfilled outputs of a round of ``positions`` ``(batch, n, dim)``, written into it."""
        batch, n = positions.shape[:2]
        return cls(
            positions=positions,
            radius=np.empty((batch, n)),
            farthest=np.empty((batch, n)),
            farthest_next=np.empty((batch, n)),
            edges_lost=np.empty(batch, dtype=np.int64),
            edges_gained=np.empty(batch, dtype=np.int64),
            reverted=np.empty(batch, dtype=np.int64),
            absorbing=np.empty(batch, dtype=np.bool_),
        )


def check_requests(requests: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Check displacement requests against the positions' shape; return them as C float64."""
    req = np.asarray(requests)
    if req.shape != shape:
        raise ValueError(f"requests must have the positions' shape {shape}, got {req.shape}")
    if not np.issubdtype(req.dtype, np.number) or np.iscomplexobj(req):
        raise ValueError(f"requests must be real numbers, got dtype {req.dtype}")
    req = np.ascontiguousarray(req, dtype=np.float64)
    # One vdot (no temporary): finite whenever every request is finite and none is huge; a
    # NaN, an infinity or a sum that overflowed takes the exact check.
    if not np.vdot(req, req) < np.inf and not np.isfinite(req).all():
        bad = tuple(int(v) for v in np.argwhere(~np.isfinite(req))[0])
        raise ValueError(
            f"requests must be finite; swarm {bad[0]}, agent {bad[1]} requested {req[bad[:2]]}"
        )
    return req


def step(
    positions: np.ndarray,
    requests: np.ndarray,
    visibility: float = 1.0,
    band: ToleranceBand = DEFAULT_BAND,
) -> StepResult:
    """One synchronous round: every agent moves by its certified radius times its request.

    Args:
        positions: ``(batch, n, dim)`` world coordinates, ``|x| <= COORDINATE_BOUND * V``.
        requests: ``(batch, n, dim)`` displacement requests in the closed unit ball, in world axes;
            a longer (finite) request is projected onto the unit sphere, so a request's length is
            the fraction of the certified radius used and a zero request means stay.
        visibility: the visibility radius ``V``, in ``[VISIBILITY_MIN, VISIBILITY_MAX]``.
        band: the tolerance band (see ``swarm_env.sim.band``).

    Returns:
        A ``StepResult``; the inputs are not modified. Its positions lie within
        ``COORDINATE_BOUND * V + V / 2``: a caller stepping on for many rounds can run
        ``check_coordinates`` (or catch the next step's ValueError) to stop at the bound.

    Raises:
        ValueError: mis-shaped or non-finite arrays, ``V`` outside its range, or positions
            outside the coordinate bound; nothing has moved then.

    From ``GRID_MIN_AGENTS`` agents per swarm the step runs on the grid index (same bits).
    """
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    req = check_requests(requests, pos.shape)
    batch, n, dim = pos.shape
    out = StepResult.empty(np.empty_like(pos))
    args = (
        pos,
        req,
        np.ones(batch, dtype=np.bool_),
        kernels.shield.EVERYONE,
        vis,
        range_sq_threshold(vis),
        band.margin,
        band.boundary_range(vis),
    )
    outs = (
        out.positions,
        out.radius,
        out.farthest,
        out.farthest_next,
        out.edges_lost,
        out.edges_gained,
        out.reverted,
        out.absorbing,
    )
    if uses_grid(n, dim):
        grid.shielded_step(*args, grid.REACH, *outs)
    else:
        kernels.shield.shielded_step(*args, *outs)
    return out


def observed_step(
    positions: np.ndarray,
    requests: np.ndarray,
    visibility: float = 1.0,
    band: ToleranceBand = DEFAULT_BAND,
) -> tuple[StepResult, RangeView]:
    """``step``, and the ``range_view`` of the new positions (which ``step`` has validated).

    What an environment needs each round: the move and what the agents then sense.
    """
    result = step(positions, requests, visibility, band)
    return result, _range_view(result.positions, validate_visibility(visibility), band)
