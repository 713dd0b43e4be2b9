"""The tolerance band: how float64 rounding is kept away from the visibility boundary.

In exact arithmetic the certified radius ``r = (V - d_max) / 2`` never loses an edge. In float64
a pair a few ulps below ``V`` that moves straight apart can round across it. The band closes that
gap with two numbers, both in units of ``V``, defined here once and used by every layer:

``margin``
    Subtracted from every certified radius: ``r = (V - d_max) / 2 - margin * V``. The default
    ``1e-10`` is 5 times the largest rounding error of a step inside the accepted range (below),
    so a move inside the shrunk disk cannot round across ``V``.
``lock``
    An agent whose radius would fall below ``lock * V`` is *locked*: its radius is exactly zero and
    it does not move at all (``p + 0 = p`` bit for bit), so an absorbing configuration is frozen.

From them follow, consistently:

- an agent is **locked** iff ``d_max >= V * (1 - 2 * (margin + lock))`` (its ``boundary_range``);
- an edge is a **boundary edge** iff its length is ``>= boundary_range``, so an agent is locked
  exactly when it is incident to a boundary edge;
- a free agent is **settled** iff its radius is at most ``settle_bound`` of its coordinates
  (``2**-52 * max_k |x_k| + 2**-49 * V``): float64 cannot certify any move of it any more.
  With a band at or above the floors below (the default) a settled agent is always locked;
- a configuration is **absorbing** iff every agent is locked or settled; with the default band
  every agent is then locked, the configuration is frozen, and every agent is incident to a
  boundary edge, hence there are at least ``n / 2`` of them.

The margin is the first line of defence. The second is exact: after every move the step recomputes
each previously visible pair in the same visibility predicate and, should one ever have crossed
``V`` (only possible with a margin below ``MARGIN_FLOOR``), halves the moves of its endpoints and
checks again, repeatedly (after 60 halvings an endpoint is put back where it was), until no edge
is lost. Such shortened moves are counted and reported; with the default band they never happen.

The accepted range, and why
---------------------------
Every layer accepts ``V`` in ``[VISIBILITY_MIN, VISIBILITY_MAX] = [1e-100, 1e100]`` and
coordinates with ``|x| <= COORDINATE_BOUND * V = 1e5 V`` (a ValueError outside). Write
``u = 2**-53`` (half an ulp of 1) and ``X = (1e5 + 1/2) V`` (a step moves an agent by at most
``V / 2``, so ``X`` bounds every coordinate during a step):

1. No overflow, no underflow where it matters: squared ranges are at most ``12 X**2 < 2e211``,
   and squares of ranges near ``V`` are at least ``1e-200``, normal doubles with full precision.
   (Squares of ranges below ``1e-154`` may underflow; such pairs are visible either way.)
2. The margin: for a visible pair, a computed range is within ``3.5 u`` (relative) of the true
   one, a computed radius within ``2 u V`` of ``(V - d_max) / 2 - margin V``, a displacement at
   most ``(1 + 8 u)`` times the radius, and rounding a new coordinate moves it by at most
   ``u X`` (``sqrt(3) u X`` per agent). Summed, the computed range after the move is at most
   ``V - 2 margin V + u (32 + 2 sqrt(3) (1e5 + 1/2)) V``: no move is ever shortened when
   ``margin >= MARGIN_FLOOR = u (16 + sqrt(3) (1e5 + 1/2)) = 1.92e-11``. The default ``1e-10`` is
   5.2 times that; at ``1e6 V`` the floor would be ``1.9e-10``, above the default.
3. Settled and locked: a free agent ``i`` with radius ``r > settle_bound`` can move alone (the
   others asked to stay) along any axis by ``r``, which changes its coordinate (``r`` exceeds half
   its ulp) and loses no edge (the same sum with one mover is at most
   ``V - r + u (16 V + 1.75 max_k |x_k|)``). So a configuration that no request can change has
   every agent locked or settled: it is reported absorbing, whatever the band. A free agent has
   ``r > (lock - 4 u) V``, so when ``lock >= LOCK_FLOOR = u (21 + 2e5) = 2.2e-11`` no free agent
   is ever settled inside the bound: absorbing is then exactly "every agent locked", and frozen.

With the band switched off (``margin = lock = 0``), both halves matter: a pair pushed straight
apart lands on ``V`` up to rounding, and a plain undo would revert the same push every round
for ever; the halving lets it approach ``V`` instead, and once its radius is within rounding
(settled) the configuration is absorbing. Beyond ``1e5 V`` the rounding of a coordinate outgrows
the default margin and then the lock, so nothing moves and nothing locks: refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_env import checks

VISIBILITY_MIN = 1e-100
VISIBILITY_MAX = 1e100
COORDINATE_BOUND = 1e5
"""Coordinates are accepted while ``|x| <= COORDINATE_BOUND * V`` (see the module docstring)."""

_U = 2.0**-53
MARGIN_FLOOR = _U * (16.0 + math.sqrt(3.0) * (COORDINATE_BOUND + 0.5))
"""Smallest margin for which no move is ever shortened inside the coordinate bound."""
LOCK_FLOOR = _U * (21.0 + 2.0 * COORDINATE_BOUND)
"""Smallest lock for which no free agent is ever settled (unmovable) inside the bound."""
SETTLE_COORDINATE = 2.0**-52
SETTLE_VISIBILITY = 2.0**-49
"""``settle_bound = SETTLE_COORDINATE * max_k |x_k| + SETTLE_VISIBILITY * V`` (world units)."""


def _finite(value) -> bool:
    """``math.isfinite(value)``, False for an integer past a float's range (10**400)."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


@dataclass(frozen=True)
class ToleranceBand:
    """Safety margin and lock threshold, both in units of the visibility radius ``V``."""

    margin: float = 1e-10
    lock: float = 1e-9

    def __post_init__(self) -> None:
        for name in ("margin", "lock"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not _finite(value):
                raise ValueError(
                    f"ToleranceBand.{name} must be a finite number, got {checks.shown(value)}"
                )
            if not 0.0 <= value < 0.25:
                raise ValueError(f"ToleranceBand.{name} must lie in [0, 0.25), got {value!r}")

    def boundary_range(self, visibility: float) -> float:
        """Length (world units) from which an edge is a boundary edge and its endpoints lock."""
        return visibility * (1.0 - 2.0 * (self.margin + self.lock))

    @property
    def above_floors(self) -> bool:
        """Whether ``margin >= MARGIN_FLOOR`` and ``lock >= LOCK_FLOOR``: inside the coordinate
        bound no move is then ever shortened and absorbing means every agent locked (frozen)."""
        return self.margin >= MARGIN_FLOOR and self.lock >= LOCK_FLOOR


DEFAULT_BAND = ToleranceBand()
