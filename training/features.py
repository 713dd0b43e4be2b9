"""A parameter-free features extractor: how each range changed, in units of the agent's own step.

With ``history = k`` the ``sorted`` observation holds ``k + 1`` frames and the agent's last ``k``
requests. What an agent can learn from them (active sensing) is in how its ranges
*changed* after it moved, and those changes are tiny next to the ranges (at most the certified
radius, which shrinks to 0 as the agent locks). An MLP fed the raw frames has to amplify
differences of a few hundredths and gate its heading on their sign; in our trials
(docs/training-sb3.md) PPO on the raw frames learned little more than to keep a fixed heading,
and an MLP trained to imitate a run-and-tumble rule from them fitted it poorly. So the network
gets, per step back ``j = 1..k``:

- each slot's range change ``(f_{t-j+1} - f_{t-j}) / r_{t-j}``, where
  ``r = (1 - d_max / V) / 2`` is the step the agent could take (its certified radius in units of
  V, from the older frame's first slot), 0 where either slot is padding; clipped to ``[-3, 3]``;
- the change of the mean range to the visible neighbours over the same ``r``, clipped;
- the change of the neighbour count (already a fraction);

after the current frame, and followed by the past requests as they are. Everything is computed
from the observation alone (range-only), with no parameters: ``range_change_features`` (numpy)
is the one definition, used by the SB3 extractor ``RangeChanges`` in training and by
``training.model_policy.ModelPolicy`` at evaluation.

``swarm-env train`` accepts ``hyperparams.policy_kwargs.features_extractor_class: RangeChanges``
and fills in its keyword arguments from the environment options (``sorted`` observations with
``history >= 1``).
"""

from __future__ import annotations

import numpy as np

# RangeChanges is built on first access (module __getattr__, below): it imports torch.
__all__ = ["EXTRACTORS", "RangeChanges", "range_change_features", "range_change_size"]  # noqa: F822

CLIP = 3.0
MIN_RADIUS = 1e-3


def range_change_size(frame_size: int, history: int, dim: int) -> int:
    """Length of the features of a ``sorted`` observation with ``frame_size`` and ``history``."""
    slots = frame_size - 1
    return frame_size + history * (slots + 2) + history * dim


def _mean_range(frames: np.ndarray) -> np.ndarray:
    ranges = frames[..., :-1]
    valid = ranges >= 0.0
    return np.where(valid, ranges, 0.0).sum(axis=-1) / np.maximum(valid.sum(axis=-1), 1)


def range_change_features(obs: np.ndarray, frame_size: int, history: int) -> np.ndarray:
    """The features of ``sorted`` observations ``(..., obs_dim)``, float32 ``(..., size)``."""
    obs = np.asarray(obs, dtype=np.float64)
    lead = obs.shape[:-1]
    k, f = history, frame_size
    frames = obs[..., : (k + 1) * f].reshape(lead + (k + 1, f))
    actions = obs[..., (k + 1) * f :]
    newer, older = frames[..., :-1, :], frames[..., 1:, :]  # pairs (t-j+1, t-j), j = 1..k
    radius = np.maximum((1.0 - np.maximum(older[..., 0], 0.0)) / 2.0, MIN_RADIUS)[..., None]
    both = (newer[..., :-1] >= 0.0) & (older[..., :-1] >= 0.0)
    slots = np.where(both, (newer[..., :-1] - older[..., :-1]) / radius, 0.0)
    mean = (_mean_range(newer) - _mean_range(older))[..., None] / radius
    count = newer[..., -1:] - older[..., -1:]
    changes = np.concatenate([np.clip(slots, -CLIP, CLIP), np.clip(mean, -CLIP, CLIP), count], -1)
    out = np.concatenate([frames[..., 0, :], changes.reshape(lead + (-1,)), actions], axis=-1)
    return out.astype(np.float32)


def _extractor_class():
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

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
            feats = range_change_features(
                observations.detach().cpu().numpy(), self.frame_size, self.history
            )
            return torch.as_tensor(feats, device=observations.device)

    RangeChanges.__module__ = __name__
    RangeChanges.__qualname__ = "RangeChanges"
    return RangeChanges


_CLASS = None


def __getattr__(name: str):
    global _CLASS
    if name == "RangeChanges":  # built on first access: imports torch
        if _CLASS is None:
            _CLASS = _extractor_class()
        return _CLASS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


EXTRACTORS = ("RangeChanges",)
"""Names ``hyperparams.policy_kwargs.features_extractor_class`` accepts."""
