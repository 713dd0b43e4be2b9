"""The shield's compiled loops (numba): the range view, the certified radius and the shielded and
free steps. Private: import the public functions of ``swarm_env.sim.core``.

Why numba: a shielded step needs, per swarm, two passes over all pairs (ranges before and after the
move) plus the move itself. In plain numpy every pass materialises ``(batch, n, n, dim)``
temporaries; fused into one loop per swarm the data stays in L1 and a step costs a few
nanoseconds per pair. All arithmetic is plain IEEE float64 (no ``fastmath``), written with an
explicit operation order so that a numpy re-computation of the same quantity agrees bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_env.sim.kernels.geometry import _row, _sq_range


@njit(cache=True, nogil=True, inline="always")
def _radius(far_sq, visibility, margin, boundary_range):
    far = np.sqrt(far_sq) if far_sq > 0.0 else 0.0
    if far >= boundary_range:
        return far, 0.0
    return far, (visibility - far) * 0.5 - margin * visibility


# ``band.SETTLE_COORDINATE`` and ``band.SETTLE_VISIBILITY``, written out so that numba's cache of
# the kernels below depends on this file only (a test holds them equal).
_SETTLE_COORDINATE = 2.0**-52
_SETTLE_VISIBILITY = 2.0**-49
# A move the exact check has halved this many times is put back where it was.
_MAX_HALVINGS = 60

EVERYONE = np.zeros((0, 0), dtype=np.bool_)
"""The ``moving`` of a round in which every agent moves (the synchronous model)."""


@njit(cache=True, nogil=True, inline="always")
def _settle_bound(c, i, visibility):
    """The settle bound of agent ``i`` (coordinates ``c`` (dim, n)), ``swarm_env.sim.band``: float64
    cannot certify any move of a free agent whose radius is at most this."""
    big = 0.0
    for k in range(c.shape[0]):
        big = max(big, abs(c[k, i]))
    return _SETTLE_COORDINATE * big + _SETTLE_VISIBILITY * visibility


@njit(cache=True, nogil=True, inline="always")
def _all_settled(c, far, b, visibility, margin, boundary_range):
    """Whether every free agent of swarm ``b`` (coordinates ``c``, ``d_max`` ``far[b]``) has a
    radius (``_radius``'s, from ``far``) at most its ``_settle_bound``."""
    for i in range(c.shape[1]):
        if far[b, i] >= boundary_range:
            continue
        r = (visibility - far[b, i]) * 0.5 - margin * visibility
        if r > _settle_bound(c, i, visibility):
            return False
    return True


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
def _move(req, b, i, r, fraction, old, now):
    """``now[:, i] = old[:, i] + (r * agent i's request, projected onto the unit sphere when
    longer than 1) * fraction`` (1, or a power of 2 for a halved move).

    The plain ``r / sqrt(norm_sq) * req`` wherever the squared norm is finite (the step's hot
    loop writes that out itself); a finite request too long for it (beyond about 1.3e154) is
    divided by its largest component ``big`` first. A request that is not finite (a NaN or an
    infinity, which the callers refuse) leaves the agent where it was: no coordinate ever
    becomes NaN, so every loop over the new positions terminates."""
    norm_sq = 0.0
    for k in range(req.shape[2]):
        norm_sq += req[b, i, k] * req[b, i, k]
    big = 1.0
    if not norm_sq < np.inf:  # too long to square, or not finite
        big = 0.0
        for k in range(req.shape[2]):
            big = max(big, abs(req[b, i, k]))
        norm_sq = np.nan
        if 0.0 < big < np.inf:  # else an infinity, or only NaNs (which max passes over)
            norm_sq = 0.0
            for k in range(req.shape[2]):
                t = req[b, i, k] / big
                norm_sq += t * t
        if not norm_sq < np.inf:  # NaN: a component was NaN or infinite
            for k in range(req.shape[2]):
                now[k, i] = old[k, i]
            return
    scale = r if norm_sq <= 1.0 else r / np.sqrt(norm_sq)
    for k in range(req.shape[2]):
        now[k, i] = old[k, i] + scale * (req[b, i, k] / big) * fraction


@njit(cache=True, nogil=True, inline="always")
def _halve(req, b, m, cuts, r, old, now):
    """The exact check's rule for agent ``m`` marked ``cuts`` times (a float, 1 the first time):
    its move from ``old`` becomes ``r`` times its request times ``0.5**cuts`` in ``now``, or is
    undone after ``_MAX_HALVINGS`` (or when ``r`` is 0). Returns 1 when this is the first cut of
    an agent that had moved (the ``reverted`` count), else 0."""
    moved = False
    for k in range(old.shape[0]):
        moved = moved or now[k, m] != old[k, m]
    first = moved and cuts == 1.0
    if cuts > _MAX_HALVINGS or r == 0.0:
        for k in range(old.shape[0]):
            now[k, m] = old[k, m]
    else:
        _move(req, b, m, r, 0.5**cuts, old, now)
    return 1 if first else 0


@njit(cache=True, nogil=True)
def _step(
    pos,
    req,
    active,
    moving,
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
    write_view,
    ranges,
    visible,
    n_neighbors,
    view_radius,
    diameter,
):
    """``shielded_step``; with ``write_view`` (every swarm active) also the range view of the
    new positions and each swarm's diameter, as ``observed_shielded_step`` documents. One body
    for both: the shield is written once. ``moving`` ``(B, n)``, or ``(0, n)`` for all: the
    agents that move this round (the others get radius 0 and stay)."""
    some = moving.shape[0] > 0
    batch, n, dim = pos.shape
    old = np.empty((dim, n))  # coordinates of one swarm, one row per axis
    now = np.empty((dim, n))
    old_sq = np.empty((n, n))
    row = np.empty(n)
    row_bits = row.view(np.int64)
    widest_bits = np.empty(1, dtype=np.int64)
    widest_sq = widest_bits.view(np.float64)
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
            if some and not moving[b, i]:
                r = 0.0
            radius[b, i] = r
            if r == 0.0:
                for k in range(dim):
                    now[k, i] = old[k, i]
                continue
            norm_sq = 0.0
            for k in range(dim):
                norm_sq += req[b, i, k] * req[b, i, k]
            if not norm_sq < np.inf:  # too long to square (or not finite): see _move
                _move(req, b, i, r, 1.0, old, now)
                continue
            scale = r if norm_sq <= 1.0 else r / np.sqrt(norm_sq)
            for k in range(dim):
                now[k, i] = old[k, i] + scale * req[b, i, k]
        # Edge accounting on the new positions, with the exact no-loss check.
        n_reverted = 0
        first_cut = True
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
            # Never with a margin >= band.MARGIN_FLOOR inside the coordinate bound: halve the moves
            # of both endpoints of each lost edge (once per pass) and check again. The diagonal of
            # old_sq (never read) counts each agent's halvings, negated while marked in a pass.
            if first_cut:
                first_cut = False
                for i in range(n):
                    old_sq[i, i] = 0.0
            for i in range(n):
                _row(now, i, i + 1, n, row)
                for j in range(i + 1, n):
                    if old_sq[i, j] <= vis_sq and not row[j] <= vis_sq:  # as n_lost counts
                        for m in (i, j):
                            if old_sq[m, m] >= 0.0:
                                old_sq[m, m] = -old_sq[m, m] - 1.0
            for m in range(n):
                if old_sq[m, m] >= 0.0:
                    continue
                cuts = -old_sq[m, m]
                old_sq[m, m] = cuts
                n_reverted += _halve(req, b, m, cuts, radius[b, m], old, now)
        lost[b] = n_lost
        gained[b] = n_gained
        reverted[b] = n_reverted
        frozen = True
        for i in range(n):
            for k in range(dim):
                new_pos[b, i, k] = now[k, i]
            far, r = _radius(far_sq[i], visibility, margin, boundary_range)
            farthest_next[b, i] = far
            if write_view:
                view_radius[b, i] = r
            frozen = frozen and far >= boundary_range
        # Every agent locked, or else every free one settled (never with the default band inside
        # the coordinate bound: see band).
        absorbing_next[b] = frozen or _all_settled(
            now, farthest_next, b, visibility, margin, boundary_range
        )
        if write_view:  # what the agents sense now: one more pass, over the final positions
            # Whole rows, written in order (both triangles: (x_j - x_i)^2 == (x_i - x_j)^2 to
            # the bit, and contiguous rows vectorise where a mirrored triangle cannot). The
            # widest pair is the largest bit pattern: squared ranges are finite and >= +0, which
            # order as int64 as they do as floats, and an integer max vectorises where a float
            # max (without fast-math) does not.
            widest = 0
            for i in range(n):
                _row(now, i, 0, n, row)
                count = 0
                for j in range(n):
                    widest = max(widest, row_bits[j])
                    ranges[b, i, j] = np.sqrt(row[j])
                    see = row[j] <= vis_sq
                    visible[b, i, j] = see
                    count += see
                visible[b, i, i] = False
                n_neighbors[b, i] = count - 1  # row[i] = 0 counted itself
            widest_bits[0] = widest
            diameter[b] = np.sqrt(widest_sq[0])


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
    radius times the (projected) request. A request too long for its squared norm to be finite
    (beyond about 1.3e154) is divided by its largest component first; below that the arithmetic
    is the plain one. After the move every pair that was visible is checked in the same predicate
    (squared range <= ``vis_sq``, see ``core.range_sq_threshold``); if one crossed, the moves of
    both endpoints are halved and the pass repeats. It terminates: an endpoint halved more than
    ``_MAX_HALVINGS`` times is put back where it was, and a pair whose endpoints both stayed keeps
    its old range exactly. ``reverted`` counts the agents whose move was shortened.
    ``absorbing_next``: every agent locked or settled (``band``). A swarm with ``active[b]`` False
    is taken as absorbing: it is copied unchanged and its ``farthest`` is taken from
    ``farthest_next`` as passed in. ``moving`` ``(B, n)`` (or ``(0, n)``: every agent) marks the
    agents activated this round; the others have radius 0 (``radius`` is the radius each agent
    moved by) and stay, which keeps the certificate: a pair's distance grows by at most the sum
    of its endpoints' radii, whoever moves.
    """
    n = pos.shape[1]
    _step(
        pos,
        req,
        active,
        moving,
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
        False,
        np.empty((0, n, n)),
        np.empty((0, n, n), dtype=np.bool_),
        np.empty((0, n), dtype=np.int64),
        np.empty((0, n)),
        np.empty(0),
    )


@njit(cache=True, nogil=True)
def observed_shielded_step(
    pos,
    req,
    moving,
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
    ranges,
    visible,
    n_neighbors,
    view_radius,
    diameter,
):
    """``shielded_step`` of every swarm, and in the same pass what the agents then sense: the
    range view of the new positions (``ranges``, ``visible``, ``n_neighbors``; ``farthest_next``
    is its ``d_max`` and ``view_radius`` its certified radius), equal bit for bit to
    ``range_view`` of the new positions, and ``diameter[b]``, the range of swarm ``b``'s farthest
    pair (``sqrt`` of the largest squared range, which is the largest range)."""
    _step(
        pos,
        req,
        np.ones(pos.shape[0], dtype=np.bool_),
        moving,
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
        True,
        ranges,
        visible,
        n_neighbors,
        view_radius,
        diameter,
    )


@njit(cache=True, nogil=True)
def free_step(pos, req, radius, vis_sq, new_pos, lost, gained, lost_by_agent):
    """Every agent moves by ``radius[b, i]`` times its request (projected onto the unit sphere
    when longer, as ``shielded_step``), with no check: edges may break. ``lost[b]`` and
    ``gained[b]`` count the visibility edges (the step's predicate, on the true positions) lost
    and gained, ``lost_by_agent[b, i]`` the lost edges agent ``i`` was an end of."""
    batch, n, dim = pos.shape
    old = np.empty((dim, n))
    now = np.empty((dim, n))
    before = np.empty(n)
    after = np.empty(n)
    for b in range(batch):
        for i in range(n):
            for k in range(dim):
                old[k, i] = pos[b, i, k]
                now[k, i] = old[k, i]
            lost_by_agent[b, i] = 0
        for i in range(n):
            if radius[b, i] != 0.0:
                _move(req, b, i, radius[b, i], 1.0, old, now)
        n_lost = 0
        n_gained = 0
        for i in range(n):
            _row(old, i, i + 1, n, before)
            _row(now, i, i + 1, n, after)
            for j in range(i + 1, n):
                was = before[j] <= vis_sq
                see = after[j] <= vis_sq
                if was and not see:
                    n_lost += 1
                    lost_by_agent[b, i] += 1
                    lost_by_agent[b, j] += 1
                n_gained += see and not was
        lost[b] = n_lost
        gained[b] = n_gained
        for i in range(n):
            for k in range(dim):
                new_pos[b, i, k] = now[k, i]


@njit(cache=True, nogil=True)
def measure_ranges(
    ranges,
    visible,
    noise,
    model,
    sigma,
    visibility,
    margin,
    sensor_margin,
    boundary_range,
    far,
    radius,
):
    """In place: each visible ``ranges[b, i, j]`` (agent ``i``'s range of ``j``) becomes what
    ``i`` measures, with standard normals ``noise[b, i, j]``: model 0 ``d + sigma V z``, 1
    ``d (1 + sigma z)``, 2 ``d`` rounded to the nearest multiple of ``sigma V`` (halves up);
    clipped to ``[0, V]``. ``far[b, i]`` becomes the largest measured range (0 with no
    neighbour) and ``radius[b, i]`` the robust radius ``(V - far) / 2 - margin V -
    sensor_margin / 2``, 0 where ``far >= boundary_range`` (locked) or where it is negative."""
    batch, n = far.shape
    resolution = sigma * visibility
    for b in range(batch):
        for i in range(n):
            widest = 0.0
            for j in range(n):
                if not visible[b, i, j]:
                    continue
                d = ranges[b, i, j]
                if model == 0:
                    m = d + resolution * noise[b, i, j]
                elif model == 1:
                    m = d * (1.0 + sigma * noise[b, i, j])
                else:
                    m = np.floor(d / resolution + 0.5) * resolution
                m = min(max(m, 0.0), visibility)
                ranges[b, i, j] = m
                widest = max(widest, m)
            far[b, i] = widest
            r = 0.0
            if widest < boundary_range:
                r = (visibility - widest) * 0.5 - margin * visibility - 0.5 * sensor_margin
                r = max(r, 0.0)
            radius[b, i] = r
