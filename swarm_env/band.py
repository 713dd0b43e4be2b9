"""The tolerance band: how float64 rounding is kept away from the visibility boundary.

In exact arithmetic the certified radius ``r = (V - d_max) / 2`` never loses an edge. In float64
a pair a few ulps below ``V`` that moves straight apart can round across it. The band closes that
gap with two numbers, both in units of ``V``, defined here once and used by every layer:

``margin``
    Subtracted from every certified radius: ``r = (V - d_max) / 2 - margin * V``. It is many
    orders of magnitude above the rounding error of one step for coordinates up to ``1e4 V``
    (about ``1e-12 V``), so a move inside the shrunk disk cannot round across ``V``.
``lock``
    An agent whose radius would fall below ``lock * V`` is *locked*: its radius is exactly zero and
    it does not move at all (``p + 0 = p`` bit for bit), so an absorbing configuration is frozen.

From them follow, consistently:

- an agent is **locked** iff ``d_max >= V * (1 - 2 * (margin + lock))`` (its ``boundary_range``);
- an edge is a **boundary edge** iff its length is ``>= boundary_range``, so an agent is locked
  exactly when it is incident to a boundary edge;
- a configuration is **absorbing** iff every agent is locked; then every agent is incident to a
  boundary edge, hence there are at least ``n / 2`` of them (SPEC 1.2, guarantee 4).

The margin is the first line of defence. The second is exact: after every move the step recomputes
each previously visible pair in the same visibility predicate and, should one ever have crossed
``V`` (only possible with ``margin = 0``), moves its endpoints back to where they were, repeatedly,
until no edge is lost. Reverted moves are counted and reported; with the default band they never
happen in any test or study we ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ToleranceBand:
    """Safety margin and lock threshold, both in units of the visibility radius ``V``."""

    margin: float = 1e-10
    lock: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("margin", "lock"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"ToleranceBand.{name} must be a finite number, got {value!r}")
            if not 0.0 <= value < 0.25:
                raise ValueError(f"ToleranceBand.{name} must lie in [0, 0.25), got {value!r}")

    def boundary_range(self, visibility: float) -> float:
        """Length (world units) from which an edge is a boundary edge and its endpoints lock."""
        return visibility * (1.0 - 2.0 * (self.margin + self.lock))


DEFAULT_BAND = ToleranceBand()
