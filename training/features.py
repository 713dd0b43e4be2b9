"""The networks' SB3 features extractors, in torch: ``NeighbourSet`` (a shared network over each
neighbour's row, mean- and max-pooled) and ``RangeChanges`` (the range changes, no parameters).

What they read, and the same features in numpy for a model run without torch, is
``training.inputs``. Saved model zips name these classes by their path here
(``training.features.NeighbourSet``), so they stay at it.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from training.inputs import (
    _pool_backward,
    _pool_forward,
    check_requests,
    neighbour_set_inputs,
    neighbour_set_size,
    packed_neighbour_inputs,
    range_change_features,
    range_change_size,
    ranked_inputs,
    row_size,
)

__all__ = ["NeighbourSet", "RangeChanges", "SegmentPool"]


class SegmentPool(torch.autograd.Function):
    """``[mean, max]`` of each agent's consecutive rows (CPU float32), and its gradient."""

    @staticmethod
    def forward(ctx, hidden, counts):
        """``(agents, 2 * width)``: each agent's ``[mean, max]`` over its rows of ``hidden``
        (``counts[a]`` consecutive rows each; zeros for an agent with none)."""
        rows = hidden.detach().numpy()
        pooled = np.empty((len(counts), 2 * rows.shape[1]), dtype=np.float32)
        _pool_forward(rows, counts, pooled)
        ctx.save_for_backward(hidden)
        ctx.counts, ctx.pooled = counts, pooled
        return torch.from_numpy(pooled)

    @staticmethod
    def backward(ctx, grad):
        """The gradient of ``forward`` with respect to ``hidden`` (none for ``counts``)."""
        (hidden,) = ctx.saved_tensors
        rows = hidden.detach().numpy()
        out = np.empty_like(rows)
        grad = np.ascontiguousarray(grad.numpy(), dtype=np.float32)
        _pool_backward(rows, ctx.counts, ctx.pooled, grad, out)
        return torch.from_numpy(out), None


class NeighbourSet(BaseFeaturesExtractor):
    """SB3 features extractor: a shared network over each neighbour's range and its
    changes, mean- and max-pooled, then the ``ranked`` farthest neighbours' rows in rank
    order (``ranked_inputs``; none by default) and the agent's own inputs
    (``neighbour_set_inputs``). With ``requests`` each row also reads the agent's past
    requests and each change times its request (``row_size``). The same features for any
    number of padding slots, and with ``ranked = 0`` for any order of the neighbours."""

    def __init__(
        self,
        observation_space,
        frame_size: int,
        history: int,
        dim: int,
        hidden: int = 32,
        ranked: int = 0,
        requests: bool | str = False,
    ):
        if history < 1:
            raise ValueError("NeighbourSet needs history >= 1 (the frames to compare)")
        if (
            isinstance(ranked, bool)
            or not isinstance(ranked, int)
            or not (0 <= ranked <= frame_size - 1)
        ):
            raise ValueError(
                f"NeighbourSet: ranked must be an integer in [0, {frame_size - 1}] (the "
                f"observation's slots), got {ranked!r}"
            )
        expected = (frame_size * (history + 1) + history * dim,)
        if observation_space.shape != expected:
            raise ValueError(
                f"NeighbourSet(frame_size={frame_size}, history={history}, dim={dim}) "
                f"expects observations of shape {expected}, got {observation_space.shape}"
            )
        check_requests(requests)
        super().__init__(observation_space, neighbour_set_size(hidden, history, dim, ranked))
        self.frame_size, self.history, self.dim, self.hidden = frame_size, history, dim, hidden
        self.ranked, self.requests = ranked, requests
        self.phi = nn.Sequential(
            nn.Linear(row_size(history, dim, requests), hidden),
            nn.Tanh(),
            nn.Linear(hidden, hidden),
            nn.Tanh(),
        )

    def forward(self, observations):
        """Only the visible rows go through ``phi`` (an N = 10 sparse agent sees two to
        four of its slots): packed agent by agent, then pooled per agent in one pass each
        way (``_pool_forward``; training runs on the CPU); an agent with no neighbour
        pools to zeros."""
        if observations.device.type != "cpu":
            raise ValueError("NeighbourSet trains on the CPU: give the model device='cpu'")
        obs = observations.detach().numpy()
        lead = obs.shape[:-1]
        rows, _, counts, own = packed_neighbour_inputs(
            obs.reshape(-1, obs.shape[-1]), self.frame_size, self.history, self.requests
        )
        hidden = self.phi(torch.as_tensor(rows))
        pooled = SegmentPool.apply(hidden.contiguous(), counts).reshape(*lead, 2 * self.hidden)
        own = torch.as_tensor(own).reshape(*lead, own.shape[-1])
        return torch.cat([pooled, *self._ranked(obs), own], dim=-1)

    def _ranked(self, obs) -> list:
        """``[]``, or the ``ranked`` farthest neighbours' rows (no parameters)."""
        if not self.ranked:
            return []
        rows = ranked_inputs(obs, self.frame_size, self.history, self.ranked)
        return [torch.as_tensor(rows)]

    def masked_forward(self, observations):
        """The same features computed over every slot, padding masked out (the reference
        the packed ``forward`` is tested against)."""
        rows, visible, own = neighbour_set_inputs(
            observations.detach().cpu().numpy(), self.frame_size, self.history, self.requests
        )
        device = observations.device
        rows, own = torch.as_tensor(rows, device=device), torch.as_tensor(own, device=device)
        mask = torch.as_tensor(visible, device=device).unsqueeze(-1)
        hidden = self.phi(rows)
        count = mask.sum(dim=-2).clamp(min=1)
        mean = torch.where(mask, hidden, 0.0).sum(dim=-2) / count
        top = torch.where(mask, hidden, -torch.inf).amax(dim=-2)
        top = torch.where(mask.any(dim=-2), top, 0.0)
        ranked = [r.to(device) for r in self._ranked(observations.detach().cpu().numpy())]
        return torch.cat([mean, top, *ranked, own], dim=-1)


class RangeChanges(BaseFeaturesExtractor):
    """SB3 features extractor: ``range_change_features`` of the observation (no parameters)."""

    def __init__(self, observation_space, frame_size: int, history: int, dim: int):
        if history < 1:
            raise ValueError("RangeChanges needs history >= 1 (the frames to compare)")
        size = range_change_size(frame_size, history, dim)
        expected = (frame_size * (history + 1) + history * dim,)
        if observation_space.shape != expected:
            raise ValueError(
                f"RangeChanges(frame_size={frame_size}, history={history}, dim={dim}) expects "
                f"observations of shape {expected}, got {observation_space.shape}"
            )
        super().__init__(observation_space, features_dim=size)
        self.frame_size, self.history, self.dim = frame_size, history, dim

    def forward(self, observations):
        """``range_change_features`` of ``observations``, on their device."""
        feats = range_change_features(
            observations.detach().cpu().numpy(), self.frame_size, self.history
        )
        return torch.as_tensor(feats, device=observations.device)
