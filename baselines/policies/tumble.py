"""``tumble``: run and tumble on the mean range to the visible neighbours."""

from __future__ import annotations

import numpy as np

from baselines.policies.base import Policy, mean_visible_range
from swarm_env.sim.core import random_directions

__all__ = ["Tumble"]


class Tumble(Policy):
    """Run and tumble, range-only, one round of memory.

    The statistic is the mean range to the visible neighbours (units of V). After each round an
    agent keeps its heading if the statistic grew strictly, otherwise it draws a new uniformly
    random heading (in its body frame, which persists between rounds). First round: random.
    """

    name = "tumble"
    observes = True

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.heading = random_directions(rng, batch, n, dim)
        self.last = None

    def statistic(self, obs: np.ndarray) -> np.ndarray:
        """What the agent keeps its heading for while it grows: the mean visible range. A
        subclass may read another (a NaN never counts as growth)."""
        return mean_visible_range(obs)

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("tumble needs the range observation")
        stat = self.statistic(np.asarray(obs, dtype=np.float64))
        if self.last is not None:
            tumble = ~(stat > self.last)
            fresh = random_directions(rng, *self.shape)
            self.heading = np.where(tumble[..., None], fresh, self.heading)
        self.last = stat
        return self.heading.copy()
