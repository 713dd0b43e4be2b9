"""Compiled graph algorithms over visibility graphs (numba): components, breadth-first searches,
edge counts and connectivity, on dense adjacency or on neighbour lists (CSR)."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_env.sim.kernels.geometry import _row, _sq_range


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


@njit(cache=True, nogil=True, inline="always")
def _union(parent, i, j):
    """Join the sets of ``i`` and ``j`` (union-find: walk to the roots with path halving, the
    smaller root wins); 1 if they were apart, else 0."""
    a, c = i, j
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    while parent[c] != c:
        parent[c] = parent[parent[c]]
        c = parent[c]
    if a == c:
        return 0
    parent[max(a, c)] = min(a, c)
    return 1


@njit(cache=True, nogil=True)
def edges_and_components(pos, vis_sq, edges, components):
    """``edges[b]`` and ``components[b]``: visibility edges and connected components of swarm
    ``b``, in one pass over its pairs (the predicate ``squared range <= vis_sq``, as
    ``visibility_graph``), without an adjacency matrix: what a rejection sampler needs of many
    candidate configurations."""
    batch, n = pos.shape[0], pos.shape[1]
    parent = np.empty(n, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            parent[i] = i
        count = 0
        groups = n
        for i in range(n):
            for j in range(i + 1, n):
                if _sq_range(pos, b, i, j) <= vis_sq:
                    count += 1
                    groups -= _union(parent, i, j)
        edges[b] = count
        components[b] = groups


@njit(cache=True, nogil=True, inline="always")
def _edge_count(pos, b, vis_sq, c, row):
    """The visibility edges of swarm ``b``, with scratch ``c`` ``(dim, n)`` and ``row`` ``(n,)``:
    counted without a data-dependent branch, so the pair loop vectorises."""
    n, dim = pos.shape[1], pos.shape[2]
    for i in range(n):
        for k in range(dim):
            c[k, i] = pos[b, i, k]
    count = 0
    for i in range(n):
        _row(c, i, i + 1, n, row)
        for j in range(i + 1, n):
            count += row[j] <= vis_sq
    return count


@njit(cache=True, nogil=True, inline="always")
def _connected(pos, b, vis_sq, left, stack):
    """Whether the visibility graph of swarm ``b`` is connected, with scratch ``left`` and
    ``stack`` ``(n,)``: a search from agent 0 that scans only the agents it has not reached yet,
    and stops as soon as none is left or none can be reached."""
    n = pos.shape[1]
    for i in range(n - 1):
        left[i] = i + 1
    m = n - 1  # agents not reached yet: left[:m]
    stack[0] = 0
    top = 1
    while top > 0 and m > 0:
        top -= 1
        u = stack[top]
        k = 0
        while k < m:
            v = left[k]
            if _sq_range(pos, b, u, v) <= vis_sq:
                stack[top] = v
                top += 1
                m -= 1
                left[k] = left[m]  # swap-remove v; look at the moved one next
            else:
                k += 1
    return m == 0


@njit(cache=True, nogil=True)
def is_connected(pos, vis_sq, out):
    """``out[b]``: the visibility graph of swarm ``b`` is connected (the predicate of
    ``edges_and_components``)."""
    n = pos.shape[1]
    left = np.empty(n, dtype=np.int64)
    stack = np.empty(n, dtype=np.int64)
    for b in range(pos.shape[0]):
        out[b] = _connected(pos, b, vis_sq, left, stack)


@njit(cache=True, nogil=True)
def csr_components(indptr, neighbors, out):
    """``out[b]``: connected components of swarm ``b``'s neighbour lists (``core.SparseView``
    layout), by union-find."""
    batch, n = indptr.shape[0], indptr.shape[1] - 1
    parent = np.empty(n, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            parent[i] = i
        groups = n
        for i in range(n):
            for e in range(indptr[b, i], indptr[b, i + 1]):
                groups -= _union(parent, i, neighbors[e])
        out[b] = groups


@njit(cache=True, nogil=True)
def csr_bfs(indptr, neighbors, b, source, hops, parent, queue):
    """Breadth-first search of swarm ``b``'s neighbour lists from ``source``, neighbours in index
    order (the lists are ascending): ``hops[i]`` (-1 unreachable) and ``parent[i]`` (-1 for the
    source and the unreachable); returns the largest hop count."""
    n = indptr.shape[1] - 1
    for i in range(n):
        hops[i] = -1
        parent[i] = -1
    hops[source] = 0
    head, tail = 0, 1
    queue[0] = source
    far = 0
    while head < tail:
        u = queue[head]
        head += 1
        for e in range(indptr[b, u], indptr[b, u + 1]):
            v = neighbors[e]
            if hops[v] < 0:
                hops[v] = hops[u] + 1
                far = max(far, hops[v])
                parent[v] = u
                queue[tail] = v
                tail += 1
    return far


@njit(cache=True, nogil=True, inline="always")
def _farthest(hops, n):
    """An agent of the largest ``hops`` (the first in index order)."""
    z = 0
    for i in range(n):
        if hops[i] > hops[z]:
            z = i
    return z


@njit(cache=True, nogil=True)
def csr_hop_diameter(indptr, neighbors, b, centre, hops, parent, queue, levels):
    """The exact hop diameter of swarm ``b``'s neighbour lists, -1 if disconnected, by iFUB
    (Crescenzi et al., "On computing the diameter of real-world undirected graphs", 2013).

    A search from an agent ``u`` puts every agent on a level ``i = d(u, x)``, and two agents on
    levels below ``i`` are at most ``2 (i - 1)`` apart; so the levels are searched from the
    farthest in, each agent's eccentricity a lower bound on the diameter, until that bound
    reaches ``2 (i - 1)``. Exact for every graph, whatever ``u``; a central ``u`` ends it after
    a handful of searches where searching from every agent takes ``n``. ``u`` is the least
    eccentric of three candidates: the middles of the longest paths of two double sweeps (the
    second from the first's middle) and ``centre`` (the caller's guess: the agent nearest the
    swarm's centroid, central in a geometric graph). ``levels`` is scratch of ``n``.
    """
    n = indptr.shape[1] - 1
    csr_bfs(indptr, neighbors, b, 0, hops, parent, queue)
    for i in range(n):
        if hops[i] < 0:
            return -1
    lower = 0
    start = _farthest(hops, n)
    candidates = np.empty(3, dtype=np.int64)
    for sweep in range(2):
        far = csr_bfs(indptr, neighbors, b, start, hops, parent, queue)
        lower = max(lower, far)
        mid = _farthest(hops, n)
        for _ in range(far // 2):  # halfway back along the longest path found
            mid = parent[mid]
        candidates[sweep] = mid
        csr_bfs(indptr, neighbors, b, mid, hops, parent, queue)
        start = _farthest(hops, n)
    candidates[2] = centre
    u, ecc_u = candidates[0], n
    for c in candidates:
        ecc = csr_bfs(indptr, neighbors, b, c, hops, parent, queue)
        lower = max(lower, ecc)
        if ecc < ecc_u:
            u, ecc_u = c, ecc
    csr_bfs(indptr, neighbors, b, u, hops, parent, queue)
    # The agents by level (a counting sort of hops); after it, count[h] is where level h + 1
    # starts, so level h is levels[count[h - 1]:count[h]] (the searches below overwrite hops).
    count = np.zeros(ecc_u + 2, dtype=np.int64)
    for i in range(n):
        count[hops[i] + 1] += 1
    for k in range(1, ecc_u + 2):
        count[k] += count[k - 1]
    for i in range(n):
        levels[count[hops[i]]] = i
        count[hops[i]] += 1
    level = ecc_u
    while level > 0 and lower < 2 * level:
        best = 0
        for k in range(count[level - 1], count[level]):
            best = max(best, csr_bfs(indptr, neighbors, b, levels[k], hops, parent, queue))
        lower = max(lower, best)
        if lower > 2 * (level - 1):
            return lower
        level -= 1
    return lower
