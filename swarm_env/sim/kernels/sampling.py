"""Compiled acceptance of candidate starts (numba): a candidate is accepted when its edge density
lies in the window of its class and its visibility graph is connected."""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_env.sim.kernels.graph import _connected, _edge_count


@njit(cache=True, nogil=True, inline="always")
def _accept(cand, b, vis_sq, lo, hi, c, row, left, stack):
    """A rejection sampler's test of candidate ``b``: its edge density ``edges / (n (n - 1) /
    2)`` lies in ``[lo, hi]`` (the cheap filter) and its visibility graph is connected."""
    n = cand.shape[1]
    density = _edge_count(cand, b, vis_sq, c, row) / (n * (n - 1) / 2.0)
    return lo <= density <= hi and _connected(cand, b, vis_sq, left, stack)


@njit(cache=True, nogil=True)
def accepted(cand, vis_sq, lo, hi, out):
    """``out[b]``: ``_accept``'s test of every candidate ``cand[b]`` ``(m, n, dim)``."""
    n, dim = cand.shape[1], cand.shape[2]
    c, row = np.empty((dim, n)), np.empty(n)
    left, stack = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for b in range(cand.shape[0]):
        out[b] = _accept(cand, b, vis_sq, lo, hi, c, row, left, stack)


@njit(cache=True, nogil=True)
def first_accepted(cand, size, vis_sq, lo, hi, out):
    """``out[r]``: the first ``k < size`` whose candidate ``cand[r * size + k]`` (``(rows * size,
    n, dim)``) passes ``_accept``, or -1: candidates tested in order, stopping at each row's
    first accepted."""
    n, dim = cand.shape[1], cand.shape[2]
    c, row = np.empty((dim, n)), np.empty(n)
    left, stack = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    for r in range(out.shape[0]):
        out[r] = -1
        for k in range(size):
            if _accept(cand, r * size + k, vis_sq, lo, hi, c, row, left, stack):
                out[r] = k
                break
