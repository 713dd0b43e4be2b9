"""A plain-numpy restatement of the shielded step: the executable specification of the kernel.

It computes the same quantities with the same float64 operations in the same order, so with the
default band (where the kernel's exact no-loss check never has to undo a move) the two agree bit
for bit; the tests hold the kernel to it, and ``swarm-env bench`` times it for scale. It is not
used by any simulation path.
"""

from __future__ import annotations

import numpy as np

from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import range_sq_threshold


def squared_ranges(pos: np.ndarray) -> np.ndarray:
    """``(batch, n, n)`` squared ranges, summed over coordinates in order."""
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    sq = diff[..., 0] * diff[..., 0]
    for k in range(1, pos.shape[2]):
        sq += diff[..., k] * diff[..., k]
    return sq


def reference_step(
    pos: np.ndarray, req: np.ndarray, visibility: float, band: ToleranceBand = DEFAULT_BAND
) -> dict[str, np.ndarray]:
    """Positions after one shielded round and the edge accounting, without the no-loss check.

    Requests are projected onto the unit sphere as in the kernel, for every finite request.
    """
    n = pos.shape[1]
    off_diag = ~np.eye(n, dtype=bool)
    vis_sq = range_sq_threshold(visibility)
    before = squared_ranges(pos)
    seen = (before <= vis_sq) & off_diag
    far = np.sqrt(np.where(seen, before, 0.0).max(axis=2))
    radius = (visibility - far) * 0.5 - band.margin * visibility
    radius[far >= band.boundary_range(visibility)] = 0.0
    # A finite request too long to square (beyond about 1.3e154) is divided by its largest
    # component first; every other request is used as it is (``req / 1.0`` is ``req``).
    with np.errstate(over="ignore"):
        norm_sq = (req * req).sum(axis=2)
        huge = norm_sq == np.inf
        big = np.where(huge, np.abs(req).max(axis=2), 1.0)
        unit = req / big[..., None] if huge.any() else req
        norm_sq = np.where(huge, (unit * unit).sum(axis=2), norm_sq)
    scale = np.where(norm_sq <= 1.0, radius, radius / np.sqrt(np.maximum(norm_sq, 1.0)))
    new = pos + scale[..., None] * unit
    new[radius == 0.0] = pos[radius == 0.0]
    after = squared_ranges(new)
    seen_after = (after <= vis_sq) & off_diag
    return {
        "positions": new,
        "radius": radius,
        "farthest": far,
        "edges_lost": (seen & ~seen_after).sum(axis=(1, 2)) // 2,
        "edges_gained": (~seen & seen_after).sum(axis=(1, 2)) // 2,
    }
