"""The two-agent Monte Carlo's compiled loops (numba): directions on the circle, a round's
statistics."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["fill_directions", "record_round"]


@njit(cache=True, nogil=True)
def fill_directions(uniform, out, start):  # pragma: no cover - compiled
    """Fill rows ``start ..`` of ``out`` (k, 2) with unit vectors; return how many rows are filled.

    Each pair of ``uniform`` gives a point of the square ``[-1, 1)^2``; points inside the unit disk
    (and not at its centre) are kept and normalised, which makes them uniform on the circle.
    """
    k = start
    n = out.shape[0]
    for i in range(uniform.shape[0]):
        if k == n:
            break
        x = 2.0 * uniform[i, 0] - 1.0
        y = 2.0 * uniform[i, 1] - 1.0
        s = x * x + y * y
        if 0.0 < s <= 1.0:
            q = 1.0 / np.sqrt(s)
            out[k, 0] = x * q
            out[k, 1] = y * q
            k += 1
    return k


@njit(cache=True, nogil=True)
def record_round(dist, t, target, hit, sum_d, sum_d2, occupied, entries):  # pragma: no cover
    """Accumulate round ``t``'s statistics of the distances ``dist`` (batch,) of one chunk."""
    s1 = 0.0
    s2 = 0.0
    occ = 0
    new = 0
    for b in range(dist.shape[0]):
        d = dist[b]
        s1 += d
        s2 += d * d
        if d >= target:
            occ += 1
            if hit[b] == 0:
                hit[b] = t
                new += 1
    sum_d[t - 1] = s1
    sum_d2[t - 1] = s2
    occupied[t - 1] = occ
    entries[t - 1] = new
