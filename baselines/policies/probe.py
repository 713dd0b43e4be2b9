"""``probe``: probe and go, the nearest neighbour's bearing from how its range changed."""

from __future__ import annotations

import numpy as np

from baselines.policies.base import Policy, frame_radius, nearest_range, nearest_visible_range
from swarm_env.sim.core import random_directions

__all__ = ["Probe", "probe_axes"]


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
    """

    name = "probe"
    observes = True

    def __init__(self, eps: float = 0.05):
        if not 0.0 < float(eps) <= 1.0:
            raise ValueError(f"eps must lie in (0, 1], got {eps!r}")
        self.eps = float(eps)

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.round = 0
        self.normal = np.zeros((batch, n, dim, dim))  # sum of u u^T over the cycle's probes
        self.moment = np.zeros((batch, n, dim))  # sum of the range change over the step, times u
        self.probe = self.last = self.step = None

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("probe needs the range observation")
        obs = np.asarray(obs, dtype=np.float64)
        nearest = nearest_visible_range(obs)
        if self.probe is not None:  # the last round was a probe: its equation
            moved = self.eps * self.step
            change = (nearest - self.last) / np.where(moved > 0.0, moved, 1.0)
            known = np.isfinite(change) & (moved > 0.0)
            u = np.where(known[..., None], self.probe, 0.0)
            self.normal += u[..., :, None] * u[..., None, :]
            self.moment += np.where(known, change, 0.0)[..., None] * u
        dim = self.shape[-1]
        phase = self.round % (2 * dim + 1)
        self.round += 1
        self.last, self.step = nearest, frame_radius(obs)
        if phase < 2 * dim:
            if phase == 0:
                self.normal[:] = 0.0
                self.moment[:] = 0.0
            self.probe = np.broadcast_to(probe_axes(dim)[phase], self.shape)
            return self.eps * self.probe
        self.probe = None
        away, solved = _away_from_bearing(self.normal, self.moment)
        return np.where(solved[..., None], away, random_directions(rng, *self.shape))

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
        if k < 2 * dim:
            raise ValueError(f"probe's window needs history >= {2 * dim}, got {k}")
        axes = probe_axes(dim)
        near = nearest_range(ranges)  # (M, k + 1)
        made = requests[:, : 2 * dim]  # the last 2 dim requests, newest first
        length = np.sqrt((made * made).sum(axis=-1))
        moved = length * radius[:, : 2 * dim]
        change = (near[:, : 2 * dim] - near[:, 1 : 2 * dim + 1]) / np.where(moved > 0, moved, 1.0)
        known = np.isfinite(change) & (moved > 0.0)
        u = np.where(known[..., None], made / np.where(length > 0, length, 1.0)[..., None], 0.0)
        normal = np.einsum("mki,mkj->mij", u, u)
        moment = (np.where(known, change, 0.0)[..., None] * u).sum(axis=1)
        away, solved = _away_from_bearing(normal, moment)
        short = (length[:, 0] > 0.0) & (length[:, 0] < (1.0 + self.eps) / 2.0)
        last = np.where(short, (made[:, 0] @ axes.T).argmax(axis=-1), -1)
        out = self.eps * axes[np.where(last + 1 < 2 * dim, last + 1, 0)]
        go = last == 2 * dim - 1
        out[go] = away[go]
        return out, ~go | solved

    def describe(self) -> str:
        return self.name if self.eps == 0.05 else f"probe(eps={self.eps:g})"


def probe_axes(dim: int) -> np.ndarray:
    """The directions of ``Probe``'s probes in one cycle, in order: ``+e_1, ..., +e_dim, -e_1,
    ..., -e_dim`` ``(2 dim, dim)``."""
    return np.concatenate([np.eye(dim), -np.eye(dim)])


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
