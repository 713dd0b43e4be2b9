"""``centroid``: the privileged policy, straight away from the swarm's centroid."""

from __future__ import annotations

import numpy as np

from baselines.policies.base import Policy

__all__ = ["Centroid"]


class Centroid(Policy):
    """Privileged (reads positions, not range-only): straight away from the swarm's centroid."""

    name = "centroid"
    privileged = True
    body_frame = False

    def act(self, obs, rng, positions=None):
        if positions is None:
            raise ValueError(
                "the centroid policy is privileged: it needs positions (world frame), which a "
                "range-only setting does not provide"
            )
        pos = np.asarray(positions, dtype=np.float64)
        away = pos - pos.mean(axis=1, keepdims=True)
        norm = np.sqrt((away * away).sum(axis=-1, keepdims=True))
        return np.divide(away, norm, out=np.zeros_like(away), where=norm > 0)
