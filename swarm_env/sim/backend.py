"""The view backend of an engine: how the pairs of a swarm are held and stepped, chosen once.

A swarm's pairs can be held two ways, and stepped by numba or torch, with the same bits in every
output:

``DenseBackend``
    All pairs: ``RangeView``'s ``(B, n, n)`` ranges and visibility, the shielded round of
    ``kernels.shield`` (which also fills the view and the diameter in the same pass, when the
    round observes), and the free round off the exact shield. Memory quadratic in ``n``.
``GridBackend``
    Neighbour lists: ``SparseView``'s CSR lists built on the uniform-grid index, the shielded
    round of ``grid``, the view and the diameter in their own passes. Memory linear in ``n`` at
    a bounded density.
``TorchBackend``
    All pairs on torch tensors on a device (``torch_round``, ``torch_view``), the engine's numpy
    arrays converted at its boundary; the same bits as ``DenseBackend`` in float64. Chosen on
    request (``choose_backend(..., backend="torch")``), for every swarm size.

``choose_backend`` picks one for a swarm size, dynamics and implementation: on numba, the grid
from ``core.GRID_MIN_AGENTS`` agents under the exact shield, else all pairs (range noise is drawn
for every pair of a ``(B, n, n)`` array, so off the exact shield all pairs is the only layout);
on torch, all pairs for every size (the grid index is numba's only).
An engine asks once, at construction, and from then on calls its backend: allocation
(``new_view``), the view of positions (``view``), the shielded round (``shielded_round``), a
reset's statistics (``start_stats``, ``store``) and the memory estimate (``pair_bytes``), and
never which backend it holds.

Why a backend object beside the view classes, not methods on them: the views are values (what
the agents sense, handed to encodings, rewards and policies), while allocation, the round and the
estimate are decided before any view exists and need the visibility and band; a backend holds
those constants once. What a consumer of a view needs from its layout, the view itself offers:
the methods both classes implement (``range_sums``, ``edge_list``) and, for a consumer with a
compiled kernel per layout (an encoding), ``apply(all_pairs, lists, ...)``, which calls the form
that fits the view. So nothing outside this module and the view classes asks which is in use.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import memory
from swarm_env.install import extra_hint
from swarm_env.sim import grid, kernels, metrics
from swarm_env.sim.band import ToleranceBand
from swarm_env.sim.core import (
    RangeView,
    SparseView,
    StepResult,
    _range_view,
    range_sq_threshold,
    sparse_range_view,
    uses_grid,
)

__all__ = [
    "BACKENDS",
    "DenseBackend",
    "GridBackend",
    "TorchBackend",
    "ViewBackend",
    "choose_backend",
]


class ViewBackend:
    """The interface of a view backend for swarms of ``n_agents`` in ``dim`` dimensions.

    Attributes:
        name: ``"dense"``, ``"grid"`` or ``"torch"`` (what reports and tests read).
        bytes_per_pair: bytes a held pair takes in a view (memory estimates).
    """

    name = "backend"
    bytes_per_pair = 0

    def __init__(self, n_agents: int, dim: int, visibility: float, band: ToleranceBand):
        self.n_agents, self.dim, self.visibility, self.band = n_agents, dim, visibility, band
        self.vis_sq = range_sq_threshold(visibility)
        self.boundary_range = band.boundary_range(visibility)
        # The shield's constants, in the kernels' argument order.
        self._shield_args = (visibility, self.vis_sq, band.margin, self.boundary_range)

    def new_view(self, num_swarms: int) -> RangeView | SparseView:
        """An empty view of ``num_swarms`` swarms, the state's buffer before reset."""
        raise NotImplementedError

    def view(self, positions: np.ndarray) -> RangeView | SparseView:
        """What the agents of ``positions`` ``(B, n, dim)`` sense (positions not re-checked)."""
        raise NotImplementedError

    def shielded_round(
        self, view, positions, req, active, moving, observe: bool, out: StepResult, diameter
    ) -> RangeView | SparseView:
        """The shield on exact ranges, the certified radius and the exact no-loss check, from
        ``positions`` with their current ``view`` into ``out``; returns the view to hold next.

        With ``observe`` (every swarm active) the returned view and ``diameter`` ``(B,)`` (in
        units of V, written in place) are those of the new positions; without, ``view`` is
        returned as it was and ``diameter`` left alone. ``moving`` is ``kernels.shield.EVERYONE``
        or the ``(B, n)`` activation draws."""
        raise NotImplementedError

    def free_round(self, view, positions, req, out: StepResult, agent_losses, diameter) -> None:
        """The round off the exact shield (``DenseBackend.free_round``): only on all pairs,
        which ``choose_backend`` picks for every swarm off the exact shield."""
        raise NotImplementedError

    def start_stats(self, starts: np.ndarray, view) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(connected, edges, diameter)`` ``(k,)`` of ``k`` starts and their view: the graph is
        connected, its number of edges, and the normalised diameter."""
        raise NotImplementedError

    def store(self, held, swarms: np.ndarray, view, positions: np.ndarray):
        """The view to hold after a reset of rows ``swarms`` to ``view`` (their view), where
        ``positions`` are the whole batch's (already reset)."""
        raise NotImplementedError

    def listed_per_agent(self, degree_bound: float) -> float:
        """The pairs an agent's row of a view holds, given a bound on its mean degree."""
        raise NotImplementedError

    def pair_bytes(self, degree_bound: float) -> float:
        """An estimate of the bytes the pairs of one swarm take: the view, twice in a round."""
        return 2 * self.bytes_per_pair * self.n_agents * self.listed_per_agent(degree_bound)


class DenseBackend(ViewBackend):
    """All pairs: ``RangeView``, the all-pairs kernels of ``kernels.shield``."""

    name = "dense"
    bytes_per_pair = 9  # a float64 range and a bool

    def new_view(self, num_swarms):
        b, n = num_swarms, self.n_agents
        return RangeView(
            ranges=np.zeros((b, n, n)),
            visible=np.zeros((b, n, n), dtype=bool),
            n_neighbors=np.zeros((b, n), dtype=np.int64),
            farthest=np.zeros((b, n)),
            radius=np.zeros((b, n)),
        )

    def view(self, positions):
        return _range_view(positions, self.visibility, self.band)

    def shielded_round(self, view, positions, req, active, moving, observe, out, diameter):
        outs = (
            out.positions,
            out.radius,
            out.farthest,
            out.farthest_next,
            out.edges_lost,
            out.edges_gained,
            out.reverted,
            out.absorbing,
        )
        if observe:  # the view and the diameter in the round's own pass over the pairs
            kernels.shield.observed_shielded_step(
                positions,
                req,
                moving,
                *self._shield_args,
                *outs,
                view.ranges,
                view.visible,
                view.n_neighbors,
                view.radius,
                diameter,
            )
            np.copyto(view.farthest, out.farthest_next)
            if self.visibility != 1.0:  # dividing by 1.0 is exact: skip it
                diameter /= self.visibility
        else:
            out.farthest_next[:] = view.farthest  # kept for the inactive swarms
            kernels.shield.shielded_step(positions, req, active, moving, *self._shield_args, *outs)
        return view

    def free_round(self, view, positions, req, out: StepResult, agent_losses, diameter) -> None:
        """Off the exact shield: every agent moves by ``out.radius`` times its request,
        unchecked (edges may be lost: counted per swarm in ``out`` and per agent in
        ``agent_losses``); then ``view`` and ``diameter`` are measured anew at the new
        positions, exactly (range noise is the caller's to add)."""
        kernels.shield.free_step(
            positions,
            req,
            out.radius,
            self.vis_sq,
            out.positions,
            out.edges_lost,
            out.edges_gained,
            agent_losses,
        )
        out.reverted.fill(0)
        kernels.shield.range_view(
            out.positions,
            self.vis_sq,
            self.visibility,
            self.band.margin,
            self.boundary_range,
            view.ranges,
            view.visible,
            view.n_neighbors,
            view.farthest,
            view.radius,
        )
        np.divide(view.ranges.max(axis=(1, 2)), self.visibility, out=diameter)

    def start_stats(self, starts, view):
        connected = np.empty(starts.shape[0], dtype=np.bool_)
        kernels.graph.is_connected(starts, self.vis_sq, connected)
        edges = view.visible.sum(axis=(1, 2)) // 2
        return connected, edges, view.ranges.max(axis=(1, 2)) / self.visibility

    def store(self, held, swarms, view, positions):
        for name in ("ranges", "visible", "n_neighbors", "farthest", "radius"):
            getattr(held, name)[swarms] = getattr(view, name)
        return held

    def listed_per_agent(self, degree_bound):
        return self.n_agents  # every pair, the diagonal too


class GridBackend(ViewBackend):
    """Neighbour lists: ``SparseView`` and the grid index's shielded round (``grid``)."""

    name = "grid"
    bytes_per_pair = 16  # an int64 neighbour and a float64 range

    def new_view(self, num_swarms):
        b, n = num_swarms, self.n_agents
        return SparseView(
            indptr=np.zeros((b, n + 1), dtype=np.int64),
            neighbors=np.zeros(0, dtype=np.int64),
            ranges=np.zeros(0),
            n_neighbors=np.zeros((b, n), dtype=np.int64),
            farthest=np.zeros((b, n)),
            radius=np.zeros((b, n)),
        )

    def view(self, positions):
        return sparse_range_view(positions, self.visibility, self.band)

    def shielded_round(self, view, positions, req, active, moving, observe, out, diameter):
        out.farthest_next[:] = view.farthest  # kept for the inactive swarms
        grid.shielded_step(
            positions,
            req,
            active,
            moving,
            *self._shield_args,
            grid.REACH,
            out.positions,
            out.radius,
            out.farthest,
            out.farthest_next,
            out.edges_lost,
            out.edges_gained,
            out.reverted,
            out.absorbing,
        )
        if not observe:
            return view
        # The lists and the diameter in their own passes (the lists' length is not known before).
        view = self.view(out.positions)
        diameter[:] = metrics.normalized_diameter(out.positions, self.visibility)
        return view

    def start_stats(self, starts, view):
        connected = metrics.n_components(starts, self.visibility) == 1
        edges = view.n_neighbors.sum(axis=1) // 2
        return connected, edges, metrics.normalized_diameter(starts, self.visibility)

    def store(self, held, swarms, view, positions):
        # The lists of the whole batch (the other rows' are unchanged, but the offsets move).
        return view if swarms.size == held.n_neighbors.shape[0] else self.view(positions)

    def listed_per_agent(self, degree_bound):
        return degree_bound


class TorchBackend(DenseBackend):
    """All pairs on torch tensors on a device: ``DenseBackend``'s layout (a numpy ``RangeView``,
    a numpy ``StepResult``) and, in float64, its bits; the view and the rounds run by
    ``torch_backend.TorchRounds`` (``torch_round``, ``torch_view``), which converts the
    engine's arrays at its boundary. A reset's statistics and the held view stay on the host
    (``DenseBackend``'s); range noise is the engine's to add, as on numba. Imports torch when
    built, not before.

    Args:
        n_agents: agents per swarm.
        dim: 2 or 3.
        visibility: ``V``.
        band: the tolerance band.
        device: a torch device or its name (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...).
        dtype: ``torch.float64`` (None, the default: the numba kernels' bits) or
            ``torch.float32`` (only with a band whose margin is at least
            ``torch_view.FLOAT32_MARGIN_FLOOR``, and positions that are float32 numbers).
        exact: the swarms step under the exact shield (where numba would hold swarms from
            ``core.GRID_MIN_AGENTS`` agents on the grid index, which torch does not cover).

    Raises:
        ValueError: torch is not installed (naming the command that installs it); a device
            torch cannot use; float32 with a band under which the shield is not exact in float32
            (naming the band to use); a swarm from ``core.GRID_MIN_AGENTS`` agents whose pairs
            do not fit in the device's free memory.
    """

    name = "torch"
    # The held numpy view (a float64 range and a bool per pair) and a round's temporaries on the
    # device: about ten float64 values per ordered pair in all (the pair buffers of torch_round,
    # their gathers, the (B, n, n) matrices assembled from them), counted twice by pair_bytes.
    bytes_per_pair = 40

    def __init__(
        self,
        n_agents: int,
        dim: int,
        visibility: float,
        band: ToleranceBand,
        device: Any = "cpu",
        dtype: Any = None,
        exact: bool = True,
    ):
        super().__init__(n_agents, dim, visibility, band)
        try:
            from swarm_env.sim import torch_backend
        except ImportError:
            raise ValueError(
                f"backend='torch' needs torch, which is not installed: {extra_hint('train')}"
            ) from None
        kwargs = {} if dtype is None else {"dtype": dtype}
        self.rounds = torch_backend.TorchRounds(visibility, band, device, **kwargs)
        self.device, self.dtype = self.rounds.device, self.rounds.dtype
        if exact and uses_grid(n_agents, dim):
            # Numba holds such swarms as neighbour lists (the grid index); torch only all pairs.
            needed = self.pair_bytes(n_agents - 1.0)
            available = self.rounds.free_bytes()
            if needed > available / 2:
                raise ValueError(
                    f"backend='torch' holds all pairs (the grid index of large swarms is numba's "
                    f"only): one swarm of {n_agents} agents needs about "
                    f"{memory.format_bytes(needed)}, {self.device} has "
                    f"{memory.format_bytes(available)} free; use backend='numba'"
                )

    def view(self, positions):
        return self.rounds.view(positions)

    def shielded_round(self, view, positions, req, active, moving, observe, out, diameter):
        return self.rounds.shielded_round(
            view, positions, req, active, moving, observe, out, diameter
        )

    def free_round(self, view, positions, req, out: StepResult, agent_losses, diameter) -> None:
        self.rounds.free_round(view, positions, req, out, agent_losses, diameter)


BACKENDS = ("numba", "torch")
"""The implementations a swarm can step on: the numba kernels (all pairs, or the grid index for
large swarms) or torch tensors on a device (all pairs, ``torch_backend.TorchBackend``)."""


def choose_backend(
    n_agents: int,
    dim: int,
    visibility: float,
    band: ToleranceBand,
    exact: bool = True,
    backend: str = "numba",
    device: str = "cpu",
) -> ViewBackend:
    """The backend for swarms of ``n_agents`` in ``dim`` dimensions.

    Args:
        n_agents: agents per swarm.
        dim: 2 or 3.
        visibility: ``V``.
        band: the tolerance band.
        exact: the swarms step under the exact shield.
        backend: ``"numba"``: the grid's neighbour lists from ``core.GRID_MIN_AGENTS`` agents
            under the ``exact`` shield, all pairs otherwise; ``"torch"``: all pairs on torch
            tensors on ``device`` (``TorchBackend``, float64: the same bits),
            for every swarm size, imported only here.
        device: the torch device of ``backend="torch"`` (ignored by numba).

    Raises:
        ValueError: an unknown ``backend``; from ``TorchBackend``, a device torch cannot use or
            a large swarm whose pairs do not fit on it; ``backend="torch"`` without torch
            installed (naming the command that installs it).
    """
    if backend == "torch":
        return TorchBackend(n_agents, dim, visibility, band, device=device, exact=exact)
    if backend != "numba":
        raise ValueError(
            f"backend must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}"
        )
    cls = GridBackend if exact and uses_grid(n_agents, dim) else DenseBackend
    return cls(n_agents, dim, visibility, band)
