"""The shielded and free rounds in torch: ``kernels.shield``'s ``shielded_step``,
``observed_shielded_step`` and ``free_step`` as batched tensor operations on ``(B, n, dim)``
positions, on any torch device, so that the environment can step beside a policy on its GPU.
Imported only on request (``import swarm_env`` imports no torch). The view, the radius, the data
layout and the float32 rule are in ``torch_view``.

Same semantics, same bits. Each function takes the kernel's arguments in the kernel's order
(``backend.ViewBackend._shield_args`` is ``(visibility, vis_sq, margin, boundary_range)``;
``torch_view.shield_args`` forms them for a dtype) and returns its outputs as tensors; in float64
every output equals the kernel's bit for bit (``torch_view`` says why). The loops over the swarms,
the agents and the pairs become tensor operations on the whole batch; what remains a Python loop
is the exact check's passes. The shielded rounds refuse float32 unless the band keeps the shield
exact in float32 (``torch_view.check_dtype``).

The exact check. After the move the kernel recomputes every pair; while some previously visible
pair is lost it marks the endpoints of every lost pair (the marks taken from the positions before
any of this pass's cuts), then cuts each marked agent's move once more (its move from the old
position becomes ``radius * request * 0.5**cuts``, or it is put back after ``_MAX_HALVINGS``
cuts or with radius 0) and checks again. A cut of agent ``m`` reads only ``m``'s own count,
request, radius and old position, so the order in which the kernel visits the marked agents of a
pass cannot change a bit: one pass is one masked tensor update of all marked agents of all swarms
at once, and the passes run until no swarm has a lost pair. So the batched form is the kernel's,
bit for bit, halvings and put-backs included: nothing here is approximate. Only the swarms that
lost a pair at the first check take part in the passes; with the default band inside the
coordinate bound there are none, and a round is two passes over the pairs and two syncs with the
host (whether a request is too long to square, whether a pair was lost).

``backend.TorchBackend`` wraps these (``torch_backend``) as ``DenseBackend`` wraps the kernels:
``shielded_round`` is ``observed_shielded_step`` (then ``diameter / V``) or ``shielded_step``
with ``farthest_next=view.farthest``; ``free_round`` is ``free_step``, then
``torch_view.range_view`` of the new positions and their widest range. The noisy modes'
measurement stays the engine's (``dynamics.Dynamics.measure``, on the host); ``measure_ranges``
is its torch form.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from swarm_env.sim.core import RangeView, StepResult
from swarm_env.sim.kernels.shield import _MAX_HALVINGS
from swarm_env.sim.torch_view import (
    Array,
    Pairs,
    TorchRangeView,
    as_tensor,
    check_dtype,
    coordinate_rows,
    farthest_sq,
    pair_sq,
    pairs,
    positions_of,
    radius_from_sq,
    scratch,
    settle_constants,
    sqrt,
    view_of_pairs,
    visible,
)

__all__ = [
    "TorchStepResult",
    "free_step",
    "measure_ranges",
    "observed_shielded_step",
    "shielded_step",
]


@dataclass(frozen=True)
class TorchStepResult:
    """``core.StepResult`` with tensor fields (same names, shapes and meaning): ``positions``
    ``(B, n, dim)``; ``radius``, ``farthest``, ``farthest_next`` ``(B, n)`` (transposed views of
    batch-last tensors: not contiguous); ``edges_lost``, ``edges_gained``, ``reverted``
    ``(B,)`` int64; ``absorbing`` ``(B,)`` bool."""

    positions: torch.Tensor
    radius: torch.Tensor
    farthest: torch.Tensor
    farthest_next: torch.Tensor
    edges_lost: torch.Tensor
    edges_gained: torch.Tensor
    reverted: torch.Tensor
    absorbing: torch.Tensor

    def numpy(self) -> StepResult:
        """The same outputs as a ``core.StepResult`` of numpy arrays (copied to the CPU)."""
        return StepResult(*(getattr(self, f.name).cpu().numpy() for f in fields(self)))


@dataclass(frozen=True)
class _Moves:
    """Each agent's move in the kernels' arithmetic (``shield._move``): ``step`` ``(n, dim, B)``
    is ``scale * (request / big)`` per coordinate (times the fraction, the displacement),
    ``still`` ``(n, 1, B)`` the agents that stay whatever the fraction (radius 0, or a request
    that is not finite)."""

    step: torch.Tensor
    still: torch.Tensor

    def apply(
        self,
        old: torch.Tensor,
        fraction: torch.Tensor | None = None,
        out: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """New coordinate rows ``old + step * fraction`` (``fraction`` ``(n, 1, B)``, powers of
        2; None: 1), ``old`` itself (its bits: ``-0.0`` stays) for the agents that stay; into
        ``out`` when given."""
        step = self.step if fraction is None else self.step * fraction
        moved = torch.add(old, step, out=out)
        return torch.where(self.still, old, moved, out=moved)

    def take(self, rows: torch.Tensor) -> _Moves:
        """The moves of swarms ``rows`` only."""
        return _Moves(self.step.index_select(2, rows), self.still.index_select(2, rows))


def _norm_sq(q: torch.Tensor) -> torch.Tensor:
    """``(n, 1, B)``: the squared norm of rows ``q`` ``(n, dim, B)``, summed in coordinate
    order."""
    s = q[:, :1] * q[:, :1]
    for k in range(1, q.shape[1]):
        s.add_(q[:, k : k + 1] * q[:, k : k + 1])
    return s


def _moves(req: torch.Tensor, radius: torch.Tensor, out: torch.Tensor | None = None) -> _Moves:
    """``_Moves`` of request rows ``req`` ``(n, dim, B)`` at radii ``radius`` ``(n, B)``: the
    request projected onto the unit sphere when longer than 1, ``scale = r`` (norm at most 1) or
    ``r / sqrt(norm_sq)``; a request whose squared norm is not finite is divided by its largest
    component first, and one with a component that is not finite stays (``_move``). The steps go
    into ``out`` when given."""
    q = req
    r = radius[:, None, :]
    norm_sq = _norm_sq(q)
    huge = ~(norm_sq < torch.inf)
    still = r == 0.0
    if bool(huge.any()):  # a sync each round; true only beyond about 1.3e154 or not finite
        still = still | ~q.isfinite().all(dim=1, keepdim=True)  # else norm_sq is finite
        big = torch.where(huge, q.abs().amax(dim=1, keepdim=True), 1.0)
        q = q / big  # division by 1.0 is exact: the other agents keep their bits
        norm_sq = torch.where(huge, _norm_sq(q), norm_sq)
    # r / max(|q|, 1): r itself for |q| <= 1 (a square root at most 1 is at most 1, and r / 1.0
    # is r), r / |q| otherwise: the kernel's two cases, without a bool where (slow on the CPU).
    scale = r / sqrt(norm_sq).clamp_min_(1.0)
    return _Moves(torch.mul(scale, q, out=out), still)


def _mask(x: Array, like: torch.Tensor) -> torch.Tensor:
    """``x`` as a bool tensor on ``like``'s device."""
    return torch.as_tensor(x, device=like.device).to(torch.bool)


_FRACTIONS: dict[tuple[torch.dtype, torch.device], torch.Tensor] = {}


def _fractions(like: torch.Tensor) -> torch.Tensor:
    """``0.5**k`` for ``k = 0 .. _MAX_HALVINGS + 1`` in ``like``'s dtype and device (exact)."""
    key = (like.dtype, like.device)
    if key not in _FRACTIONS:
        values = [0.5**k for k in range(_MAX_HALVINGS + 2)]
        _FRACTIONS[key] = torch.tensor(values, dtype=like.dtype, device=like.device)
    return _FRACTIONS[key]


def _exact_check(
    old: torch.Tensor,
    now: torch.Tensor,
    sq: torch.Tensor,
    was: torch.Tensor,
    moves: _Moves,
    vis_sq: float,
    p: Pairs,
) -> torch.Tensor:
    """The exact no-loss check (module docstring) of coordinate rows ``now`` ``(n, dim, B)``
    moved from ``old``, with pair values ``sq`` and ``was`` (``visible`` before the move)
    ``(P, B)``: on the swarms that lost a pair, updates ``now`` and ``sq`` in place; returns
    ``reverted`` ``(B,)``, the agents whose move was cut (counted at the first cut of an agent
    that had moved, as ``shield._halve``)."""
    reverted = torch.zeros(now.shape[2], dtype=torch.int64, device=now.device)
    worst = torch.mul(sq, was, out=scratch(sq, "product", tuple(sq.shape))).amax(dim=0)
    rows = (worst > vis_sq).nonzero().squeeze(1)  # one sync with the host
    if rows.numel() == 0:
        return reverted
    fractions = _fractions(now)
    o, c = old.index_select(2, rows), now.index_select(2, rows)
    w, s = was.index_select(1, rows) > 0.0, sq.index_select(1, rows)
    m = moves.take(rows)
    cuts = torch.zeros((p.n, 1, rows.numel()), dtype=torch.int64, device=now.device)
    count = torch.zeros(rows.numel(), dtype=torch.int64, device=now.device)
    while True:
        lost = w & (s > vis_sq)
        if not bool(lost.any()):
            break
        marked = p.per_agent(lost).any(dim=1, keepdim=True)  # (n, 1, b): the lost pairs' ends
        cuts += marked
        count += (marked & (cuts == 1) & (c != o).any(dim=1, keepdim=True)).sum(dim=(0, 1))
        cut = m.apply(o, fractions[cuts.clamp(max=_MAX_HALVINGS + 1)])
        cut = torch.where(cuts > _MAX_HALVINGS, o, cut)  # put back
        c = torch.where(marked, cut, c)
        s = pair_sq(c, p)
    now[:, :, rows] = c
    sq[:, rows] = s
    reverted[rows] = count
    return reverted


def _round(
    pos: Array,
    req: Array,
    active: Array | None,
    moving: Array | None,
    visibility: float,
    vis_sq: float,
    margin: float,
    boundary_range: float,
    farthest_next: Array | None,
) -> tuple[TorchStepResult, Pairs, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``shield._step``: the round of both public forms; also returns the pairs, the new pair
    values ``sq`` and ``visible`` ``(P, B)`` and their certified radius ``(n, B)`` (the view's)."""
    t = as_tensor(pos)
    check_dtype(t.dtype, visibility, vis_sq, margin)
    batch, n, dim = t.shape
    p = pairs(n, dim, t.device)
    old = coordinate_rows(t, scratch(t, "old", (n, dim, batch)))
    shape = (p.incident.numel() // 2, batch)
    sq_old = pair_sq(old, p, scratch(t, "sq_old", shape))
    was = visible(sq_old, vis_sq, scratch(t, "was", shape))
    far, radius = radius_from_sq(farthest_sq(sq_old, was, p), visibility, margin, boundary_range)
    off = None if active is None else ~_mask(active, t)
    go = None
    if moving is not None and moving.shape[0] > 0:  # (0, n): everyone moves
        go = _mask(moving, t).T
    if off is not None:
        go = ~off if go is None else go & ~off
    if go is not None:
        radius = torch.where(go, radius, 0.0)
    req_rows = coordinate_rows(as_tensor(req, like=t), scratch(t, "req", (n, dim, batch)))
    moves = _moves(req_rows, radius, scratch(t, "step", (n, dim, batch)))
    now = moves.apply(old, out=scratch(t, "now", (n, dim, batch)))
    sq = pair_sq(now, p, scratch(t, "sq", shape))
    reverted = _exact_check(old, now, sq, was, moves, vis_sq, p)
    see = visible(sq, vis_sq, scratch(t, "see", shape))
    # No pair is lost (the check saw to it), so the gained pairs are the difference in number.
    gained = (see.sum(dim=0) - was.sum(dim=0)).to(torch.int64)
    far_next, r_next = radius_from_sq(farthest_sq(sq, see, p), visibility, margin, boundary_range)
    settle_x, settle_v = settle_constants(t.dtype)
    widest = torch.maximum(now.amax(dim=1), now.amin(dim=1).neg_())  # max_k |x_k|, (n, B)
    settle = widest.mul_(settle_x).add_(settle_v * visibility)
    # Every agent locked or settled, counted in float masks (bool comparisons are the slow
    # ones on the CPU): 1.0 + 0.0, 0.0 + 1.0 or 1.0 + 1.0 where it holds, 0.0 where it does not.
    held_still = torch.ge(far_next, boundary_range, out=torch.empty_like(far_next))
    held_still.add_(torch.le(r_next, settle, out=settle))
    absorbing = held_still.amin(dim=0) > 0.0
    if off is not None:
        held = far if farthest_next is None else as_tensor(farthest_next, like=t).T
        far = torch.where(off, held, far)
        far_next = torch.where(off, held, far_next)
        absorbing = absorbing | off
    out = TorchStepResult(
        positions=positions_of(now),
        radius=radius.T,
        farthest=far.T,
        farthest_next=far_next.T,
        edges_lost=torch.zeros(batch, dtype=torch.int64, device=t.device),  # the check's work
        edges_gained=gained,
        reverted=reverted,
        absorbing=absorbing,
    )
    return out, p, sq, see, r_next


def shielded_step(
    pos: Array,
    req: Array,
    active: Array | None,
    moving: Array | None,
    visibility: float,
    vis_sq: float,
    margin: float,
    boundary_range: float,
    farthest_next: Array | None = None,
) -> TorchStepResult:
    """One shielded round of every swarm ``b`` with ``active[b]``: ``kernels.shield.
    shielded_step``, its semantics and, in float64, its bits.

    Each moving agent moves by its certified radius times its request (projected onto the unit
    sphere when longer than 1); then the exact no-loss check cuts the moves of the endpoints of
    any pair that crossed ``vis_sq`` until none is lost (module docstring).

    Args:
        pos: positions ``(B, n, dim)`` (dim 2 or 3), a float64 tensor on any device (float32
            under ``torch_view.check_dtype``'s rule), or an array.
        req: requests ``(B, n, dim)`` (finite; taken to ``pos``'s dtype and device).
        active: ``(B,)`` bool, the swarms that step; None: all. An inactive swarm stays, with
            radius 0, no edge counted and ``absorbing`` True.
        moving: ``(B, n)`` bool, the agents activated this round (the others have radius 0 and
            stay); None or an array with no rows (``kernels.shield.EVERYONE``): every agent.
        visibility: ``V``.
        vis_sq: the squared-range threshold (``torch_view.shield_args``).
        margin: the band's margin.
        boundary_range: the band's boundary range.
        farthest_next: ``(B, n)``, the held ``d_max`` of the current positions: an inactive
            swarm's ``farthest`` and ``farthest_next`` (as the kernel reads them from its
            ``farthest_next`` buffer); None: the ``d_max`` computed from ``pos`` (the same when
            the held view is that of ``pos``).

    Returns:
        A ``TorchStepResult`` on ``pos``'s device; the inputs are not modified.

    Raises:
        ValueError: float32 under a band for which the shield is not exact.
    """
    out, *_ = _round(
        pos,
        req,
        active,
        moving,
        visibility,
        vis_sq,
        margin,
        boundary_range,
        farthest_next,
    )
    return out


def observed_shielded_step(
    pos: Array,
    req: Array,
    moving: Array | None,
    visibility: float,
    vis_sq: float,
    margin: float,
    boundary_range: float,
    view_out: RangeView | TorchRangeView | None = None,
) -> tuple[TorchStepResult, TorchRangeView, torch.Tensor]:
    """``shielded_step`` of every swarm, and what the agents then sense: ``kernels.shield.
    observed_shielded_step``, its semantics and, in float64, its bits.

    Args:
        pos: positions ``(B, n, dim)`` (``shielded_step``).
        req: requests ``(B, n, dim)``.
        moving: ``(B, n)`` bool activation mask, or None (or no rows) for every agent.
        visibility: ``V``.
        vis_sq: the squared-range threshold.
        margin: the band's margin.
        boundary_range: the band's boundary range.
        view_out: buffers of the batch to write the view into, as the kernel does
            (``torch_view.view_of_pairs``: a ``TorchRangeView`` on the round's device, or a numpy
            ``core.RangeView`` for float64 on the CPU); None: new tensors.

    Returns:
        ``(result, view, diameter)``: the round's ``TorchStepResult``; the ``TorchRangeView``
        of the new positions (its ``farthest`` is ``result.farthest_next``; with ``view_out``,
        tensors sharing its arrays), equal to ``torch_view.range_view`` of them; and
        ``diameter`` ``(B,)``, each swarm's widest range in world units (the kernel's, before
        the backend divides by ``V``).
    """
    out, p, sq, see, r_next = _round(
        pos, req, None, moving, visibility, vis_sq, margin, boundary_range, None
    )
    view = view_of_pairs(sq, see, p, out.farthest_next.T, r_next, view_out)
    return out, view, sqrt(sq.amax(dim=0))


def free_step(
    pos: Array, req: Array, radius: Array, vis_sq: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every agent moves by ``radius[b, i]`` times its request (projected onto the unit sphere
    when longer), unchecked: ``kernels.shield.free_step``, its semantics and, in float64, its
    bits. For the rounds off the exact shield (unshielded and noisy modes): edges may break.

    Args:
        pos: positions ``(B, n, dim)``, float64 or float32 tensor on any device, or an array.
        req: requests ``(B, n, dim)``.
        radius: ``(B, n)`` the length each agent may move by (its request's unit).
        vis_sq: the squared-range threshold (the visibility predicate, on the true positions).

    Returns:
        ``(positions, lost, gained, lost_by_agent)``: the new positions ``(B, n, dim)``; the
        visibility edges lost and gained ``(B,)`` int64; and ``(B, n)`` int64, the lost edges
        each agent was an end of.
    """
    t = as_tensor(pos)
    p = pairs(t.shape[1], t.shape[2], t.device)
    old = coordinate_rows(t)
    radii = as_tensor(radius, like=t).T
    now = _moves(coordinate_rows(as_tensor(req, like=t)), radii).apply(old)
    was, see = visible(pair_sq(old, p), vis_sq), visible(pair_sq(now, p), vis_sq)
    lost_pairs = was > see  # visible before and not after
    lost_by_agent = p.per_agent(lost_pairs).sum(dim=1).T.contiguous()
    lost = lost_pairs.sum(dim=0)
    gained = (see > was).sum(dim=0)
    return positions_of(now), lost, gained, lost_by_agent


def measure_ranges(
    ranges: Array,
    visible: Array,
    noise: Array,
    model: int,
    sigma: float,
    visibility: float,
    margin: float,
    sensor_margin: float,
    boundary_range: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """What the agents measure of the visible ranges, off the exact shield (range noise):
    ``kernels.shield.measure_ranges``, its semantics and, in float64, its bits, returned rather
    than written in place.

    Args:
        ranges: the true ranges ``(B, n, n)`` (a view's ``ranges``).
        visible: ``(B, n, n)`` bool, the visible pairs (the view's ``visible``).
        noise: ``(B, n, n)`` standard normals.
        model: 0 ``d + sigma V z``, 1 ``d (1 + sigma z)``, 2 ``d`` rounded to the nearest
            multiple of ``sigma V`` (halves up); each clipped to ``[0, V]``.
        sigma: the noise level.
        visibility: ``V``.
        margin: the band's margin.
        sensor_margin: the sensor margin, world units.
        boundary_range: the band's boundary range.

    Returns:
        ``(measured, far, radius)``: ``ranges`` with each visible entry measured (the others as
        they were); each agent's largest measured range ``(B, n)`` (0 with no neighbour); and
        its robust radius ``(V - far) / 2 - margin V - sensor_margin / 2`` ``(B, n)``, 0 where
        ``far >= boundary_range`` (locked) or where it is negative.
    """
    d = as_tensor(ranges)
    see = _mask(visible, d)
    z = as_tensor(noise, like=d)
    resolution = sigma * visibility
    if model == 0:
        m = d + resolution * z
    elif model == 1:
        m = d * (1.0 + sigma * z)
    else:  # divided by a tensor: CUDA divides by a CPU scalar as a product with its reciprocal
        m = torch.floor(d / torch.full_like(d, resolution) + 0.5) * resolution
    m = torch.where(see, m.clamp_(min=0.0, max=visibility), d)
    far = torch.where(see, m, 0.0).amax(dim=2)
    r = (visibility - far).mul_(0.5).sub_(margin * visibility).sub_(0.5 * sensor_margin)
    radius = r.clamp_(min=0.0).masked_fill_(far >= boundary_range, 0.0)
    return m, far, radius
