"""A uniform-grid spatial index under the core (numba). Private: ``swarm_env.sim.core`` picks it.

Every pass of ``kernels.shield`` visits all pairs of a swarm: ``O(n^2)`` per step. Here each swarm
gets a cell list of its agents (cubic cells of side ``s = V (1 + 2**-20) / reach``, agents counting-
sorted by cell), and a pass visits, for each agent, only the agents of the ``(2 reach + 1)**dim``
cells around its own: ``O(n)`` per step at a bounded density, and memory linear in ``n`` (no
``n x n`` array anywhere).

Why every visible pair is found. A cell coordinate is ``floor(fl(fl(x - lo) / s))`` with ``lo``
the swarm's smallest coordinate on that axis. Two agents that see each other differ by at most
``V (1 + 4u)`` per axis (``u = 2**-53``; the predicate ``squared range <= range_sq_threshold(V)``
holds only within a few ulps of ``V``), and rounding perturbs each scaled coordinate by at most
``2u`` relative, i.e. by less than ``1e-10`` cells inside the coordinate bound (``2e5 + 1`` cells
per axis at most). With ``s`` larger than ``V / reach`` by ``2**-20`` (1e-6, four orders above
that) the scaled coordinates of a visible pair differ by less than ``reach``, so their cells do
too: the stencil covers them.

Cells. The cells of the swarm's bounding box are numbered ``(cx ny + cy) nz + cz`` (a 2-D swarm is
the slice ``cx = 0``). Where the box holds at most ``DENSE_FACTOR * n + 64`` cells, the cell number
is the bucket of the counting sort (dense: a row of ``2 reach + 1`` cells along the last axis is one
contiguous span of the sorted agents, so a pass reads ``(2 reach + 1)**(dim - 1)`` spans per cell
rather than ``(2 reach + 1)**dim``). Otherwise (far-apart clusters, a long diagonal line) the number
is hashed (Fibonacci, in unsigned arithmetic) into ``2**ceil(log2(2 n))`` buckets, and a pass skips
the agents of a bucket whose cell is not the one it looks for, so collisions cost time, never
correctness (ten far-apart clusters of 1000 took 1.5 to 1.7 times the step time of one disk of 10^4
at the same density). Either way memory is ``O(n)``. The price of the index is a scalar pair loop
(it scatters each pair's range into both endpoints' maxima): with every agent in one cell it visits
the same ``n (n - 1) / 2`` pairs as the all-pairs loop, 1.2 to 1.5 times slower than that loop's
vectorised rows.

Same bits as the all-pairs kernels. A squared range is formed as ``kernels.geometry._row`` forms it
(``dx * dx + dy * dy (+ dz * dz)``, coordinate order; ``fl(a - b) = -fl(b - a)``, so either order
of the pair gives the same bits), the visibility predicate is the same comparison, the radius comes
from ``kernels.shield._radius``, a move from ``kernels.shield._move`` (with fraction 1 it is
``_step``'s ``old + scale * req`` exactly), a halving from ``kernels.shield._halve`` and absorbing
from ``kernels.shield._all_settled``. Maxima (``d_max``) and counts (edges) do not depend on the
order in which pairs are visited, and the exact check marks every endpoint of a lost edge in one
pass before it halves any move, as ``_step`` does, so the halving loop does not depend on it either.

The step, per swarm: grid ``G0`` of the old positions; pass over ``G0``: ``d_max`` and the number
``E0`` of visible pairs; the move; then, until no edge is lost: grid ``G1`` of the new positions;
pass over ``G1``: ``d_max`` after, pairs visible after (``see``) and, of those, the ones visible
before too (``both``, the old squared range recomputed from the old coordinates): ``gained = see -
both`` and ``lost = E0 - both``. A pair can only be gained within ``V`` after the move, so ``G1``
finds every gained pair; a lost pair is within ``V`` before, so when ``lost > 0`` a pass over
``G0`` finds and marks its endpoints, the marked moves are halved and ``G1`` is rebuilt.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_env.sim.kernels.shield import _all_settled, _halve, _move, _radius

SIDE_SLACK = 2.0**-20
"""The cell side is ``V (1 + SIDE_SLACK) / reach``: wide enough that rounding never puts a visible
pair outside the stencil (module docstring)."""
REACH = 1
"""The stencil's cells each way that the core uses (cell side ``V (1 + SIDE_SLACK)``): measured
faster than reach 2 (side ``V / 2``, ``5**dim`` cells of a quarter (2-D) or an eighth (3-D) the
area or volume) at mean degree 8, N = 10^4, a step and the drawing of its requests, best of 5,
on a loaded 2-core machine: 3.3 against 3.7 ms in 2-D, 4.1 to 6.2 against 15.6 ms in 3-D."""
DENSE_FACTOR = 4
"""Dense cells (bucket = cell number) while the bounding box holds at most
``DENSE_FACTOR * n + 64`` cells; hashed buckets beyond."""
_MAX_CELLS = 2.0**40
"""Far more cells per axis than a swarm inside the coordinate bound spans (``2e5 + 1``): a larger
cell coordinate, or a NaN one (a coordinate that is not finite, which the core never passes), is
refused before its cast to an index (which would be undefined)."""
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # 2**64 / golden ratio (Fibonacci hashing)


@njit(cache=True, nogil=True, inline="always")
def _hash(cell, bits):
    """The bucket of a cell number among ``2**bits``: the top bits of ``cell * _GOLDEN`` in
    unsigned arithmetic (which wraps; a signed product that overflows is undefined in LLVM)."""
    return np.int64((np.uint64(cell) * _GOLDEN) >> np.uint64(64 - bits))


@njit(cache=True, nogil=True)
def _stencil(dim, reach, full, dense):
    """The stencil: rows ``(ox, oy, z_lo, z_hi)`` of cells ``(x + ox, y + oy, z + oz)`` for
    ``z_lo <= oz <= z_hi``, in the grid's axes (a 2-D swarm is the slice ``x = 0``), the own cell's
    row first. ``dense``: whole rows along z, which are contiguous in cell order (``(2 reach +
    1)**(dim - 1)`` spans instead of ``(2 reach + 1)**dim``); else single cells (hashed buckets
    are not contiguous). ``full``: every cell within ``reach``; else the own cell and the cells
    after it in lexicographic order, so that each pair of distinct cells is visited from one side
    only (the forward stencil)."""
    xr = reach if dim == 3 else 0
    side = 2 * reach + 1
    rows = (2 * xr + 1) * side
    total = rows if dense else rows * side
    out = np.zeros((total if full else total // 2 + 1, 4), dtype=np.int64)
    out[0, 2] = -reach if (dense and full) else 0
    out[0, 3] = reach if dense else 0
    m = 1
    for ox in range(-xr, xr + 1):
        for oy in range(-reach, reach + 1):
            if dense:
                if not (ox == 0 and oy == 0) and (full or ox > 0 or (ox == 0 and oy > 0)):
                    out[m, 0], out[m, 1], out[m, 2], out[m, 3] = ox, oy, -reach, reach
                    m += 1
                continue
            for oz in range(-reach, reach + 1):
                if ox == 0 and oy == 0 and oz == 0:
                    continue
                after = ox > 0 or (ox == 0 and (oy > 0 or (oy == 0 and oz > 0)))
                if full or after:
                    out[m, 0], out[m, 1], out[m, 2], out[m, 3] = ox, oy, oz, oz
                    m += 1
    return out


@njit(cache=True, nogil=True)
def _build(c, side, info, cc, key, order, start, sc, scell):
    """Cell list of the coordinates ``c`` ``(dim, n)``.

    Writes ``info`` (``[bits, nx, ny, nz, n_buckets]``; ``bits`` -1 for dense cells, else the hash
    width), ``cc[:, p]`` ``(3, n)`` the cell coordinates (a 2-D swarm's ``(0, x, y)``) and
    ``scell[p]`` the cell number ``(x ny + y) nz + z`` of the ``p``-th agent in cell order,
    ``order[p]`` its index, ``sc[:, p]`` its coordinates, and ``start[t]:start[t + 1]`` the span of
    bucket ``t`` in that order (stable: ascending index within a bucket). ``key`` is scratch
    ``(n,)``."""
    dim, n = c.shape
    box = np.ones(3, dtype=np.int64)
    cc[0, :] = 0
    for k in range(dim):
        axis = k + 3 - dim
        lo = c[k, 0]
        for i in range(n):
            lo = min(lo, c[k, i])
        hi = 0
        for i in range(n):
            f = np.floor((c[k, i] - lo) / side)
            if not f < _MAX_CELLS:  # NaN or inf (never from the core, which checks positions)
                raise ValueError("grid index: coordinates must be finite and within the bound")
            v = np.int64(f)
            cc[axis, i] = v  # cell coordinates by agent index for now
            hi = max(hi, v)
        box[axis] = hi + 1
    nx, ny, nz = box[0], box[1], box[2]
    cells = float(nx) * float(ny) * float(nz)
    if cells <= DENSE_FACTOR * n + 64:
        bits = -1
        n_buckets = nx * ny * nz
    else:
        bits = 1
        while (1 << bits) < 2 * n:
            bits += 1
        n_buckets = 1 << bits
    info[0], info[1], info[2], info[3], info[4] = bits, nx, ny, nz, n_buckets
    for t in range(n_buckets + 1):
        start[t] = 0
    for i in range(n):
        cell = (cc[0, i] * ny + cc[1, i]) * nz + cc[2, i]
        scell[i] = cell  # by agent index for now; in cell order below
        key[i] = cell if bits < 0 else _hash(cell, bits)
        start[key[i] + 1] += 1
    for t in range(n_buckets):
        start[t + 1] += start[t]
    for i in range(n):  # counting sort; start[t] runs ahead and is shifted back below
        p = start[key[i]]
        start[key[i]] = p + 1
        order[p] = i
    for t in range(n_buckets, 0, -1):
        start[t] = start[t - 1]
    start[0] = 0
    for p in range(n):  # key becomes the cell number in cell order
        key[p] = scell[order[p]]
    for p in range(n):
        scell[p] = key[p]
    # Cell coordinates and coordinates in cell order (cc by index is overwritten via key).
    for k in range(3):
        for p in range(n):
            key[p] = cc[k, order[p]]
        for p in range(n):
            cc[k, p] = key[p]
    for k in range(dim):
        for p in range(n):
            sc[k, p] = c[k, order[p]]


@njit(cache=True, nogil=True, inline="always")
def _spans(info, stencil, cc, scell, start, p, spans):
    """The spans of candidates around the ``p``-th agent (cell order) of a grid, the own cell's
    row first: ``spans[m] = (lo, hi, cell)``, the candidates ``lo <= q < hi`` (with hashed
    buckets, only those whose cell number is ``cell``; the others share the bucket by collision).
    Returns the number of spans."""
    bits, nx, ny, nz = info[0], info[1], info[2], info[3]
    x, y, z = cc[0, p], cc[1, p], cc[2, p]
    m = 0
    for o in range(stencil.shape[0]):
        tx, ty = x + stencil[o, 0], y + stencil[o, 1]
        if tx < 0 or tx >= nx or ty < 0 or ty >= ny:
            continue
        z0, z1 = max(z + stencil[o, 2], 0), min(z + stencil[o, 3], nz - 1)
        if z0 > z1:
            continue
        cell = (tx * ny + ty) * nz + z0
        if bits < 0:
            lo, hi = start[cell], start[cell + z1 - z0 + 1]
        else:
            t = _hash(cell, bits)
            lo, hi = start[t], start[t + 1]
        if lo < hi or o == 0:
            spans[m, 0], spans[m, 1], spans[m, 2] = lo, hi, cell
            m += 1
    return m


@njit(cache=True, nogil=True, inline="always")
def _sq(c, i, j):
    """Squared range of ``i`` and ``j`` (coordinates ``c`` ``(dim, n)``), as
    ``kernels.geometry._row``."""
    if c.shape[0] == 2:
        dx = c[0, i] - c[0, j]
        dy = c[1, i] - c[1, j]
        return dx * dx + dy * dy
    dx = c[0, i] - c[0, j]
    dy = c[1, i] - c[1, j]
    dz = c[2, i] - c[2, j]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True, nogil=True)
def _alloc(dim, n):
    return (
        np.empty(5, dtype=np.int64),
        np.empty((3, n), dtype=np.int64),
        np.empty(n, dtype=np.int64),
        np.empty(n, dtype=np.int64),
        np.empty(max(DENSE_FACTOR * n + 64, 4 * n) + 1, dtype=np.int64),
        np.empty((dim, n)),
        np.empty(n, dtype=np.int64),
    )


@njit(cache=True, nogil=True, inline="always")
def _group(info, offsets, cc, scell, start, p, spans):
    """The run of agents ``p <= q < g`` (cell order) that share the ``p``-th agent's cell, and the
    spans around that cell (``_spans`` from ``p``'s own cell onwards, the own cell's from the start
    of its bucket). Returns ``(g, number of spans)``; a pass visits, for each agent ``p'`` of the
    run, the own cell's span from ``p' + 1`` and every other span whole."""
    n = scell.shape[0]
    g = p + 1
    while g < n and scell[g] == scell[p]:
        g += 1
    return g, _spans(info, offsets, cc, scell, start, p, spans)


@njit(cache=True, nogil=True)
def _far_before(info, cc, order, start, sc, scell, offsets, vis_sq, fs, spans):
    """``fs[p]``: largest visible squared range of the ``p``-th agent (cell order; -1 with
    none). Returns the number of visible pairs. Branch-free in the pair loop: a visibility test
    is about as likely to fail as to pass."""
    n = sc.shape[1]
    hashed = info[0] >= 0
    for p in range(n):
        fs[p] = -1.0
    edges = 0
    p0 = 0
    while p0 < n:
        g, m = _group(info, offsets, cc, scell, start, p0, spans)
        for p in range(p0, g):
            acc = fs[p]
            for a in range(m):
                lo, hi, cell = spans[a, 0], spans[a, 1], spans[a, 2]
                if a == 0:
                    lo = p + 1
                for q in range(lo, hi):
                    if hashed and scell[q] != cell:
                        continue
                    s = _sq(sc, p, q)
                    see = s <= vis_sq
                    v = s if see else -1.0
                    edges += see
                    acc = max(acc, v)
                    fs[q] = max(fs[q], v)
            fs[p] = acc
        p0 = g
    return edges


@njit(cache=True, nogil=True)
def _far_after(info, cc, order, start, sc, scell, offsets, old, vis_sq, fs, spans):
    """As ``_far_before`` over the grid of the new positions; returns ``(see, both)``: the pairs
    visible now, and those of them that were visible at ``old`` ``(dim, n)`` (the old
    coordinates in this grid's cell order: read along with ``sc``, and branch-free)."""
    n = sc.shape[1]
    hashed = info[0] >= 0
    for p in range(n):
        fs[p] = -1.0
    see = 0
    both = 0
    p0 = 0
    while p0 < n:
        g, m = _group(info, offsets, cc, scell, start, p0, spans)
        for p in range(p0, g):
            acc = fs[p]
            for a in range(m):
                lo, hi, cell = spans[a, 0], spans[a, 1], spans[a, 2]
                if a == 0:
                    lo = p + 1
                for q in range(lo, hi):
                    if hashed and scell[q] != cell:
                        continue
                    s = _sq(sc, p, q)
                    ok = s <= vis_sq
                    v = s if ok else -1.0
                    see += ok
                    acc = max(acc, v)
                    fs[q] = max(fs[q], v)
                    both += ok & (_sq(old, p, q) <= vis_sq)
            fs[p] = acc
        p0 = g
    return see, both


@njit(cache=True, nogil=True)
def _mark_lost(info, cc, order, start, sc, scell, offsets, now, vis_sq, cuts, spans):
    """Over the grid of the old positions: each endpoint of a pair visible there and not at
    ``now`` ``(dim, n)`` is marked once (``cuts[i]`` made negative, ``-cuts - 1``)."""
    n = sc.shape[1]
    hashed = info[0] >= 0
    for p in range(n):
        m = _spans(info, offsets, cc, scell, start, p, spans)
        i = order[p]
        for a in range(m):
            lo, hi, cell = spans[a, 0], spans[a, 1], spans[a, 2]
            if a == 0:
                lo = p + 1
            for q in range(lo, hi):
                if hashed and scell[q] != cell:
                    continue
                j = order[q]
                if _sq(sc, p, q) <= vis_sq and not _sq(now, i, j) <= vis_sq:
                    if cuts[i] >= 0.0:
                        cuts[i] = -cuts[i] - 1.0
                    if cuts[j] >= 0.0:
                        cuts[j] = -cuts[j] - 1.0


@njit(cache=True, nogil=True)
def shielded_step(
    pos,
    req,
    active,
    moving,
    visibility,
    vis_sq,
    margin,
    boundary_range,
    reach,
    new_pos,
    radius,
    farthest,
    farthest_next,
    lost,
    gained,
    reverted,
    absorbing_next,
):
    """``kernels.shield.shielded_step`` (same arguments, and ``reach``: the stencil's cells each
    way),
    on cell lists: the same bits in every output, in time and memory linear in ``n`` at a bounded
    density (module docstring)."""
    some = moving.shape[0] > 0
    batch, n, dim = pos.shape
    side = visibility * (1.0 + SIDE_SLACK) / reach
    dense_st, hashed_st = _stencil(dim, reach, False, True), _stencil(dim, reach, False, False)
    spans = np.empty((hashed_st.shape[0], 3), dtype=np.int64)
    old = np.empty((dim, n))
    now = np.empty((dim, n))
    was = np.empty((dim, n))
    fs = np.empty(n)
    far_sq = np.empty(n)
    cuts = np.empty(n)
    info0, cc0, key0, order0, start0, sc0, scell0 = _alloc(dim, n)
    info1, cc1, key1, order1, start1, sc1, scell1 = _alloc(dim, n)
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
        _build(old, side, info0, cc0, key0, order0, start0, sc0, scell0)
        st0 = dense_st if info0[0] < 0 else hashed_st
        edges = _far_before(info0, cc0, order0, start0, sc0, scell0, st0, vis_sq, fs, spans)
        for p in range(n):
            far_sq[order0[p]] = fs[p]
        # The shield (kernels.shield._step's rule): each request scaled to its agent's radius.
        for i in range(n):
            far, r = _radius(far_sq[i], visibility, margin, boundary_range)
            farthest[b, i] = far
            if some and not moving[b, i]:
                r = 0.0
            radius[b, i] = r
            if r == 0.0:
                for k in range(dim):
                    now[k, i] = old[k, i]
            else:
                _move(req, b, i, r, 1.0, old, now)
        # Edge accounting on the new positions, with the exact no-loss check.
        n_reverted = 0
        first_cut = True
        while True:
            _build(now, side, info1, cc1, key1, order1, start1, sc1, scell1)
            st1 = dense_st if info1[0] < 0 else hashed_st
            for k in range(dim):  # the old coordinates in the new grid's order
                for p in range(n):
                    was[k, p] = old[k, order1[p]]
            see, both = _far_after(
                info1, cc1, order1, start1, sc1, scell1, st1, was, vis_sq, fs, spans
            )
            n_lost = edges - both
            n_gained = see - both
            if n_lost == 0:
                break
            if first_cut:
                first_cut = False
                for i in range(n):
                    cuts[i] = 0.0
            _mark_lost(info0, cc0, order0, start0, sc0, scell0, st0, now, vis_sq, cuts, spans)
            marked = False
            for m in range(n):
                if cuts[m] >= 0.0:
                    continue
                marked = True
                cuts[m] = -cuts[m]
                n_reverted += _halve(req, b, m, cuts[m], radius[b, m], old, now)
            if not marked:  # the two grids disagree on a pair: never, by the cell side's bound
                raise RuntimeError("grid step: an edge counted lost that no cell pair holds")
        lost[b] = n_lost
        gained[b] = n_gained
        reverted[b] = n_reverted
        for p in range(n):
            far_sq[order1[p]] = fs[p]
        frozen = True
        for i in range(n):
            for k in range(dim):
                new_pos[b, i, k] = now[k, i]
            far, _ = _radius(far_sq[i], visibility, margin, boundary_range)
            farthest_next[b, i] = far
            frozen = frozen and far >= boundary_range
        absorbing_next[b] = frozen or _all_settled(
            now, farthest_next, b, visibility, margin, boundary_range
        )


@njit(cache=True, nogil=True)
def view_counts(pos, vis_sq, visibility, margin, boundary_range, reach, n_neighbors, far, radius):
    """The sparse range view's first pass: ``n_neighbors``, ``far`` (``d_max``) and ``radius``
    ``(B, n)``, equal bit for bit to ``kernels.shield.range_view``'s."""
    batch, n, dim = pos.shape
    side = visibility * (1.0 + SIDE_SLACK) / reach
    dense_st, hashed_st = _stencil(dim, reach, False, True), _stencil(dim, reach, False, False)
    spans = np.empty((hashed_st.shape[0], 3), dtype=np.int64)
    c = np.empty((dim, n))
    fs = np.empty(n)
    count = np.empty(n, dtype=np.int64)
    info, cc, key, order, start, sc, scell = _alloc(dim, n)
    for b in range(batch):
        for i in range(n):
            for k in range(dim):
                c[k, i] = pos[b, i, k]
        _build(c, side, info, cc, key, order, start, sc, scell)
        hashed = info[0] >= 0
        st = hashed_st if hashed else dense_st
        for p in range(n):
            fs[p] = -1.0
            count[p] = 0
        p0 = 0
        while p0 < n:
            g, m = _group(info, st, cc, scell, start, p0, spans)
            for p in range(p0, g):
                for a in range(m):
                    lo, hi, cell = spans[a, 0], spans[a, 1], spans[a, 2]
                    if a == 0:
                        lo = p + 1
                    for q in range(lo, hi):
                        if hashed and scell[q] != cell:
                            continue
                        s = _sq(sc, p, q)
                        see = s <= vis_sq
                        v = s if see else -1.0
                        count[p] += see
                        count[q] += see
                        fs[p] = max(fs[p], v)
                        fs[q] = max(fs[q], v)
            p0 = g
        for p in range(n):
            i = order[p]
            n_neighbors[b, i] = count[p]
            far[b, i], radius[b, i] = _radius(fs[p], visibility, margin, boundary_range)


@njit(cache=True, nogil=True)
def view_fill(pos, vis_sq, visibility, reach, indptr, neighbors, ranges):
    """The sparse range view's second pass: with ``indptr`` ``(B, n + 1)`` filled (offsets into
    the flat ``neighbors`` and ``ranges``), write each agent's visible neighbours in ascending
    index order and their ranges (``sqrt`` of the squared range, as
    ``kernels.shield.range_view``)."""
    batch, n, dim = pos.shape
    side = visibility * (1.0 + SIDE_SLACK) / reach
    dense_st, hashed_st = _stencil(dim, reach, True, True), _stencil(dim, reach, True, False)
    spans = np.empty((hashed_st.shape[0], 3), dtype=np.int64)
    c = np.empty((dim, n))
    rank = np.empty(n, dtype=np.int64)
    cursor = np.empty(n, dtype=np.int64)
    info, cc, key, order, start, sc, scell = _alloc(dim, n)
    for b in range(batch):
        for i in range(n):
            for k in range(dim):
                c[k, i] = pos[b, i, k]
        _build(c, side, info, cc, key, order, start, sc, scell)
        hashed = info[0] >= 0
        st = hashed_st if hashed else dense_st
        for p in range(n):
            rank[order[p]] = p
        for i in range(n):
            cursor[i] = indptr[b, i]
        # j in ascending order, appended to the row of each of its neighbours: sorted rows.
        for j in range(n):
            p = rank[j]
            m = _spans(info, st, cc, scell, start, p, spans)
            for a in range(m):
                lo, hi, cell = spans[a, 0], spans[a, 1], spans[a, 2]
                for q in range(lo, hi):
                    if q == p or (hashed and scell[q] != cell):
                        continue
                    s = _sq(sc, p, q)
                    if s <= vis_sq:
                        i = order[q]
                        neighbors[cursor[i]] = j
                        ranges[cursor[i]] = np.sqrt(s)
                        cursor[i] += 1
