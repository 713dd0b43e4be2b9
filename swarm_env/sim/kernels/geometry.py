"""Compiled loops over coordinates (numba): squared ranges, the widest pair and coordinate, and
the body-to-world rotation of requests. Arithmetic as in ``shield``: plain IEEE float64 in an
explicit order, so that numpy re-computations agree bit for bit."""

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


_FLOAT_MAX = 1.7976931348623157e308  # the largest finite float64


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
def widest_coordinate(pos, out):
    """``out[b]``: the largest ``|x|`` of any coordinate of swarm ``b`` (``pos`` ``(B, n, dim)``,
    finite): numpy's ``np.abs(pos).max(axis=(1, 2))`` without its temporary."""
    for b in range(pos.shape[0]):
        widest = 0.0
        for i in range(pos.shape[1]):
            for k in range(pos.shape[2]):
                widest = max(widest, abs(pos[b, i, k]))
        out[b] = widest


@njit(cache=True, nogil=True)
def rotate_2d(frames, body, out):
    """``out[a, k] = frames[a, k, 0] * body[a, 0] + frames[a, k, 1] * body[a, 1]`` over
    ``(m, 2, 2)`` and ``(m, 2)``: numpy's ``f[..., :, 0] * x + f[..., :, 1] * y`` (two products,
    then their sum), the same bits without its temporaries. A finite row whose result overflows
    is rotated at a quarter of its length (``actions.to_world``): finite in, finite out."""
    for a in range(frames.shape[0]):
        x, y = body[a, 0], body[a, 1]
        u = frames[a, 0, 0] * x + frames[a, 0, 1] * y
        v = frames[a, 1, 0] * x + frames[a, 1, 1] * y
        if not (abs(u) <= _FLOAT_MAX and abs(v) <= _FLOAT_MAX):  # overflowed (or not finite)
            x, y = x * 0.25, y * 0.25
            u = frames[a, 0, 0] * x + frames[a, 0, 1] * y
            v = frames[a, 1, 0] * x + frames[a, 1, 1] * y
        out[a, 0] = u
        out[a, 1] = v


@njit(cache=True, nogil=True)
def scale_directions(direction, length, out):
    """``out[..., :] = direction / ||direction|| * length`` over ``(m, n, dim)``, in the order
    numpy's ``direction / np.linalg.norm(direction, axis=-1, keepdims=True) * length[..., None]``
    takes (the same bits, without its temporaries)."""
    m, n, dim = direction.shape
    for a in range(m):
        for i in range(n):
            s = 0.0
            for k in range(dim):
                s += direction[a, i, k] * direction[a, i, k]
            norm = np.sqrt(s)
            for k in range(dim):
                out[a, i, k] = (direction[a, i, k] / norm) * length[a, i]


@njit(cache=True, nogil=True)
def widest_pair(pos, out):
    """``out[b]``: the largest squared range of swarm ``b`` (``_sq_range``, so the same bits as an
    all-pairs maximum), in time near linear for spread-out swarms: agents are taken by distance
    from the centroid, farthest first, and a pair ``(i, j)`` is skipped once ``r_i + r_j`` (an
    upper bound of its range, padded for rounding) cannot beat the best found."""
    batch, n, dim = pos.shape
    r = np.empty(n)
    for b in range(batch):
        centre = np.zeros(dim)
        for i in range(n):
            for k in range(dim):
                centre[k] += pos[b, i, k]
        for k in range(dim):
            centre[k] /= n
        for i in range(n):
            s = 0.0
            for k in range(dim):
                t = pos[b, i, k] - centre[k]
                s += t * t
            r[i] = np.sqrt(s)
        order = np.argsort(-r)
        best_sq = 0.0
        best = 0.0
        pad = 1.0 + 1e-9  # the bound r_i + r_j, computed in floating point, padded
        for a in range(n):
            i = order[a]
            if (r[i] + r[order[0]]) * pad < best:
                break
            for c in range(a + 1, n):
                j = order[c]
                if (r[i] + r[j]) * pad < best:
                    break
                s = _sq_range(pos, b, i, j)
                if s > best_sq:
                    best_sq = s
                    best = np.sqrt(s)
        out[b] = best_sq
