"""The policies that see nothing: ``random`` (the paper's rule), ``alpha``, ``ballistic`` and
``stay``."""

from __future__ import annotations

import numpy as np

from baselines.policies.base import Policy
from swarm_env.sim.core import random_directions

__all__ = ["Alpha", "Ballistic", "RandomDirection", "Stay"]


class RandomDirection(Policy):
    """The paper's rule: a uniformly random direction at the full certified radius."""

    name = "random"
    isotropic = True

    def act(self, obs, rng, positions=None):
        return random_directions(rng, *self.shape)


class Alpha(Policy):
    """A uniformly random direction at a fraction ``alpha`` in [0, 1] of the radius."""

    name = "alpha"
    isotropic = True

    def __init__(self, alpha: float = 0.5):
        if not 0.0 <= float(alpha) <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
        self.alpha = float(alpha)

    def act(self, obs, rng, positions=None):
        return random_directions(rng, *self.shape) * self.alpha

    def describe(self) -> str:
        return f"alpha={self.alpha:g}"


class Ballistic(Policy):
    """Always the body x axis at full radius: memoryless and deterministic given the frames."""

    name = "ballistic"

    def act(self, obs, rng, positions=None):
        req = np.zeros(self.shape)
        req[..., 0] = 1.0
        return req


class Stay(Policy):
    """Never move (zero requests)."""

    name = "stay"
    isotropic = True

    def act(self, obs, rng, positions=None):
        return np.zeros(self.shape)
