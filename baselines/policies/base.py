"""The reference policies' interface (``Policy``), for the batched core and the environment.

A policy turns what agents sense into displacement requests ``(batch, n, dim)`` in the closed
unit ball (the core's convention: the shield scales them to the certified radius). Range-only
policies see the ``sorted`` observation of the environment with ``history = 0`` and
``max_neighbors = n - 1``, batched: ``obs[b, i] = [r_1, ..., r_{n-1}, c]``, the ranges to agent
``i``'s visible neighbours in units of V sorted descending, padded with -1, and ``c`` its neighbour
count over ``n - 1``; they answer in the agent's body frame. The privileged ``centroid`` policy
reads positions instead and answers in the world frame.

The same object drives a batch of swarms (``baselines.experiments.study`` runs it over the core) and
an environment episode (``act_in_env``). Call ``reset(batch, n, dim, rng)`` at the start of each
episode; ``act(obs, rng, positions=None)`` each round.

===========  ===========  ====================================================================
name         sees         rule
===========  ===========  ====================================================================
random       nothing      uniform random direction, full radius (the paper's rule)
alpha        nothing      uniform random direction at ``alpha`` of the radius (the ablation)
ballistic    nothing      a fixed heading, the body x axis, full radius (deterministic)
tumble       ranges       run-and-tumble: keep the heading while the mean range to visible
                          neighbours grew since the last round, else draw a new random heading
probe        ranges       probe and go: ``2 dim`` small steps along the body axes estimate the
                          nearest neighbour's bearing from how its range changed, then one step
                          of the full radius straight away from it
probe-crowd  ranges       ``probe`` that steps away from its two nearest neighbours (their
                          bearings from the same probes) where it sees three or more
centroid     positions    privileged, not range-only: straight away from the swarm's centroid
stay         nothing      never move
===========  ===========  ====================================================================
"""

from __future__ import annotations

import numpy as np

from swarm_env.options import LARGE_SWARM_SLOTS
from swarm_env.task.observations import encode_frames

__all__ = [
    "Policy",
    "frame_radius",
    "mean_visible_range",
    "nearest_range",
    "nearest_visible_range",
]


def mean_visible_range(obs: np.ndarray) -> np.ndarray:
    """Mean range (units of V) to the visible neighbours from ``sorted`` observations (0: none)."""
    ranges = obs[..., :-1]
    seen = ranges >= 0.0
    count = seen.sum(axis=-1)
    return np.where(seen, ranges, 0.0).sum(axis=-1) / np.maximum(count, 1)


def nearest_visible_range(obs: np.ndarray) -> np.ndarray:
    """Smallest range (units of V) to the visible neighbours from ``sorted`` observations (NaN:
    none)."""
    return nearest_range(obs[..., :-1])


def nearest_range(ranges: np.ndarray) -> np.ndarray:
    """Smallest of ``ranges`` ``(..., slots)`` that is not padding (-1), NaN where all are: a
    frame's ranges without its neighbour count (``nearest_visible_range``)."""
    smallest = np.where(ranges >= 0.0, ranges, np.inf).min(axis=-1)
    return np.where(np.isfinite(smallest), smallest, np.nan)


def frame_radius(obs: np.ndarray) -> np.ndarray:
    """The certified radius ``(1 - d_max / V) / 2`` in units of V of ``sorted`` observations,
    whose first slot is the farthest visible range (-1 padding: no neighbour, radius 1/2)."""
    return np.maximum((1.0 - np.maximum(obs[..., 0], 0.0)) / 2.0, 0.0)


def _every_slot(view, visibility: float) -> np.ndarray:
    return encode_frames(view, visibility, "sorted")


def _farthest_slots(view, visibility: float) -> np.ndarray:
    return encode_frames(view, visibility, "sorted", max_neighbors=LARGE_SWARM_SLOTS)


class Policy:
    """The interface of a reference policy. Subclasses set the class attributes and implement
    ``act``; ``register_policy`` makes one usable by name.

    Call ``reset(batch, n, dim, rng)`` at the start of each episode, then each round
    ``act(obs, rng, positions=None)`` with the observation of ``observe`` (``None`` for a
    policy that does not observe): it returns the requests ``(batch, n, dim)`` in the closed
    unit ball, in the body frame (``body_frame``) or the world frame.

    Attributes:
        name: the policy's name on the command line.
        observes: needs the range observation (else ``act`` gets ``obs=None`` from the core runner).
        privileged: needs world positions ``(batch, n, dim)`` (not range-only).
        body_frame: requests are in each agent's body frame (rotated into the world by the runner
            or the environment); False means world frame.
        isotropic: the requests' distribution is invariant under rotation, so the core runner may
            skip drawing body frames (the result is the same in distribution).
    """

    name = "policy"
    observes = False
    privileged = False
    body_frame = True
    isotropic = False

    def reset(self, batch: int, n: int, dim: int, rng: np.random.Generator) -> None:
        self.shape = (batch, n, dim)

    def observe(self, view, visibility: float) -> np.ndarray:
        """The observation ``act`` takes, from a batch's ``swarm_env.sim.core.RangeView``: by
        default the ``sorted`` frame with every neighbour slot, ``(batch, n, n)`` float32; from
        a large swarm's neighbour lists (``core.SparseView``) the farthest
        ``options.LARGE_SWARM_SLOTS`` (64), so that no ``n x n`` array is made. A policy that
        reads another encoding overrides this (a trained model does)."""
        return view.apply(_every_slot, _farthest_slots, visibility)

    def act(
        self, obs: np.ndarray | None, rng: np.random.Generator, positions: np.ndarray | None = None
    ) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> str:
        return self.name
