"""Range-only observation encodings of the PettingZoo environment.

An agent senses the multiset of ranges to its visible neighbours and nothing else: no bearing,
no identity, no position. Each encoding turns that multiset into a fixed-size float32 vector that
does not depend on the order of the neighbours. Ranges are in units of ``V``, so they lie in
``[0, 1]``.

``sorted`` (one frame of ``max_neighbors + 1`` numbers)
    ``[r_1, ..., r_M, c]``: the visible ranges sorted descending, ``r_1 = d_max / V`` first.
    With fewer than ``M = max_neighbors`` neighbours the tail is padded with ``SENTINEL = -1``
    (never a range, which is >= 0); with more, the farthest ``M`` are kept, so the range the
    shield depends on is always there. ``c`` is the neighbour count over ``n - 1``.
``histogram`` (one frame of ``bins + 2`` numbers)
    ``[h_1, ..., h_B, c, f]``: ``h_k`` the number of neighbours with range in bin ``k`` over
    ``n - 1`` (bins of width ``1 / B`` on ``[0, 1]``, the last one closed, so ``sum h = c``), then
    the neighbour count ``c`` over ``n - 1`` and the farthest range ``f = d_max / V`` (what sets
    the agent's certified radius, which a histogram only knows to a bin). No padding needed.

``history = k > 0`` appends memory (the paper's agents are oblivious; this is opt-in):
``[frame_t, frame_{t-1}, ..., frame_{t-k}, a_{t-1}, ..., a_{t-k}]``, most recent first, where
``a`` is the agent's own displacement request in its body frame (``dim`` numbers in the unit
ball, see ``swarm_env.actions``). At reset the past is filled as if the agent had stood still for
``k`` rounds: copies of the first frame and zero requests.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from numba import njit

from swarm_env.core import RangeView, range_view

__all__ = [
    "OBS_MODES",
    "SENTINEL",
    "RangeEncoder",
    "encode_frames",
    "histogram_observations",
    "sorted_observations",
]

OBS_MODES = ("sorted", "histogram")
SENTINEL = -1.0
"""Padding of the ``sorted`` encoding for absent neighbours."""


@njit(cache=True, nogil=True)
def _sorted_frames(ranges, visible, counts, visibility, denom, out):
    """``out[b, i] = [ranges of i's neighbours / V, descending, padded; count / denom]``."""
    batch, n, slots = ranges.shape[0], ranges.shape[1], out.shape[2] - 1
    row = np.empty(n)
    small = n <= 17  # insertion sort beats the library sort for a handful of neighbours
    for b in range(batch):
        for i in range(n):
            m = 0
            for j in range(n):
                if visible[b, i, j]:
                    value = ranges[b, i, j] / visibility
                    if small:  # insert, keeping row[:m] descending
                        k = m
                        while k > 0 and row[k - 1] < value:
                            row[k] = row[k - 1]
                            k -= 1
                        row[k] = value
                    else:
                        row[m] = value
                    m += 1
            if not small:
                row[:m].sort()
                row[:m] = row[:m][::-1].copy()
            for s in range(slots):
                out[b, i, s] = row[s] if s < m else SENTINEL
            out[b, i, slots] = counts[b, i] / denom


@njit(cache=True, nogil=True)
def _histogram_frames(ranges, visible, counts, farthest, visibility, denom, out):
    """``out[b, i] = [neighbours per range bin / denom, count / denom, d_max / V]``."""
    batch, n, bins = ranges.shape[0], ranges.shape[1], out.shape[2] - 2
    hist = np.empty(bins, dtype=np.int64)
    for b in range(batch):
        for i in range(n):
            hist[:] = 0
            for j in range(n):
                if visible[b, i, j]:
                    hist[min(int(ranges[b, i, j] / visibility * bins), bins - 1)] += 1
            for k in range(bins):
                out[b, i, k] = hist[k] / denom
            out[b, i, bins] = counts[b, i] / denom
            out[b, i, bins + 1] = farthest[b, i] / visibility


def encode_frames(
    view: RangeView, visibility: float, mode: str = "sorted", max_neighbors=None, bins: int = 16
) -> np.ndarray:
    """One frame per agent of a batch, ``(batch, n, frame size)`` float32, from a range view.

    ``mode`` is ``"sorted"`` (``max_neighbors`` slots, default ``n - 1``) or ``"histogram"``.
    """
    batch, n = view.farthest.shape
    # Ranges are divided by V (not multiplied by 1 / V): division is monotone, so a visible
    # range r <= V gives r / V <= 1 exactly.
    if mode == "sorted":
        slots = n - 1 if max_neighbors is None else max_neighbors
        out = np.empty((batch, n, slots + 1), dtype=np.float32)
        _sorted_frames(view.ranges, view.visible, view.n_neighbors, visibility, n - 1.0, out)
    elif mode == "histogram":
        out = np.empty((batch, n, bins + 2), dtype=np.float32)
        _histogram_frames(
            view.ranges, view.visible, view.n_neighbors, view.farthest, visibility, n - 1.0, out
        )
    else:
        raise ValueError(f"mode must be one of {', '.join(map(repr, OBS_MODES))}; got {mode!r}")
    return out


def sorted_observations(
    positions: np.ndarray, visibility: float, max_neighbors: int | None = None
) -> np.ndarray:
    """The ``sorted`` frame of every agent of a batch of swarms, ``(batch, n, slots + 1)``.

    What the environment observes with ``obs_mode="sorted"`` and no history, for positions
    ``(batch, n, dim)`` in world units; ``max_neighbors`` slots (default ``n - 1``).
    """
    return encode_frames(range_view(positions, visibility), visibility, "sorted", max_neighbors)


def histogram_observations(positions: np.ndarray, visibility: float, bins: int = 16) -> np.ndarray:
    """The ``histogram`` frame of every agent of a batch of swarms, ``(batch, n, bins + 2)``."""
    return encode_frames(range_view(positions, visibility), visibility, "histogram", bins=bins)


class RangeEncoder:
    """Encodes the range multisets of a batch of swarms and keeps each agent's optional history.

    Batch-first: frames are ``(batch, n, frame_size)`` and observations ``(batch, n, size)``
    float32. The PettingZoo environment uses ``batch = 1``; the vector environment one row per
    swarm, resetting the history of finished swarms alone (``reset(frame, swarms)``).
    """

    def __init__(
        self,
        mode: str,
        n_agents: int,
        dim: int,
        visibility: float,
        max_neighbors: int,
        bins: int,
        history: int,
        batch: int = 1,
    ):
        self.mode = mode
        self.n = n_agents
        self.dim = dim
        self.visibility = visibility
        self.max_neighbors = max_neighbors
        self.bins = bins
        self.history = history
        self.batch = batch
        if mode == "sorted":
            low = np.full(max_neighbors + 1, SENTINEL)
            low[-1] = 0.0
        else:
            low = np.zeros(bins + 2)
        self.frame_size = low.size
        k = history
        self.low = np.concatenate([np.tile(low, k + 1), np.full(k * dim, -1.0)]).astype(np.float32)
        self.high = np.ones_like(self.low)
        self._frame = np.zeros((batch, n_agents, self.frame_size), dtype=np.float32)
        self._past_frames = np.zeros((batch, n_agents, k, self.frame_size), dtype=np.float32)
        self._past_actions = np.zeros((batch, n_agents, k, dim), dtype=np.float32)

    @property
    def size(self) -> int:
        return self.low.size

    def space(self) -> spaces.Box:
        """A new observation space of one agent."""
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def frame(self, view: RangeView) -> np.ndarray:
        """One frame per agent ``(batch, n, frame_size)`` float32 from a batch's range view."""
        return encode_frames(view, self.visibility, self.mode, self.max_neighbors, self.bins)

    def reset(self, frame: np.ndarray, swarms: np.ndarray | None = None) -> np.ndarray:
        """Start the history of ``swarms`` (all if None; a bool mask or indices) from ``frame``.

        ``frame`` holds the new frames of those swarms only, ``(len(swarms), n, frame_size)``.
        Returns the observations of the whole batch ``(batch, n, size)``.
        """
        sel = slice(None) if swarms is None else swarms
        # Copy on write: an earlier observation may be this very array (``push`` returns it).
        self._frame = self._frame.copy()
        self._frame[sel] = frame
        if not self.history:
            return self._frame.copy()
        self._past_frames[sel] = frame[:, :, None, :]
        self._past_actions[sel] = 0.0
        return self._stack()

    def push(self, frame: np.ndarray, requests: np.ndarray | None) -> np.ndarray:
        """Record the body-frame requests ``(batch, n, dim)`` just made and the new frames.

        Returns the observations ``(batch, n, size)``.
        """
        if not self.history:
            self._frame = frame
            return frame
        self._past_frames[:, :, 1:] = self._past_frames[:, :, :-1]
        self._past_frames[:, :, 0] = self._frame
        self._past_actions[:, :, 1:] = self._past_actions[:, :, :-1]
        norm = np.sqrt((requests * requests).sum(axis=-1, keepdims=True))
        # The core projects requests longer than 1 onto the unit sphere; record what it used.
        self._past_actions[:, :, 0] = requests / np.maximum(norm, 1.0)
        self._frame = frame
        return self._stack()

    def _stack(self) -> np.ndarray:
        b, n = self.batch, self.n
        return np.concatenate(
            [
                self._frame,
                self._past_frames.reshape(b, n, -1),
                self._past_actions.reshape(b, n, -1),
            ],
            axis=2,
        )
