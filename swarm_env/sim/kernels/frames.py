"""The observation encodings' frame kernels: each agent's ranges sorted (``sorted``) or binned
(``histogram``), from all pairs (``core.RangeView``) or neighbour lists (``core.SparseView``).
Builds on ``swarm_env.sim.simd``. The encodings are ``swarm_env.task.observations``'s.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from swarm_env.sim.simd import LANES, outrank

__all__ = [
    "SENTINEL",
    "histogram_all_pairs",
    "histogram_lists",
    "sorted_all_pairs",
    "sorted_lists",
]

SENTINEL = -1.0
"""Padding of the ``sorted`` frame for absent neighbours (never a range, which is >= 0)."""


_RANK_UP_TO = 64  # neighbours up to which ranking beats sorting (measured: equal at 64)


@njit(cache=True, nogil=True, inline="always")
def _rank_descending(row, m, out, slots):
    """``out[:slots]``: the ``m <= _RANK_UP_TO`` values of ``row`` (float32, with
    ``simd.LANES`` slots of room past them) in descending order, padded with ``SENTINEL`` (the
    largest ``slots`` kept). Each value goes to its rank, the number of larger ones, ties broken
    by position (``simd.outrank``: 16 compares at a time, no data-dependent branch).

    Ranking float32 values gives the float32 of the float64 order: rounding is monotone, and
    values that round together are equal in the output."""
    for s in range(slots):
        out[s] = SENTINEL
    if m <= LANES:  # the common case: one chunk
        for j in range(m):
            rank = outrank(row, 0, row[j], j, m)
            if rank < slots:
                out[rank] = row[j]
    else:
        chunks = (m + LANES - 1) // LANES
        for j in range(m):
            rank = 0
            for c in range(chunks):
                rank += outrank(row, c * LANES, row[j], j, m)
            if rank < slots:
                out[rank] = row[j]


@njit(cache=True, nogil=True, inline="always")
def _sort_descending(row, m, out, slots):
    """``_rank_descending`` for any ``m``, by sorting ``row[:m]`` in place."""
    for s in range(slots):
        out[s] = SENTINEL
    row[:m].sort()  # ascending: the largest ranges are last
    for s in range(min(m, slots)):
        out[s] = row[m - 1 - s]


# Each frame kernel ranks in one pass and sorts the agents with more than _RANK_UP_TO neighbours
# in a second one: a sort (a call) anywhere in the hot loop makes every agent's frame slower.


@njit(cache=True, nogil=True, inline="always")
def _pack_dense(ranges, visible, b, i, visibility, packed, row):
    """``row[:m]``: agent ``i``'s visible ranges / V in neighbour order (float32); returns ``m``.
    The ranges are packed with an unconditional store (visibility is a coin flip per pair, and
    a mispredicted branch costs more than the work), and only the visible ones divided."""
    m = 0
    for j in range(ranges.shape[2]):
        packed[m] = ranges[b, i, j]
        m += visible[b, i, j]
    for j in range(m):
        row[j] = packed[j] / visibility
    return m


@njit(cache=True, nogil=True)
def _sorted_frames(ranges, visible, counts, visibility, denom, out):
    """``out[b, i] = [ranges of i's neighbours / V, descending, padded; count / denom]``."""
    batch, n, slots = ranges.shape[0], ranges.shape[1], out.shape[2] - 1
    packed = np.empty(n)
    row = np.empty(n + LANES, dtype=np.float32)
    later = np.empty(batch * n if n - 1 > _RANK_UP_TO else 0, dtype=np.int64)
    waiting = 0
    for b in range(batch):
        for i in range(n):
            out[b, i, slots] = counts[b, i] / denom
            m = _pack_dense(ranges, visible, b, i, visibility, packed, row)
            if m <= _RANK_UP_TO:
                _rank_descending(row, m, out[b, i], slots)
            else:
                later[waiting] = b * n + i
                waiting += 1
    for k in range(waiting):
        b, i = later[k] // n, later[k] % n
        m = _pack_dense(ranges, visible, b, i, visibility, packed, row)
        _sort_descending(row, m, out[b, i], slots)


@njit(cache=True, nogil=True)
def _histogram_frames(ranges, visible, counts, farthest, visibility, denom, out):
    """``out[b, i] = [neighbours per range bin / denom, count / denom, d_max / V]``."""
    batch, n, bins = ranges.shape[0], ranges.shape[1], out.shape[2] - 2
    hist = np.empty(bins, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            hist[:] = 0
            for j in range(n):
                if visible[b, i, j]:
                    hist[min(int(ranges[b, i, j] / visibility * bins), bins - 1)] += 1
            for k in range(bins):
                out[b, i, k] = hist[k] / denom
            out[b, i, bins] = counts[b, i] / denom
            out[b, i, bins + 1] = farthest[b, i] / visibility


@njit(cache=True, nogil=True, inline="always")
def _pack_lists(indptr, ranges, b, i, visibility, row):
    """``_pack_dense`` from neighbour lists: agent ``i``'s listed ranges / V; returns ``m``."""
    lo, m = indptr[b, i], indptr[b, i + 1] - indptr[b, i]
    for j in range(m):
        row[j] = ranges[lo + j] / visibility
    return m


@njit(cache=True, nogil=True)
def _sorted_frames_csr(indptr, ranges, counts, visibility, denom, out):
    """``_sorted_frames`` from neighbour lists (``core.SparseView``): each agent's listed ranges
    (in neighbour order, as the dense rows pack them), placed the same way: the same bits."""
    batch, n, slots = indptr.shape[0], indptr.shape[1] - 1, out.shape[2] - 1
    row = np.empty(n + LANES, dtype=np.float32)
    later = np.empty(batch * n if n - 1 > _RANK_UP_TO else 0, dtype=np.int64)
    waiting = 0
    for b in range(batch):
        for i in range(n):
            out[b, i, slots] = counts[b, i] / denom
            m = _pack_lists(indptr, ranges, b, i, visibility, row)
            if m <= _RANK_UP_TO:
                _rank_descending(row, m, out[b, i], slots)
            else:
                later[waiting] = b * n + i
                waiting += 1
    for k in range(waiting):
        b, i = later[k] // n, later[k] % n
        m = _pack_lists(indptr, ranges, b, i, visibility, row)
        _sort_descending(row, m, out[b, i], slots)


@njit(cache=True, nogil=True)
def _histogram_frames_csr(indptr, ranges, counts, farthest, visibility, denom, out):
    """``_histogram_frames`` from neighbour lists (``core.SparseView``): the same bits."""
    batch, n, bins = indptr.shape[0], indptr.shape[1] - 1, out.shape[2] - 2
    hist = np.empty(bins, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            hist[:] = 0
            for e in range(indptr[b, i], indptr[b, i + 1]):
                hist[min(int(ranges[e] / visibility * bins), bins - 1)] += 1
            for k in range(bins):
                out[b, i, k] = hist[k] / denom
            out[b, i, bins] = counts[b, i] / denom
            out[b, i, bins + 1] = farthest[b, i] / visibility


# The frame kernels' two forms, as ``RangeView.apply`` / ``SparseView.apply`` call them.


def sorted_all_pairs(view, visibility, denom, out):
    _sorted_frames(view.ranges, view.visible, view.n_neighbors, visibility, denom, out)


def sorted_lists(view, visibility, denom, out):
    _sorted_frames_csr(view.indptr, view.ranges, view.n_neighbors, visibility, denom, out)


def histogram_all_pairs(view, visibility, denom, out):
    _histogram_frames(
        view.ranges, view.visible, view.n_neighbors, view.farthest, visibility, denom, out
    )


def histogram_lists(view, visibility, denom, out):
    _histogram_frames_csr(
        view.indptr, view.ranges, view.n_neighbors, view.farthest, visibility, denom, out
    )
