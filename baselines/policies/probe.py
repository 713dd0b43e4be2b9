"""``probe``: probe and go, the nearest neighbour's bearing from how its range changed."""

from __future__ import annotations

import inspect

import numpy as np

from baselines.policies.base import Policy, frame_radius, nearest_range
from swarm_env import checks
from swarm_env.sim.core import random_directions

__all__ = ["MAX_AWAY", "Probe", "ProbeCrowd", "probe_axes"]

MAX_AWAY = 16
"""The most ranks ``Probe``'s step may go away from (its equations are held per rank)."""


class Probe(Policy):
    """Probe and go, range-only: estimate the nearest neighbour's bearing, then step away.

    Cycles of ``2 dim + 1`` rounds. In the first ``2 dim`` the agent probes: it asks for
    ``eps`` (default 5%) of its certified radius along its body axes ``+e_1, ..., +e_dim,
    -e_1, ..., -e_dim``, which brings it nearly back to where it started. A step ``s u`` changes the
    range of a neighbour at bearing ``b`` (a unit vector in the body frame) by about ``-s u.b``,
    so each probe gives one equation ``(r_new - r_old) / s = -u.b`` for the nearest visible
    range ``r``. The agent knows ``s``: it is ``eps`` times its radius ``(1 - d_max / V) / 2`` in
    units of V, which the frame gives. In the last round of the cycle it solves the equations by
    least squares and asks for the full radius straight away from the estimated bearing.

    The neighbours probe in the same rounds, by steps as small, and that is the estimate's
    noise. The probes barely move the swarm, so the equations of one cycle all describe one
    configuration, and the margins that the large steps spend are left for the step that uses
    the estimate. A probe with no visible neighbour before or after it gives no equation; where
    the equations do not span the space (no neighbour, a locked agent whose step is 0), the
    last round goes in a uniformly random direction instead. Range noise larger than the
    probes' range changes (``eps`` times the radius) drowns the estimate.

    Args:
        eps: the probes' length, a fraction in (0, 1] of the radius.
        probes: the probes a cycle, ``dim`` to ``2 dim`` (None: ``2 dim``), the first of
            ``probe_axes``.
        away: the nearest ranks whose bearings the step goes away from (each estimated from
            the same probes, rank by rank), 1 to ``MAX_AWAY``: 1 the nearest alone; more, away
            from their sum weighted by ``(r_1 / r_j)^2``.
        crowd: with ``away`` above 1, the fewest visible neighbours for which the ranks past the
            nearest count (0: always); with fewer, the step goes away from the nearest alone.
    """

    name = "probe"
    observes = True

    def __init__(self, eps: float = 0.05, probes: int | None = None, away: int = 1, crowd: int = 0):
        if not 0.0 < float(eps) <= 1.0:
            raise ValueError(f"eps must lie in (0, 1], got {eps!r}")
        self.eps = float(eps)
        self.probes = None if probes is None else checks.integer("probes", probes, 1, 6)
        self.away = checks.integer("away", away, 1, MAX_AWAY)
        self.crowd = checks.integer("crowd", crowd, 0, 2**31 - 1)
        if self.crowd and self.away == 1:
            raise ValueError(f"crowd must be 0 with away 1 (one rank), got {crowd!r}")

    def _probes(self, dim: int) -> int:
        k = 2 * dim if self.probes is None else self.probes
        if not dim <= k <= 2 * dim:
            raise ValueError(f"probes must lie in [{dim}, {2 * dim}], got {k}")
        return k

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.round = 0
        m = self.away
        self.normal = np.zeros((batch, n, m, dim, dim))  # per rank: sum of u u^T over the probes
        self.moment = np.zeros((batch, n, m, dim))  # per rank: range change over the step, times u
        self.probe = self.last = self.step = None

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("probe needs the range observation")
        obs = np.asarray(obs, dtype=np.float64)
        nearest = _nearest_ranks(obs[..., :-1], self.away)  # (..., away), NaN: no such rank
        if self.probe is not None:  # the last round was a probe: its equation
            moved = (self.eps * self.step)[..., None]
            change = (nearest - self.last) / np.where(moved > 0.0, moved, 1.0)
            known = np.isfinite(change) & (moved > 0.0)
            u = np.where(known[..., None], self.probe[..., None, :], 0.0)
            self.normal += u[..., :, None] * u[..., None, :]
            self.moment += np.where(known, change, 0.0)[..., None] * u
        dim = self.shape[-1]
        k = self._probes(dim)
        phase = self.round % (k + 1)
        self.round += 1
        self.last, self.step = nearest, frame_radius(obs)
        if phase < k:
            if phase == 0:
                self.normal[:] = 0.0
                self.moment[:] = 0.0
            self.probe = np.broadcast_to(probe_axes(dim)[phase], self.shape)
            return self.eps * self.probe
        self.probe = None
        away, solved = self._step_away(
            *_away_from_bearing(self.normal, self.moment), nearest, obs[..., :-1]
        )
        return np.where(solved[..., None], away, random_directions(rng, *self.shape))

    def _step_away(self, away, solved, nearest, ranges):
        """``(unit step (..., dim), solved (...))`` from the bearings' ``away`` directions
        ``(..., away, dim)`` of the nearest ranks ``nearest`` ``(..., away)`` (``solved`` per
        rank): the nearest's alone (``away`` 1), else their sum weighted by ``(r_1 / r_j)^2``,
        the ranks past the nearest left out where fewer than ``crowd`` of the frame's ``ranges``
        ``(..., slots)`` are visible; not solved where the nearest's bearing is not."""
        if self.away == 1:
            return away[..., 0, :], solved[..., 0]
        known = np.where(np.isfinite(nearest), nearest, np.inf)
        w = np.where(solved, (known[..., :1] / known) ** 2, 0.0)
        few = (ranges >= 0.0).sum(axis=-1) < self.crowd
        w[..., 1:] = np.where(few[..., None], 0.0, w[..., 1:])
        total = (w[..., None] * away).sum(axis=-2)
        norm = np.sqrt((total * total).sum(axis=-1, keepdims=True))
        solved = solved[..., 0] & (norm[..., 0] > 0.0)
        return total / np.where(norm > 0.0, norm, 1.0), solved

    def window_requests(self, ranges, requests, radius):
        """The next request as a function of an observation window alone (what a network with
        ``history >= 2 dim`` sees), for imitation: ``(requests (M, dim), solved (M,))``.

        ``ranges`` ``(M, k + 1, slots)`` are the frames newest first (-1 padding),
        ``requests`` ``(M, k, dim)`` the agent's last requests newest first and ``radius``
        ``(M, k)`` the certified radius of each older frame. The place in the cycle is read from
        the last request: a short one (under half way from ``eps`` to a full step) is the probe
        of the schedule nearest it in direction, and the next probe follows, or after the last
        one the step away; after a long one comes the cycle's first probe. The step away is
        solved as ``act`` solves it, from the last ``2 dim`` requests as they were made (each
        its own length and direction), so a student whose probes are a little off is still
        told where to go; ``solved`` is False where the equations do not span the space
        (``act`` would go in a random direction). Run as a policy it takes ``act``'s steps."""
        ranges, requests = np.asarray(ranges, np.float64), np.asarray(requests, np.float64)
        m, k, dim = requests.shape
        p = self._probes(dim)
        if k < p:
            raise ValueError(f"probe's window needs history >= {p}, got {k}")
        axes = probe_axes(dim)[:p]
        near = _nearest_ranks(ranges, self.away)  # (M, k + 1, away)
        made = requests[:, :p]  # the last p requests, newest first
        length = np.sqrt((made * made).sum(axis=-1))
        moved = (length * radius[:, :p])[..., None]
        change = (near[:, :p] - near[:, 1 : p + 1]) / np.where(moved > 0, moved, 1.0)
        known = np.isfinite(change) & (moved > 0.0)  # (M, p, away)
        unit = made / np.where(length > 0, length, 1.0)[..., None]
        u = np.where(known[..., None], unit[:, :, None, :], 0.0)  # (M, p, away, dim)
        normal = np.einsum("mkri,mkrj->mrij", u, u)
        moment = (np.where(known, change, 0.0)[..., None] * u).sum(axis=1)
        away, solved = self._step_away(
            *_away_from_bearing(normal, moment), near[:, 0], ranges[:, 0]
        )
        short = (length[:, 0] > 0.0) & (length[:, 0] < (1.0 + self.eps) / 2.0)
        last = np.where(short, (made[:, 0] @ axes.T).argmax(axis=-1), -1)
        out = self.eps * axes[np.where(last + 1 < p, last + 1, 0)]
        go = last == p - 1
        out[go] = away[go]
        return out, ~go | solved

    def describe(self) -> str:
        """The name, with the parameters that differ from the class's defaults in the form
        ``make_policy`` reads (``probe(away=2)``)."""
        defaults = inspect.signature(type(self)).parameters
        args = [
            f"{key}={getattr(self, key):g}"
            for key in ("eps", "probes", "away", "crowd")
            if getattr(self, key) != defaults[key].default
        ]
        return f"{self.name}({', '.join(args)})" if args else self.name


class ProbeCrowd(Probe):
    """``probe`` that steps away from its two nearest neighbours where it sees a crowd.

    The same cycle of probes, and the same estimate of each bearing from the probes' range
    changes, for the nearest and the second nearest range alike. The step of the cycle's last
    round goes away from the sum of the two bearings' away directions weighted by ``(r_1 /
    r_j)^2`` where the agent sees at least three neighbours, and away from the nearest alone
    where it sees one or two (``Probe(away=2, crowd=3)``). With two in view, an agent inside a
    chain often has them on opposite sides, and their sum would turn its step across the chain;
    in a crowd, the second bearing keeps the step from heading into the next neighbour."""

    name = "probe-crowd"

    def __init__(self, eps: float = 0.05, probes: int | None = None, away: int = 2, crowd: int = 3):
        super().__init__(eps, probes, away, crowd)


def probe_axes(dim: int) -> np.ndarray:
    """The directions of ``Probe``'s probes in one cycle, in order: ``+e_1, ..., +e_dim, -e_1,
    ..., -e_dim`` ``(2 dim, dim)``."""
    return np.concatenate([np.eye(dim), -np.eye(dim)])


def _nearest_ranks(ranges: np.ndarray, m: int) -> np.ndarray:
    """The ``m`` smallest ranges of ``ranges`` ``(..., slots)`` that are not padding (-1), in
    increasing order ``(..., m)``; NaN where there are fewer (``nearest_range`` for ``m`` 1)."""
    if m == 1:
        return nearest_range(ranges)[..., None]
    visible = np.where(ranges >= 0.0, ranges, np.inf)
    smallest = np.sort(visible, axis=-1)[..., :m]
    if smallest.shape[-1] < m:
        pad = np.full((*smallest.shape[:-1], m - smallest.shape[-1]), np.inf)
        smallest = np.concatenate([smallest, pad], axis=-1)
    return np.where(np.isfinite(smallest), smallest, np.nan)


def _away_from_bearing(normal, moment):
    """``(unit vectors (..., dim), solved (...))`` away from the bearing ``b`` that probes' range
    changes ``change = -u.b`` give by least squares: ``b = -normal^-1 moment``, with ``normal``
    the sum of ``u u^T`` and ``moment`` of ``change u``; not solved where ``normal`` is singular."""
    dim = normal.shape[-1]
    solved = np.linalg.det(normal) > 1e-6
    normal = np.where(solved[..., None, None], normal, np.eye(dim))
    away = np.linalg.solve(normal, moment[..., None])[..., 0]
    norm = np.sqrt((away * away).sum(axis=-1, keepdims=True))
    solved &= norm[..., 0] > 0.0
    return away / np.where(norm > 0.0, norm, 1.0), solved
