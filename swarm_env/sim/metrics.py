"""Batched metrics of configurations, ``(batch, n, dim)`` in, one value per swarm (or agent) out.

Distances are in world units except ``normalized_diameter`` (units of V). Boundary edges, locked
and settled agents and absorbing configurations are defined by the tolerance band
(``swarm_env.sim.band``); ``is_absorbing`` agrees with the step's ``absorbing`` flag bit for bit.

Large swarms: from ``core.GRID_MIN_AGENTS`` agents the graph metrics (``edge_count``,
``edge_density``, ``n_components``, ``hop_diameter``, ``spanning_tree``, ``boundary_edges``) read
neighbour lists from the grid index (``core.sparse_range_view``: memory linear in ``n``, no
``n x n`` array) and ``normalized_diameter`` a pruned search for the widest pair (agents by
distance from the centroid, farthest first, pairs skipped once their bound cannot win). Both
paths give the same values, bit for bit (tested up to N = 300 in 2-D and 3-D); only time and
memory differ. ``hop_diameter`` is one breadth-first search per agent: ``O(n E)`` time (two in all
for a tree, such as a path: ``O(n)``).
"""

from __future__ import annotations

import numpy as np

from swarm_env.sim import kernels
from swarm_env.sim.band import DEFAULT_BAND, SETTLE_COORDINATE, SETTLE_VISIBILITY, ToleranceBand
from swarm_env.sim.core import (
    SparseView,
    as_positions,
    certified_radius,
    farthest_range,
    pairwise_ranges,
    sparse_range_view,
    uses_grid,
    validate_visibility,
    visibility_graph,
)

__all__ = [
    "boundary_edges",
    "edge_count",
    "edge_density",
    "hop_diameter",
    "is_absorbing",
    "locked_agents",
    "n_components",
    "normalized_diameter",
    "settled_agents",
    "spanning_tree",
    "tree_lengths",
    "tree_stretch",
]


def _lists(positions: np.ndarray, visibility: float) -> SparseView | None:
    """The neighbour lists of a large swarm (``uses_grid``), None for a small one."""
    shape = np.shape(positions)
    if len(shape) == 3 and shape[2] in (2, 3) and uses_grid(shape[1], shape[2]):
        return sparse_range_view(positions, visibility)
    return None


def normalized_diameter(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Largest pairwise range (visible or not) over ``V``, ``(batch,)``."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    if uses_grid(pos.shape[1], pos.shape[2]):
        widest = np.empty(pos.shape[0])
        kernels.geometry.widest_pair(pos, widest)
        return np.sqrt(widest) / vis
    return pairwise_ranges(pos).max(axis=(1, 2)) / vis


def edge_count(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Number of visibility edges, ``(batch,)`` int."""
    lists = _lists(positions, visibility)
    if lists is not None:
        return lists.n_neighbors.sum(axis=1) // 2
    return visibility_graph(positions, visibility).sum(axis=(1, 2)) // 2


def edge_density(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Edges over ``n (n - 1) / 2``, ``(batch,)``."""
    n = np.asarray(positions).shape[1]
    return edge_count(positions, visibility) / (n * (n - 1) / 2.0)


def n_components(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Connected components of the visibility graph, ``(batch,)`` int (1 means connected)."""
    lists = _lists(positions, visibility)
    if lists is not None:
        out = np.empty(lists.indptr.shape[0], dtype=np.int64)
        kernels.graph.csr_components(lists.indptr, lists.neighbors, out)
        return out
    adj = visibility_graph(positions, visibility)
    out = np.empty(adj.shape[0], dtype=np.int64)
    kernels.graph.components(adj, out)
    return out


def hop_diameter(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Largest hop distance of the visibility graph, ``(batch,)`` int; ``-1`` if disconnected.

    ``V * hop_diameter`` of the initial graph bounds the final diameter.
    """
    lists = _lists(positions, visibility)
    if lists is not None:
        return _csr_hop_diameter(lists, positions)
    adj = visibility_graph(positions, visibility)
    batch, n = adj.shape[:2]
    hops = np.empty((batch, n), dtype=np.int64)
    best = np.zeros(batch, dtype=np.int64)
    unreachable = np.zeros(batch, dtype=bool)
    for source in range(n):
        kernels.graph.bfs_hops(adj, source, hops)
        best = np.maximum(best, hops.max(axis=1))
        unreachable |= (hops < 0).any(axis=1)
    best[unreachable] = -1
    return best


def spanning_tree(positions: np.ndarray, visibility: float) -> np.ndarray:
    """The fixed spanning tree: BFS from agent 0, neighbours taken in index order.

    Returns edges ``(batch, n - 1, 2)`` int, row ``k`` = (parent of agent ``k + 1``, ``k + 1``).
    ValueError if a swarm's graph is not connected.
    """
    lists = _lists(positions, visibility)
    if lists is not None:
        batch, n = lists.n_neighbors.shape
        parent: np.ndarray = np.empty((batch, n), dtype=np.int64)
        hops, queue = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        for b in range(batch):
            kernels.graph.csr_bfs(lists.indptr, lists.neighbors, b, 0, hops, parent[b], queue)
    else:
        adj = visibility_graph(positions, visibility)
        parent = np.empty(adj.shape[:2], dtype=np.int64)
        kernels.graph.bfs_tree(adj, parent)
    if (parent[:, 1:] < 0).any():
        b = int(np.argmax((parent[:, 1:] < 0).any(axis=1)))
        raise ValueError(f"spanning_tree: the visibility graph of swarm {b} is not connected")
    child = np.broadcast_to(np.arange(1, parent.shape[1]), parent[:, 1:].shape)
    return np.stack([parent[:, 1:], child], axis=-1)


def tree_lengths(positions: np.ndarray, tree: np.ndarray) -> np.ndarray:
    """Lengths of the edges ``tree`` (from ``spanning_tree``) in ``positions``, ``(batch, n-1)``."""
    pos = as_positions(positions)
    rows = np.arange(pos.shape[0])[:, None]
    diff = pos[rows, tree[..., 0]] - pos[rows, tree[..., 1]]
    return np.sqrt((diff * diff).sum(axis=-1))


def tree_stretch(positions: np.ndarray, initial: np.ndarray, tree: np.ndarray) -> np.ndarray:
    """Mean tree-edge length now over its initial mean, ``(batch,)``."""
    return tree_lengths(positions, tree).mean(axis=1) / tree_lengths(initial, tree).mean(axis=1)


def locked_agents(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> np.ndarray:
    """Agents whose certified radius is exactly 0, ``(batch, n)``.

    That is ``d_max >= band.boundary_range(V)``.
    """
    lists = _lists(positions, visibility)
    far = farthest_range(positions, visibility) if lists is None else lists.farthest
    return far >= band.boundary_range(validate_visibility(visibility))


def _settle_bound(pos: np.ndarray, vis: float) -> np.ndarray:
    # The kernel's ``_settle_bound``, same operations: bit for bit.
    return SETTLE_COORDINATE * np.abs(pos).max(axis=2) + SETTLE_VISIBILITY * vis


def settled_agents(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> np.ndarray:
    """Free agents whose certified radius is at most their ``settle_bound``, ``(batch, n)``:
    float64 cannot certify any move of them. Never true inside the coordinate bound with a band
    at or above the floors (the default); see ``swarm_env.sim.band``."""
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    free = ~locked_agents(pos, vis, band)
    return free & (certified_radius(pos, vis, band) <= _settle_bound(pos, vis))


def is_absorbing(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> np.ndarray:
    """Whether every agent is locked or settled, ``(batch,)``; the step's ``absorbing`` flag.

    A configuration that no request can change is absorbing. With a band at or above the floors
    (the default) absorbing means every agent locked, and the configuration is frozen.
    """
    vis = validate_visibility(visibility)
    pos = as_positions(positions, visibility=vis)
    locked = locked_agents(pos, vis, band)
    if locked.all():
        return np.ones(pos.shape[0], dtype=bool)
    settled = certified_radius(pos, vis, band) <= _settle_bound(pos, vis)
    return (locked | settled).all(axis=1)


def boundary_edges(
    positions: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> np.ndarray:
    """Visible pairs with range ``>= band.boundary_range(V)``, ``(batch,)`` int."""
    vis = validate_visibility(visibility)
    lists = _lists(positions, vis)
    if lists is not None:
        batch = lists.indptr.shape[0]
        swarm = np.repeat(np.arange(batch), lists.n_neighbors.sum(axis=1))  # each listed pair's
        far = lists.ranges >= band.boundary_range(vis)
        return np.bincount(swarm[far], minlength=batch).astype(np.int64) // 2
    ranges = pairwise_ranges(positions)
    adj = visibility_graph(positions, vis)
    return (adj & (ranges >= band.boundary_range(vis))).sum(axis=(1, 2)) // 2


def _csr_hop_diameter(lists: SparseView, positions: np.ndarray) -> np.ndarray:
    """The exact hop diameters of ``lists`` (``kernels.graph.csr_hop_diameter``), each search
    started near the middle: from the agent nearest its swarm's centroid."""
    batch, n = lists.n_neighbors.shape
    offsets = positions - positions.mean(axis=1, keepdims=True)
    centres = np.argmin((offsets * offsets).sum(axis=2), axis=1)
    hops, parent = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    queue, levels = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    out = np.zeros(batch, dtype=np.int64)
    for b in range(batch):
        out[b] = kernels.graph.csr_hop_diameter(
            lists.indptr, lists.neighbors, b, centres[b], hops, parent, queue, levels
        )
    return out
