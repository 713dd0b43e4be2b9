"""The range view and the certified radius in torch: ``kernels.shield``'s ``range_view`` and
``certified_radius`` as batched tensor operations on any torch device. Imported only on request
(``import swarm_env`` imports no torch); the shielded and free rounds are in ``torch_round``.

Layout. Coordinates are held batch last, ``(n, dim, B)`` (``coordinate_rows``), and a pair
quantity as ``(P, B)`` over the ``P = n (n - 1) / 2`` pairs ``i < j`` (``Pairs``, gathered with
one ``index_select``), so every elementwise operation runs along the batch, contiguous; a
per-agent maximum gathers each agent's ``n - 1`` pairs. The ``(B, n, n)`` matrices of a view are
assembled from the pairs at the end. The large temporaries of a round are kept per thread
(``scratch``) and reused: fresh multi-megabyte buffers cost page faults on the CPU.

Bits. Every squared range is formed as the kernels form it (``geometry._row``): per pair the
coordinate differences ``x_i - x_j``, their squares, and the sum in coordinate order (x, then y,
then z), each a separate elementwise operation (no matmul, cdist or fused multiply-add), so in
float64 every output equals the numba kernels' bit for bit; ``(x_i - x_j)**2 == (x_j - x_i)**2``
to the bit, so a view's matrix mirrors the pairs. A maximum, a comparison and a count are exact
whatever their order; ``+``, ``-``, ``*`` and ``/`` are IEEE on the CPU and on CUDA. Square
roots go through ``sqrt`` here: torch's own CPU ``sqrt`` (MKL's vectorised one, on this AVX2
build) is not correctly rounded, numpy's is, and so is CUDA's (what the bits on a GPU rest on;
``tests/swarm_env/sim/test_torch_round.py`` checks them where a GPU is present).

float32. The band of ``swarm_env.sim.band`` is derived for float64 (``u = 2**-53``). The same
argument with ``u = 2**-24`` and one change gives the float32 rule, refused otherwise with a
ValueError (``check_dtype``):

- The predicate. In float32 a pair within ``V`` (in exact arithmetic on its float32 coordinates)
  may compute a squared range above ``V**2``: each difference, square and sum rounds once, so the
  computed ``s`` is within a factor ``(1 + u)**5 < 1 + 5.1 u`` of the exact one (relative to the
  range, not to the coordinates: the operands are exact float32 values). The float32 threshold
  (``float32_sq_threshold``) is therefore ``V**2 (1 + 8 u)``, rounded up: every pair within ``V``
  is visible in float32 and counts in both endpoints' ``d_max``; a pair seen a few ulps beyond
  ``V`` has ``d_max >= boundary_range`` at both ends, so both are locked and it never moves.
- The margin. With ``X = (COORDINATE_BOUND + 1/2) V`` bounding every coordinate during a round,
  a visible pair's computed range is at least ``(1 - 3.6 u)`` times its range, a computed radius
  is within ``2 u V`` of ``(V - d_max) / 2 - margin V`` (``V`` itself rounds to float32), a
  displacement is at most ``(1 + 8 u)`` times the radius and rounding a new coordinate moves it
  by at most ``u X`` (``sqrt(3) u X`` per agent). Summed as in ``band``, the range after the
  move is at most ``V - 2 margin V + u (15.6 V + 2 sqrt(3) X)``: within ``V`` (with a float64
  re-computation's own rounding far inside the slack) whenever ``margin >=
  FLOAT32_MARGIN_FLOOR = u (32 + sqrt(3) (COORDINATE_BOUND + 1/2)) = 0.0103`` (the constant
  doubled for headroom). ``FLOAT32_BAND`` (margin and lock 0.0125, the lock above float32's
  ``LOCK_FLOOR``, ``u (21 + 2 COORDINATE_BOUND) = 0.0119``) is such a band.
- The range: ``V`` in ``[1e-15, 1e13]``, where squares of ranges near ``V`` are normal floats
  and no squared range inside the coordinate bound (at most ``12 X**2``) overflows.

As with the kernels, the coordinate bound is the caller's to check (``core.check_coordinates``):
the functions here take positions as they come.

The exact no-loss check runs in float32 too, in float32's own predicate; with such a band it
never fires for a pair within ``V``. The settle bound scales with the precision: ``2**-23 max_k
|x_k| + 2**-20 V`` in float32 (``2**-52`` and ``2**-49`` in float64, ``band``).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, fields

import numpy as np
import torch

from swarm_env.sim.band import COORDINATE_BOUND, SETTLE_COORDINATE, SETTLE_VISIBILITY, ToleranceBand
from swarm_env.sim.core import RangeView, range_sq_threshold

__all__ = [
    "FLOAT32_BAND",
    "FLOAT32_MARGIN_FLOOR",
    "TorchRangeView",
    "as_tensor",
    "certified_radius",
    "check_dtype",
    "clear_scratch",
    "empty_view",
    "float32_sq_threshold",
    "pairwise_sq_ranges",
    "range_view",
    "shield_args",
]

_U32 = 2.0**-24
FLOAT32_MARGIN_FLOOR = _U32 * (32.0 + math.sqrt(3.0) * (COORDINATE_BOUND + 0.5))
"""Smallest band margin with which the shield is exact in float32 inside the coordinate bound."""
FLOAT32_BAND = ToleranceBand(margin=0.0125, lock=0.0125)
"""A tolerance band for float32 rounds: margin above ``FLOAT32_MARGIN_FLOOR``."""
FLOAT32_VISIBILITY = (1e-15, 1e13)
"""The visibility radii accepted in float32 (squared ranges neither underflow nor overflow)."""

Array = torch.Tensor | np.ndarray


def as_tensor(x: Array, like: torch.Tensor | None = None) -> torch.Tensor:
    """``x`` as a tensor: a tensor as it is (moved to ``like``'s device), an array without a copy
    on the CPU. Integers become float64; a floating dtype other than float32 and float64 is
    refused (ValueError). With ``like``, floating inputs take ``like``'s dtype."""
    if isinstance(x, np.ndarray) and not x.flags.c_contiguous:
        x = np.ascontiguousarray(x)  # torch takes no negative strides
    t = torch.as_tensor(x, device=None if like is None else like.device)
    if like is not None:
        return t.to(like.dtype) if t.is_floating_point() else t
    if t.is_floating_point() and t.dtype not in (torch.float32, torch.float64):
        raise ValueError(f"positions must be float32 or float64, got {t.dtype}")
    if not t.is_floating_point():
        t = t.to(torch.float64)
    return t


def float32_sq_threshold(visibility: float) -> float:
    """The float32 visibility threshold ``V**2 (1 + 8 * 2**-24)``, rounded up to a float32:
    every pair within ``V`` computes a float32 squared range at most this (module docstring)."""
    s = np.float32(visibility * visibility * (1.0 + 8.0 * _U32))
    if float(s) < visibility * visibility * (1.0 + 8.0 * _U32):
        s = np.nextafter(s, np.float32(np.inf))
    return float(s)


def _check_float32_visibility(visibility: float) -> None:
    low, high = FLOAT32_VISIBILITY
    if not low <= visibility <= high:
        raise ValueError(
            f"a float32 round needs visibility in [{low:g}, {high:g}] (squared ranges stay "
            f"normal float32 numbers), got {visibility!r}"
        )


def check_dtype(dtype: torch.dtype, visibility: float, vis_sq: float, margin: float | None) -> None:
    """ValueError unless a round in ``dtype`` keeps the shield exact: float64 always; float32
    only with ``margin >= FLOAT32_MARGIN_FLOOR`` (``margin`` None: no radius is formed, no
    margin needed), ``V`` in ``FLOAT32_VISIBILITY`` and ``vis_sq >= float32_sq_threshold(V)``."""
    if dtype == torch.float64:
        return
    if dtype != torch.float32:
        raise ValueError(f"positions must be float32 or float64 tensors, got {dtype}")
    _check_float32_visibility(visibility)
    if margin is not None and not margin >= FLOAT32_MARGIN_FLOOR:
        raise ValueError(
            f"a float32 round needs a band margin >= FLOAT32_MARGIN_FLOOR = "
            f"{FLOAT32_MARGIN_FLOOR:.4g} (float32 rounding at the coordinate bound; e.g. "
            f"FLOAT32_BAND), got margin {margin!r}: use float64, or such a band"
        )
    if not vis_sq >= float32_sq_threshold(visibility):
        raise ValueError(
            f"a float32 round needs vis_sq >= float32_sq_threshold(V) = "
            f"{float32_sq_threshold(visibility)!r} (so that every pair within V is seen), got "
            f"{vis_sq!r}: take the constants from shield_args(V, band, torch.float32)"
        )


def shield_args(
    visibility: float, band: ToleranceBand, dtype: torch.dtype = torch.float64
) -> tuple[float, float, float, float]:
    """The shield's constants ``(visibility, vis_sq, margin, boundary_range)`` in the kernels'
    argument order (``backend.ViewBackend``), for rounds in ``dtype``.

    Args:
        visibility: the visibility radius ``V`` (already validated, ``core.validate_visibility``).
        band: the tolerance band.
        dtype: ``torch.float64`` (``vis_sq`` is ``core.range_sq_threshold``) or
            ``torch.float32`` (``float32_sq_threshold``).

    Returns:
        The four constants, as floats.

    Raises:
        ValueError: float32 with a band or a ``V`` under which it is not exact (``check_dtype``).
    """
    if dtype == torch.float32:
        _check_float32_visibility(visibility)
        vis_sq = float32_sq_threshold(visibility)
    else:
        vis_sq = range_sq_threshold(visibility)
    check_dtype(dtype, visibility, vis_sq, band.margin)
    return visibility, vis_sq, band.margin, band.boundary_range(visibility)


def settle_constants(dtype: torch.dtype) -> tuple[float, float]:
    """``(SETTLE_COORDINATE, SETTLE_VISIBILITY)`` of ``band`` for float64, scaled to float32's
    precision (``2**29`` times each) for float32."""
    if dtype == torch.float32:
        return SETTLE_COORDINATE * 2.0**29, SETTLE_VISIBILITY * 2.0**29
    return SETTLE_COORDINATE, SETTLE_VISIBILITY


@dataclass(frozen=True)
class TorchRangeView:
    """``core.RangeView`` with tensor fields (same names, shapes and meaning): ``ranges`` and
    ``visible`` ``(B, n, n)``, ``n_neighbors`` (int64), ``farthest`` and ``radius`` ``(B, n)``
    (the per-agent fields may be transposed views of batch-last tensors: not contiguous)."""

    ranges: torch.Tensor
    visible: torch.Tensor
    n_neighbors: torch.Tensor
    farthest: torch.Tensor
    radius: torch.Tensor

    def numpy(self) -> RangeView:
        """The same view as a ``core.RangeView`` of numpy arrays (copied to the CPU)."""
        return RangeView(*(getattr(self, f.name).cpu().numpy() for f in fields(self)))


def sqrt(t: torch.Tensor) -> torch.Tensor:
    """The correctly rounded square root of ``t`` (a new tensor): numpy's on the CPU, where
    torch's vectorised float64 and float32 ``sqrt`` are not correctly rounded (on AVX2, about 1 in
    70 float64 results is an ulp off); torch's elsewhere (CUDA's ``sqrt`` is IEEE)."""
    if t.device.type == "cpu":
        return torch.from_numpy(np.sqrt(t.detach().numpy()))
    return t.sqrt()


@dataclass(frozen=True)
class Pairs:
    """The pairs ``i < j`` of ``n`` agents in ``dim`` dimensions, in the kernels' order
    (``P = n (n - 1) / 2`` of them): ``first`` and ``second`` ``(P,)``; ``ends`` ``(2 dim P,)``
    indexes the rows of ``(n dim, B)`` coordinates (row ``i dim + k``: agent ``i``'s axis ``k``),
    first every pair's ``i`` (axis after axis), then every pair's ``j``; and ``incident``
    ``(n (n - 1),)``, agent after agent the indices of its ``n - 1`` pairs."""

    n: int
    dim: int
    first: torch.Tensor
    second: torch.Tensor
    ends: torch.Tensor
    incident: torch.Tensor

    def per_agent(self, values: torch.Tensor) -> torch.Tensor:
        """``(n, n - 1, B)``: each agent's values of pair values ``(P, B)``."""
        return values.index_select(0, self.incident).view(self.n, self.n - 1, values.shape[1])


_PAIRS: dict[tuple[int, int, torch.device], Pairs] = {}


def pairs(n: int, dim: int, device: torch.device) -> Pairs:
    """The ``Pairs`` of ``n`` agents in ``dim`` dimensions on ``device`` (built once)."""
    key = (n, dim, device)
    if key not in _PAIRS:
        first, second = np.triu_indices(n, 1)
        axes = np.arange(dim)[:, None]
        ends = np.concatenate([(first * dim + axes).ravel(), (second * dim + axes).ravel()])
        index = np.zeros((n, n), dtype=np.int64)
        index[first, second] = index[second, first] = np.arange(first.size)
        incident = index[~np.eye(n, dtype=bool)]  # row after row: agent i's n - 1 pairs
        arrays = (first, second, ends, incident)
        _PAIRS[key] = Pairs(n, dim, *(torch.as_tensor(a, device=device) for a in arrays))
    return _PAIRS[key]


def coordinate_rows(pos: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """``(n, dim, B)``: positions ``(B, n, dim)`` batch last, one contiguous row of the batch per
    agent and axis (so that every elementwise operation below runs along the batch); into
    ``out`` when given."""
    batch, n, dim = pos.shape
    flat = pos.reshape(batch, n * dim).T  # a 2-D transpose: the fast copy
    if out is None:
        return flat.contiguous().view(n, dim, batch)
    return out.view(n * dim, batch).copy_(flat).view(n, dim, batch)


def positions_of(c: torch.Tensor) -> torch.Tensor:
    """Positions ``(B, n, dim)`` of coordinate rows ``(n, dim, B)`` (a new tensor)."""
    n, dim, batch = c.shape
    return c.reshape(n * dim, batch).T.contiguous().view(batch, n, dim)


_WORK = threading.local()


def scratch(like: torch.Tensor, name: str, shape: tuple[int, ...]) -> torch.Tensor:
    """A scratch tensor ``name`` of ``shape`` in ``like``'s dtype and device, kept per thread and
    reused from round to round: fresh multi-megabyte temporaries cost page faults on the CPU
    (thousands a round, the better part of its time). Never handed out: what a function returns
    is its own."""
    cache = getattr(_WORK, "cache", None)
    if cache is None or len(cache) > 64:
        cache = _WORK.cache = {}
    key = (name, shape, like.dtype, like.device)
    if key not in cache:
        cache[key] = torch.empty(shape, dtype=like.dtype, device=like.device)
    return cache[key]


def clear_scratch() -> None:
    """Free this thread's scratch tensors (``scratch``)."""
    _WORK.cache = {}


def pair_sq(c: torch.Tensor, p: Pairs, out: torch.Tensor | None = None) -> torch.Tensor:
    """Squared ranges ``(P, B)`` of the pairs ``p`` from coordinate rows ``c`` ``(n, dim, B)``:
    ``dx * dx + dy * dy (+ dz * dz)`` with ``dx = x_i - x_j``, summed in coordinate order
    (``geometry._row``, the same bits); into ``out`` when given."""
    batch = c.shape[2]
    g = scratch(c, "ends", (p.ends.numel(), batch))
    torch.index_select(c.reshape(-1, batch), 0, p.ends, out=g)
    g = g.view(2, p.dim, -1, batch)
    d = torch.sub(g[0], g[1], out=g[0])  # (dim, P, B)
    d.mul_(d)
    s = torch.add(d[0], d[1], out=torch.empty_like(d[0]) if out is None else out)
    if p.dim == 3:
        s.add_(d[2])
    return s


def visible(sq: torch.Tensor, vis_sq: float, out: torch.Tensor | None = None) -> torch.Tensor:
    """``sq <= vis_sq`` as 1.0 and 0.0 in ``sq``'s dtype (a float mask: a product with it is
    exact and faster than a bool ``where`` on the CPU); into ``out`` when given."""
    return torch.le(sq, vis_sq, out=torch.empty_like(sq) if out is None else out)


def sq_matrix(values: torch.Tensor, p: Pairs, out: torch.Tensor | None = None) -> torch.Tensor:
    """The symmetric ``(B, n, n)`` matrix, zero on the diagonal, of pair values ``(P, B)``; into
    ``out`` when given (every entry written: its diagonal set to zero)."""
    if out is None:
        out = values.new_zeros((values.shape[1], p.n, p.n))
    else:
        out.diagonal(dim1=1, dim2=2).zero_()
    t = values.T
    out[:, p.first, p.second] = t
    out[:, p.second, p.first] = t
    return out


def pairwise_sq_ranges(pos: Array) -> torch.Tensor:
    """Squared ranges of every pair, ``(B, n, n)``, zero on the diagonal: bit for bit
    ``kernels.geometry.pairwise_sq_ranges`` (in float64).

    Args:
        pos: positions ``(B, n, dim)``, a tensor (any device) or an array.

    Returns:
        The squared ranges, on ``pos``'s device, in its dtype.
    """
    t = as_tensor(pos)
    p = pairs(t.shape[1], t.shape[2], t.device)
    return sq_matrix(pair_sq(coordinate_rows(t), p), p)


def farthest_sq(sq: torch.Tensor, see: torch.Tensor, p: Pairs) -> torch.Tensor:
    """``(n, B)``: each agent's largest visible squared range of pair values ``sq`` and their
    ``visible`` ``see`` ``(P, B)``; 0 where it has no neighbour (the kernels' -1 there gives the
    same ``d_max``, 0)."""
    product = torch.mul(sq, see, out=scratch(sq, "product", tuple(sq.shape)))
    per_agent = scratch(sq, "per_agent", (p.incident.numel(), sq.shape[1]))
    torch.index_select(product, 0, p.incident, out=per_agent)
    return per_agent.view(p.n, p.n - 1, -1).amax(dim=1)


def radius_from_sq(
    far_sq: torch.Tensor, visibility: float, margin: float, boundary_range: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """``shield._radius`` elementwise on ``far_sq >= +0`` (``farthest_sq``'s): ``(far, r)`` with
    ``far = sqrt(far_sq)`` and ``r = (V - far) * 0.5 - margin * V``, exactly 0 where ``far >=
    boundary_range`` (locked)."""
    far = sqrt(far_sq)
    r = (visibility - far).mul_(0.5).sub_(margin * visibility)
    # r * 1.0 + 0.0 is r, r * 0.0 + 0.0 is +0.0 (also for a negative r): a float mask's
    # arithmetic, exact and about twice as fast on the CPU as masked_fill_ on a bool one.
    free = torch.lt(far, boundary_range, out=torch.empty_like(far))
    return far, r.mul_(free).add_(0.0)


def certified_radius(
    far_sq: Array, visibility: float, margin: float, boundary_range: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Farthest range and certified radius from the squared farthest ranges
    (``kernels.shield.certified_radius``, the same bits in float64).

    Args:
        far_sq: ``(B, n)`` squared ranges of each agent's farthest visible neighbour (-1 or 0
            where it has none).
        visibility: ``V``.
        margin: the band's margin.
        boundary_range: the band's boundary range (``ToleranceBand.boundary_range``).

    Returns:
        ``(far, radius)``, both ``(B, n)``.

    Raises:
        ValueError: float32 under a margin for which it is not exact (``check_dtype``).
    """
    t = as_tensor(far_sq)
    check_dtype(t.dtype, visibility, float32_sq_threshold(visibility), margin)
    positive = torch.where(t > 0.0, t, 0.0)  # the kernel's far = 0 where far_sq <= 0
    return radius_from_sq(positive, visibility, margin, boundary_range)


def view_of_pairs(
    sq: torch.Tensor,
    see: torch.Tensor,
    p: Pairs,
    far: torch.Tensor,
    radius: torch.Tensor,
    out: RangeView | TorchRangeView | None = None,
) -> TorchRangeView:
    """The ``TorchRangeView`` of pair values ``sq`` and ``see`` ``(P, B)`` (``visible``) whose
    ``d_max`` and certified radius are ``far`` and ``radius`` ``(n, B)``.

    With ``out`` the view is written into its buffers and the returned tensors share their
    memory (no fresh ``(B, n, n)`` matrices: their page faults are much of a round's time on
    the CPU). ``out`` is a ``TorchRangeView`` of contiguous tensors on ``sq``'s device (ranges,
    ``farthest`` and ``radius`` in its dtype, bool ``visible``, int64 ``n_neighbors``: what
    ``empty_view`` makes), or a ``core.RangeView`` of C-contiguous numpy arrays for float64 pair
    values on the CPU."""
    if isinstance(out, RangeView):
        if sq.device.type != "cpu" or sq.dtype != torch.float64:
            raise ValueError("view_of_pairs(out=RangeView) takes float64 pair values on the CPU")
        out = TorchRangeView(*(torch.from_numpy(getattr(out, f.name)) for f in fields(out)))
    if out is not None:
        sq_matrix(sqrt(sq), p, out.ranges)
        sq_matrix(see > 0.0, p, out.visible)
        out.n_neighbors.copy_(p.per_agent(see).sum(dim=1).T)
        out.farthest.copy_(far.T)
        out.radius.copy_(radius.T)
        return out
    return TorchRangeView(
        ranges=sq_matrix(sqrt(sq), p),
        visible=sq_matrix(see, p) > 0.0,
        n_neighbors=p.per_agent(see).sum(dim=1).T.to(torch.int64),
        farthest=far.T,
        radius=radius.T,
    )


def empty_view(batch: int, n: int, dtype: torch.dtype, device: torch.device) -> TorchRangeView:
    """Buffers of a ``TorchRangeView`` of ``batch`` swarms of ``n`` agents, for ``view_of_pairs``'s
    ``out`` (uninitialised)."""

    def new(shape: tuple[int, ...], kind: torch.dtype = dtype) -> torch.Tensor:
        return torch.empty(shape, dtype=kind, device=device)

    return TorchRangeView(
        ranges=new((batch, n, n)),
        visible=new((batch, n, n), torch.bool),
        n_neighbors=new((batch, n), torch.int64),
        farthest=new((batch, n)),
        radius=new((batch, n)),
    )


def range_view(
    pos: Array,
    vis_sq: float,
    visibility: float,
    margin: float,
    boundary_range: float,
    out: RangeView | None = None,
) -> TorchRangeView:
    """Ranges, visibility graph, neighbour counts, ``d_max`` and certified radius of every swarm
    (``kernels.shield.range_view``, the same arguments; the same bits in float64).

    Args:
        pos: positions ``(B, n, dim)``, a float64 (or, under ``check_dtype``'s rule, float32)
            tensor on any device, or an array.
        vis_sq: the squared-range threshold (``shield_args``).
        visibility: ``V``.
        margin: the band's margin.
        boundary_range: the band's boundary range.
        out: a numpy ``core.RangeView`` to write the view into (``view_of_pairs``: float64 on
            the CPU only); None: new tensors.

    Returns:
        A ``TorchRangeView`` on ``pos``'s device (with ``out``, sharing its arrays).

    Raises:
        ValueError: float32 under a band for which it is not exact.
    """
    t = as_tensor(pos)
    check_dtype(t.dtype, visibility, vis_sq, margin)
    p = pairs(t.shape[1], t.shape[2], t.device)
    sq = pair_sq(coordinate_rows(t), p)
    see = visible(sq, vis_sq)
    far, radius = radius_from_sq(farthest_sq(sq, see, p), visibility, margin, boundary_range)
    return view_of_pairs(sq, see, p, far, radius, out)
