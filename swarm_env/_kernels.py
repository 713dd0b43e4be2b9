"""Compiled loops of the core (numba). Private: import the public functions of ``swarm_env.core``.

Why numba: a shielded step needs, per swarm, two passes over all pairs (ranges before and after the
move) plus the move itself. In plain numpy every pass materialises ``(batch, n, n, dim)``
temporaries; fused into one loop per swarm the data stays in L1 and a step costs a few
nanoseconds per pair. All arithmetic is plain IEEE float64 (no ``fastmath``), written with an
explicit operation order so that a numpy re-computation of the same quantity agrees bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _sq_range(x, b, i, j):
    s = 0.0
    for k in range(x.shape[2]):
        t = x[b, i, k] - x[b, j, k]
        s += t * t
    return s


@njit(cache=True, nogil=True)
def pairwise_sq_ranges(pos, out):
    """Fill ``out[b, i, j]`` with the squared range of agents ``i`` and ``j`` of swarm ``b``."""
    batch, n = pos.shape[0], pos.shape[1]
    for b in range(batch):
        for i in range(n):
            out[b, i, i] = 0.0
            for j in range(i + 1, n):
                s = _sq_range(pos, b, i, j)
                out[b, i, j] = s
                out[b, j, i] = s


@njit(cache=True, nogil=True)
def farthest_sq(pos, vis_sq, out):
    """``out[b, i]``: largest squared range of a visible neighbour of ``i`` (-1 if none)."""
    batch, n = pos.shape[0], pos.shape[1]
    for b in range(batch):
        for i in range(n):
            out[b, i] = -1.0
        for i in range(n):
            for j in range(i + 1, n):
                s = _sq_range(pos, b, i, j)
                if s <= vis_sq:
                    if s > out[b, i]:
                        out[b, i] = s
                    if s > out[b, j]:
                        out[b, j] = s


@njit(cache=True, nogil=True, inline="always")
def _radius(far_sq, visibility, margin, boundary_range):
    far = np.sqrt(far_sq) if far_sq > 0.0 else 0.0
    if far >= boundary_range:
        return far, 0.0
    return far, (visibility - far) * 0.5 - margin * visibility


@njit(cache=True, nogil=True)
def certified_radius(far_sq, visibility, margin, boundary_range, far_out, radius_out):
    """Farthest range and certified radius from the squared farthest ranges ``far_sq``."""
    batch, n = far_sq.shape
    for b in range(batch):
        for i in range(n):
            far_out[b, i], radius_out[b, i] = _radius(
                far_sq[b, i], visibility, margin, boundary_range
            )


@njit(cache=True, nogil=True)
def range_view(
    pos, vis_sq, visibility, margin, boundary_range, ranges, visible, n_neighbors, far, radius
):
    """Ranges, visibility graph, neighbour counts, ``d_max`` and certified radius in one pass.

    Squared ranges come from ``_sq_range`` and visibility is ``squared range <= vis_sq``, so each
    output agrees bit for bit with ``pairwise_sq_ranges`` (square-rooted), ``farthest_sq`` and
    ``certified_radius``.
    """
    batch, n = pos.shape[0], pos.shape[1]
    far_sq = np.empty(n)
    for b in range(batch):
        for i in range(n):
            far_sq[i] = -1.0
            n_neighbors[b, i] = 0
            ranges[b, i, i] = 0.0
            visible[b, i, i] = False
        for i in range(n):
            for j in range(i + 1, n):
                s = _sq_range(pos, b, i, j)
                r = np.sqrt(s)
                ranges[b, i, j] = r
                ranges[b, j, i] = r
                see = s <= vis_sq
                visible[b, i, j] = see
                visible[b, j, i] = see
                if see:
                    n_neighbors[b, i] += 1
                    n_neighbors[b, j] += 1
                    if s > far_sq[i]:
                        far_sq[i] = s
                    if s > far_sq[j]:
                        far_sq[j] = s
        for i in range(n):
            far[b, i], radius[b, i] = _radius(far_sq[i], visibility, margin, boundary_range)


@njit(cache=True, nogil=True, inline="always")
def _row(c, i, j0, n, out):
    """``out[j] = squared range (i, j)`` for ``j0 <= j < n`` from coordinates ``c`` (dim, n).

    Written per dimension so that the loop over ``j`` vectorises; the sum order (x, then y, then
    z) equals ``_sq_range``'s, so both give the same bits.
    """
    if c.shape[0] == 2:
        xi, yi = c[0, i], c[1, i]
        for j in range(j0, n):
            dx = xi - c[0, j]
            dy = yi - c[1, j]
            out[j] = dx * dx + dy * dy
    else:
        xi, yi, zi = c[0, i], c[1, i], c[2, i]
        for j in range(j0, n):
            dx = xi - c[0, j]
            dy = yi - c[1, j]
            dz = zi - c[2, j]
            out[j] = dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True)
def shielded_step(
    pos,
    req,
    active,
    visibility,
    vis_sq,
    margin,
    boundary_range,
    new_pos,
    radius,
    farthest,
    farthest_next,
    lost,
    gained,
    reverted,
    absorbing_next,
):
    """One synchronous shielded move of every swarm ``b`` with ``active[b]``.

    A request longer than 1 is projected onto the unit sphere; the displacement is the certified
    radius times the (projected) request. After the move every pair that was visible is checked in
    the same predicate (squared range <= ``vis_sq``, see ``core.range_sq_threshold``); if one
    crossed, both endpoints are put back where they were and the pass repeats (it terminates: a
    pair whose endpoints both stayed keeps its old range exactly). A swarm with ``active[b]``
    False must be known to be absorbing (frozen): it is copied unchanged and its ``farthest`` is
    taken from ``farthest_next`` as passed in.
    """
    batch, n, dim = pos.shape
    old = np.empty((dim, n))  # coordinates of one swarm, one row per axis
    now = np.empty((dim, n))
    old_sq = np.empty((n, n))
    row = np.empty(n)
    far_sq = np.empty(n)
    for b in range(batch):
        if not active[b]:
            for i in range(n):
                radius[b, i] = 0.0
                farthest[b, i] = farthest_next[b, i]
                for k in range(dim):
                    new_pos[b, i, k] = pos[b, i, k]
            lost[b] = 0
            gained[b] = 0
            reverted[b] = 0
            absorbing_next[b] = True
            continue
        for i in range(n):
            for k in range(dim):
                old[k, i] = pos[b, i, k]
        # Ranges before the move, and each agent's farthest visible neighbour.
        for i in range(n):
            far_sq[i] = -1.0
        for i in range(n):
            _row(old, i, i + 1, n, old_sq[i])
            acc = far_sq[i]
            for j in range(i + 1, n):
                s = old_sq[i, j]
                v = s if s <= vis_sq else -1.0
                acc = max(acc, v)
                far_sq[j] = max(far_sq[j], v)
            far_sq[i] = acc
        # The shield: scale each request to its agent's certified radius.
        for i in range(n):
            far, r = _radius(far_sq[i], visibility, margin, boundary_range)
            farthest[b, i] = far
            radius[b, i] = r
            if r == 0.0:
                for k in range(dim):
                    now[k, i] = old[k, i]
                continue
            norm_sq = 0.0
            for k in range(dim):
                norm_sq += req[b, i, k] * req[b, i, k]
            scale = r if norm_sq <= 1.0 else r / np.sqrt(norm_sq)
            for k in range(dim):
                now[k, i] = old[k, i] + scale * req[b, i, k]
        # Edge accounting on the new positions, with the exact no-loss check.
        n_reverted = 0
        while True:
            n_lost = 0
            n_gained = 0
            for i in range(n):
                far_sq[i] = -1.0
            for i in range(n):
                _row(now, i, i + 1, n, row)
                acc = far_sq[i]
                for j in range(i + 1, n):
                    s = row[j]
                    was = old_sq[i, j] <= vis_sq
                    see = s <= vis_sq
                    n_gained += see and not was
                    n_lost += was and not see
                    v = s if see else -1.0
                    acc = max(acc, v)
                    far_sq[j] = max(far_sq[j], v)
                far_sq[i] = acc
            if n_lost == 0:
                break
            # Rare (never with a positive margin in practice): undo both endpoints of each
            # lost edge and check again.
            for i in range(n):
                _row(now, i, i + 1, n, row)
                for j in range(i + 1, n):
                    if old_sq[i, j] <= vis_sq and row[j] > vis_sq:
                        for m in (i, j):
                            moved = False
                            for k in range(dim):
                                moved = moved or now[k, m] != old[k, m]
                                now[k, m] = old[k, m]
                            n_reverted += moved
        lost[b] = n_lost
        gained[b] = n_gained
        reverted[b] = n_reverted
        frozen = True
        for i in range(n):
            for k in range(dim):
                new_pos[b, i, k] = now[k, i]
            far, _ = _radius(far_sq[i], visibility, margin, boundary_range)
            farthest_next[b, i] = far
            frozen = frozen and far >= boundary_range
        absorbing_next[b] = frozen


@njit(cache=True, nogil=True)
def components(adj, out):
    """``out[b]``: number of connected components of the graph with adjacency ``adj[b]``."""
    batch, n = adj.shape[0], adj.shape[1]
    label = np.empty(n, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            label[i] = -1
        count = 0
        for s in range(n):
            if label[s] >= 0:
                continue
            label[s] = count
            top = 0
            stack[0] = s
            while top >= 0:
                u = stack[top]
                top -= 1
                for v in range(n):
                    if adj[b, u, v] and label[v] < 0:
                        label[v] = count
                        top += 1
                        stack[top] = v
            count += 1
        out[b] = count


@njit(cache=True, nogil=True)
def bfs_hops(adj, source, hops):
    """``hops[b, i]``: hop distance from ``source`` to ``i`` in ``adj[b]`` (-1 if unreachable)."""
    batch, n = adj.shape[0], adj.shape[1]
    queue = np.empty(n, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            hops[b, i] = -1
        hops[b, source] = 0
        head, tail = 0, 1
        queue[0] = source
        while head < tail:
            u = queue[head]
            head += 1
            for v in range(n):
                if adj[b, u, v] and hops[b, v] < 0:
                    hops[b, v] = hops[b, u] + 1
                    queue[tail] = v
                    tail += 1


@njit(cache=True, nogil=True)
def bfs_tree(adj, parent):
    """``parent[b, i]``: parent of ``i`` in the BFS tree from agent 0, neighbours visited in index
    order (-1 for the root and for unreachable agents)."""
    batch, n = adj.shape[0], adj.shape[1]
    queue = np.empty(n, dtype=np.int64)
    seen = np.empty(n, dtype=np.bool_)
    for b in range(batch):
        for i in range(n):
            parent[b, i] = -1
            seen[i] = False
        seen[0] = True
        head, tail = 0, 1
        queue[0] = 0
        while head < tail:
            u = queue[head]
            head += 1
            for v in range(n):
                if adj[b, u, v] and not seen[v]:
                    seen[v] = True
                    parent[b, v] = u
                    queue[tail] = v
                    tail += 1
