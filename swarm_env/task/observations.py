"""Range-only observation encodings of the PettingZoo environment (their compiled frames are
``swarm_env.sim.kernels.frames``).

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
ball, see ``swarm_env.task.actions``). At reset the past is filled as if the agent had stood still
for ``k`` rounds: copies of the first frame and zero requests.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any, ClassVar, cast

import numpy as np
from gymnasium import spaces

from swarm_env import checks
from swarm_env.sim.core import RangeView, SparseView, range_view
from swarm_env.sim.kernels import frames as _kernels
from swarm_env.sim.kernels.frames import SENTINEL
from swarm_env.task.component import Component, register, resolve

__all__ = [
    "OBSERVATIONS",
    "SENTINEL",
    "Encoding",
    "History",
    "RangeEncoder",
    "RangeHistogram",
    "SortedRanges",
    "encode_frames",
    "encoding_class",
    "histogram_observations",
    "make_encoding",
    "register_encoding",
    "sorted_observations",
]


class Encoding(Component):
    """A fixed-size, permutation-invariant frame of each agent's range multiset.

    The ``obs_mode`` option takes an instance (``obs_mode=MyEncoding(k=5)``: the parameters are
    the constructor's) or the name of a class registered in ``OBSERVATIONS``
    (``register_encoding``), which ``from_options`` builds from the options (reading the option
    fields it needs: ``sorted`` reads ``max_neighbors``, ``histogram`` reads ``bins``). A
    subclass sets ``name``, its frame's bounds ``low`` and ``high`` (float32 ``(frame_size,)``:
    given to this constructor, or properties) and gives one frame per agent of a batch from the
    batch's range view (``frames``): what the agents sense, and nothing else. The history of
    ``history > 0`` is the engine's and the same for every encoding (``History``).

    What the rest of the package asks an encoding instead of its name: its size
    (``frame_size``, and ``size_params`` for messages), and what a network needs to read it
    (``neighbour_set``, ``sentinel``, ``neighbour_slots``).

    Attributes:
        name: the ``obs_mode=`` option that selects it once registered.
        size_options: the options (and attributes of an instance) that set ``frame_size``:
            ``("max_neighbors",)`` for ``sorted``, ``("bins",)`` for ``histogram``.
        neighbour_set: the frame is ``[r_1, ..., r_M, c]``: one range per neighbour slot,
            farthest first, the slots without a neighbour ``sentinel``, then the neighbour
            count over ``n - 1``; a set of neighbours that a permutation-invariant network
            (``training.features``) reads, at any ``M``.
        sentinel: the padding of an absent neighbour (``neighbour_set`` encodings), else None.
    """

    name = "encoding"
    size_options: ClassVar[tuple[str, ...]] = ()
    neighbour_set: ClassVar[bool] = False
    sentinel: ClassVar[float | None] = None

    if TYPE_CHECKING:  # read-only: this constructor's attributes, or a subclass's properties

        @property
        def low(self) -> np.ndarray: ...

        @property
        def high(self) -> np.ndarray: ...

    def __init__(self, low: np.ndarray, high: np.ndarray):
        """An encoding whose frames lie in ``[low, high]``.

        Args:
            low: the least value of each number of a frame, ``(frame_size,)``.
            high: the largest, ``(frame_size,)``.
        """
        self.low = np.asarray(low, dtype=np.float32)  # type: ignore[misc]  # read-only, but to this constructor
        self.high = np.asarray(high, dtype=np.float32)  # type: ignore[misc]  # read-only, but to this constructor

    @classmethod
    def from_options(cls, options: Any) -> Encoding:
        """The encoding ``obs_mode="name"`` selects.

        Args:
            options: an ``EnvOptions``, or any object with the fields the class reads.

        Returns:
            ``cls()`` unless a subclass reads options.
        """
        # A class registered by name takes no arguments, or overrides this method.
        return cast("Callable[[], Encoding]", cls)()

    @property
    def frame_size(self) -> int:
        """The numbers in one frame."""
        return self.low.size

    def neighbour_slots(self) -> int | None:
        """The neighbour slots of a ``neighbour_set`` frame (``frame_size - 1``), else None."""
        return self.frame_size - 1 if self.neighbour_set else None

    def size_params(self) -> dict[str, Any]:
        """The parameters that set ``frame_size``, by option name (``{"bins": 16}``)."""
        return {k: getattr(self, k) for k in self.size_options}

    def frames(self, view: RangeView | SparseView, visibility: float) -> np.ndarray:
        """One frame per agent of a batch, from what the agents sense.

        An encoding that reads only ``n_neighbors``, ``farthest`` and ``radius`` works with
        both views as it is; one with a kernel per layout hands both to
        ``view.apply(all_pairs, lists, ...)``, which calls the one that fits.

        Args:
            view: a range view in world units: a ``RangeView``, or for large swarms a
                ``SparseView`` (neighbour lists; the engine's view from
                ``core.GRID_MIN_AGENTS`` agents).
            visibility: V, world units.

        Returns:
            ``(batch, n, frame_size)`` float32.
        """
        raise NotImplementedError


class SortedRanges(Encoding):
    """``[r_1, ..., r_M, c]``: visible ranges / V sorted descending, padded with ``SENTINEL``,
    then the neighbour count over ``n - 1`` (``M = max_neighbors``; the farthest ``M`` kept)."""

    name = "sorted"
    size_options = ("max_neighbors",)
    neighbour_set = True
    sentinel = SENTINEL

    def __init__(self, max_neighbors: int):
        self.max_neighbors = checks.integer("max_neighbors", max_neighbors, 1)

    @classmethod
    def from_options(cls, options):
        return cls(options.max_neighbors)

    # Bounds made when asked (once, for the spaces): the options check the memory a frame
    # size needs before anything of that size is allocated.
    @property
    def frame_size(self) -> int:
        return self.max_neighbors + 1

    @property
    def low(self) -> np.ndarray:
        low = np.full(self.frame_size, SENTINEL, dtype=np.float32)
        low[-1] = 0.0
        return low

    @property
    def high(self) -> np.ndarray:
        return np.ones(self.frame_size, dtype=np.float32)

    def frames(self, view, visibility):
        batch, n = view.farthest.shape
        out = np.empty((batch, n, self.frame_size), dtype=np.float32)
        # Ranges are divided by V (not multiplied by 1 / V): division is monotone, so a visible
        # range r <= V gives r / V <= 1 exactly.
        view.apply(_kernels.sorted_all_pairs, _kernels.sorted_lists, visibility, n - 1.0, out)
        return out


class RangeHistogram(Encoding):
    """``[h_1, ..., h_B, c, f]``: neighbours per range bin over ``n - 1``, the count over
    ``n - 1`` and ``d_max / V`` (``B = bins`` bins of width ``1 / B``, the last one closed)."""

    name = "histogram"
    size_options = ("bins",)

    def __init__(self, bins: int = 16):
        self.bins = checks.integer("bins", bins, 1)

    @classmethod
    def from_options(cls, options):
        return cls(options.bins)

    @property
    def frame_size(self) -> int:
        return self.bins + 2

    @property
    def low(self) -> np.ndarray:
        return np.zeros(self.frame_size, dtype=np.float32)

    @property
    def high(self) -> np.ndarray:
        return np.ones(self.frame_size, dtype=np.float32)

    def frames(self, view, visibility):
        batch, n = view.farthest.shape
        out = np.empty((batch, n, self.frame_size), dtype=np.float32)
        view.apply(_kernels.histogram_all_pairs, _kernels.histogram_lists, visibility, n - 1.0, out)
        return out


OBSERVATIONS: dict[str, type[Encoding]] = {}
"""Observation encodings by name: the values of the ``obs_mode`` option."""


def register_encoding(cls: type[Encoding]) -> type[Encoding]:
    """Add an encoding class to ``OBSERVATIONS`` under its ``name``; a class decorator too.

    ``obs_mode="name"`` then builds it with ``cls.from_options(options)``.

    Args:
        cls: an ``Encoding`` subclass.

    Returns:
        ``cls``.

    Raises:
        ValueError: ``cls`` is not an ``Encoding`` subclass, or its name is taken.
    """
    return register(OBSERVATIONS, cls, Encoding, "encoding")


def encoding_class(mode: str | Encoding) -> type[Encoding] | None:
    """The class of the encoding ``mode`` (a registered name or an instance); None for an
    unknown name (what an encoding is, asked of a configuration before options are built)."""
    if isinstance(mode, Encoding):
        return type(mode)
    return OBSERVATIONS.get(mode) if isinstance(mode, str) else None


for _cls in (SortedRanges, RangeHistogram):
    register_encoding(_cls)


def make_encoding(mode: str | Encoding, n_agents: int, **options) -> Encoding:
    """The encoding ``mode`` (a name in ``OBSERVATIONS``, or an ``Encoding``, returned as it is)
    for ``n_agents`` outside an environment: built by its ``from_options`` from ``options``
    (``max_neighbors``, default ``n_agents - 1``; ``bins``, default 16; any others)."""
    fields = {"n_agents": n_agents, "max_neighbors": n_agents - 1, "bins": 16}
    fields.update({k: v for k, v in options.items() if v is not None})
    return resolve("obs_mode", mode, OBSERVATIONS, Encoding, SimpleNamespace(**fields))


def encode_frames(
    view: RangeView, visibility: float, mode: str = "sorted", max_neighbors=None, bins: int = 16
) -> np.ndarray:
    """One frame per agent of a batch, ``(batch, n, frame size)`` float32, from a range view.

    ``mode`` is ``"sorted"`` (``max_neighbors`` slots, default ``n - 1``) or ``"histogram"``.
    """
    n = view.farthest.shape[1]
    encoding = make_encoding(mode, n, max_neighbors=max_neighbors, bins=bins)
    return encoding.frames(view, visibility)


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


@dataclass
class History:
    """Each agent's current frame and, with ``history = k > 0``, its last ``k`` frames and its
    own last ``k`` body-frame requests: part of the engine's state, batch-first float32.

    ``observations()`` stacks them as ``[frame_t, frame_{t-1}, ..., frame_{t-k}, a_{t-1}, ...,
    a_{t-k}]`` ``(batch, n, size)``. At reset the past is filled as if the agent had stood still
    for ``k`` rounds: copies of the first frame and zero requests.
    """

    frame: np.ndarray
    past_frames: np.ndarray
    past_actions: np.ndarray

    @classmethod
    def empty(cls, batch: int, n: int, frame_size: int, k: int, dim: int) -> History:
        return cls(
            np.zeros((batch, n, frame_size), dtype=np.float32),
            np.zeros((batch, n, k, frame_size), dtype=np.float32),
            np.zeros((batch, n, k, dim), dtype=np.float32),
        )

    @property
    def length(self) -> int:
        return self.past_frames.shape[2]

    def reset(self, frame: np.ndarray, swarms=None) -> np.ndarray:
        """Start the history of ``swarms`` (all if None; a bool mask or indices) from ``frame``
        (the new frames of those swarms only). Returns the observations of the whole batch."""
        sel = slice(None) if swarms is None else swarms
        # ``frame`` may be the very array a caller holds as an observation (without history,
        # ``push`` and ``reset`` return it): it is never written into, only replaced (copy on
        # write, here, the one place that writes).
        self.frame = self.frame.copy()
        self.frame[sel] = frame
        if not self.length:
            return self.frame
        self.past_frames[sel] = frame[:, :, None, :]
        self.past_actions[sel] = 0.0
        return self.observations()

    def push(self, frame: np.ndarray, requests: np.ndarray) -> np.ndarray:
        """Record the body-frame requests ``(batch, n, dim)`` just made and the new frames;
        returns the observations ``(batch, n, size)``."""
        if not self.length:
            self.frame = frame
            return frame
        self.past_frames[:, :, 1:] = self.past_frames[:, :, :-1]
        self.past_frames[:, :, 0] = self.frame
        self.past_actions[:, :, 1:] = self.past_actions[:, :, :-1]
        norm = np.sqrt((requests * requests).sum(axis=-1, keepdims=True))
        # The core projects requests longer than 1 onto the unit sphere; record what it used.
        self.past_actions[:, :, 0] = requests / np.maximum(norm, 1.0)
        self.frame = frame
        return self.observations()

    def observations(self) -> np.ndarray:
        if not self.length:
            return self.frame.copy()
        b, n = self.frame.shape[:2]
        return np.concatenate(
            [self.frame, self.past_frames.reshape(b, n, -1), self.past_actions.reshape(b, n, -1)],
            axis=2,
        )


def observation_bounds(encoding: Encoding, history: int, dim: int) -> tuple[np.ndarray, ...]:
    """``(low, high)`` float32 of one agent's observation: ``history + 1`` frames, then
    ``history`` requests in ``[-1, 1]``."""
    k = history
    low = np.concatenate([np.tile(encoding.low, k + 1), np.full(k * dim, -1.0)])
    high = np.concatenate([np.tile(encoding.high, k + 1), np.ones(k * dim)])
    return low.astype(np.float32), high.astype(np.float32)


class RangeEncoder:
    """An encoding and a ``History``: encodes a batch's range views and keeps the history.

    Batch-first: frames are ``(batch, n, frame_size)`` and observations ``(batch, n, size)``
    float32. The engine holds the same two parts separately (the history is part of its state);
    this class keeps them together for code that encodes outside an environment (a trained
    model's policy does).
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
        self.encoding = make_encoding(mode, n_agents, max_neighbors=max_neighbors, bins=bins)
        self.frame_size = self.encoding.frame_size
        self.low, self.high = observation_bounds(self.encoding, history, dim)
        self.state = History.empty(batch, n_agents, self.frame_size, history, dim)

    @property
    def size(self) -> int:
        return self.low.size

    def space(self) -> spaces.Box:
        """A new observation space of one agent."""
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def frame(self, view: RangeView) -> np.ndarray:
        """One frame per agent ``(batch, n, frame_size)`` float32 from a batch's range view."""
        return self.encoding.frames(view, self.visibility)

    def reset(self, frame: np.ndarray, swarms: np.ndarray | None = None) -> np.ndarray:
        """Start the history of ``swarms`` (all if None) from ``frame``; see ``History.reset``."""
        return self.state.reset(frame, swarms)

    def push(self, frame: np.ndarray, requests: np.ndarray) -> np.ndarray:
        """Record the requests just made and the new frames; see ``History.push``."""
        return self.state.push(frame, requests)
