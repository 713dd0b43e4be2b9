"""The episode's built-in components on torch tensors, for the engine whose state stays on a
torch device (``swarm_env.envs.torch_swarms``): the decoding of the ``vector``, ``angle`` and
``discrete`` actions, the body frames' rotation, the ``sorted`` and ``histogram`` frames, the
history of frames and requests, and the ``diameter`` and ``local`` rewards.

Each is the numpy component's rule written as batched tensor operations, in the same order of
operations, so that in float64 on the CPU every output equals the numpy engine's bit for bit
(``tests/swarm_env/envs/test_torch_swarms.py`` holds them to it). The one rule without the same
operations on a GPU is the ``angle`` action's cosine and sine: on the CPU they are numpy's (as
``torch_view.sqrt`` takes numpy's square root), on CUDA the device's, within a few ulps of them;
a request is any finite vector to the shield, so this moves no agent outside it.

``gaps(options)`` says which options these cover: a component not listed here (a registered
one, or ``tree_stretch``) leaves the engine on the host. Imported only on request:
``import swarm_env`` imports no torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from swarm_env.sim import torch_view
from swarm_env.sim.kernels.frames import SENTINEL
from swarm_env.sim.torch_view import TorchRangeView
from swarm_env.task.actions import _TAME_SQ, AngleAction, DiscreteAction, VectorAction
from swarm_env.task.observations import RangeHistogram, SortedRanges
from swarm_env.task.rewards import Diameter, LocalSpread

__all__ = [
    "TorchHistory",
    "decode",
    "encode",
    "measure",
    "gaps",
    "to_world",
    "unit_requests",
]

_ACTIONS = (VectorAction, AngleAction, DiscreteAction)
_ENCODINGS = (SortedRanges, RangeHistogram)


def gaps(options: Any) -> list[str]:
    """What of ``options`` (an ``EnvOptions``) the components here do not cover, one short
    phrase each; empty when every component has its torch form. Exact types only: a subclass
    may change the rule."""
    c = options.components
    out = []
    if type(c.action) not in _ACTIONS:
        out.append(f"the action type {options.action_type!r}")
    if type(c.encoding) not in _ENCODINGS:
        out.append(f"the observation encoding {options.obs_mode!r}")
    if type(c.reward) not in (Diameter, LocalSpread):
        out.append(f"the reward {options.reward!r}")
    return out  # no penalty: the options refuse loss_penalty under the exact shield


def _elementwise(fn: Any, t: torch.Tensor) -> torch.Tensor:
    """``fn`` (a numpy ufunc) of ``t`` through numpy on the CPU (its bits), torch's elsewhere:
    ``torch_view.sqrt``'s rule, for the angle action's cosine and sine."""
    if t.device.type == "cpu":
        return torch.from_numpy(fn(t.numpy()))
    return getattr(torch, fn.__name__)(t)


def _name(row: int, n: int) -> str:
    return f"swarm {row // n}'s agent {row % n}"


def _shorten_huge(req: torch.Tensor) -> torch.Tensor:
    """``actions.shorten_huge`` of finite rows ``(m, dim)``: a row whose squared norm overflows
    is divided by its largest ``|component|``."""
    sq = req[:, 0] * req[:, 0]
    for k in range(1, req.shape[1]):
        sq = sq + req[:, k] * req[:, k]  # the kernel's order: x, then y, then z
    over = (sq == math.inf)[:, None]
    return torch.where(over, req / req.abs().amax(dim=1, keepdim=True), req)


def decode(action: Any, actions: torch.Tensor, n: int) -> torch.Tensor:
    """Body-frame requests ``(m, dim)`` float64 of ``m`` actions of the built-in type
    ``action`` (``VectorAction``, ``AngleAction`` or ``DiscreteAction``): the numpy
    ``decode``'s values, bits and refusals (ValueError naming the row as swarm and agent, ``n``
    agents a swarm). Rows ``(m, width)``; discrete actions ``(m,)`` or ``(m, 1)``."""
    if isinstance(action, DiscreteAction):
        arr = actions.reshape(-1) if actions.dim() == 2 and actions.shape[1] == 1 else actions
        if arr.dim() != 1 or arr.dtype == torch.bool or arr.is_complex():
            raise ValueError(f"discrete actions must be integers of shape (m,), got {arr.shape}")
        if arr.is_floating_point():
            fits = arr.abs() <= action.n_directions + 1.0  # False for NaN
            index = torch.where(fits, arr, -1.0).to(torch.int64)
            bad = ~fits | (index != arr)
        else:
            index = arr.to(torch.int64)
            bad = torch.zeros_like(index, dtype=torch.bool)
        bad |= (index < 0) | (index > action.n_directions)
        if bool(bad.any()):
            row = int(bad.to(torch.uint8).argmax())
            raise ValueError(
                f"action of {_name(row, n)} must be an integer in [0, {action.n_directions}], "
                f"got {arr[row].item()}"
            )
        table = torch.as_tensor(action.table, dtype=torch.float64, device=actions.device)
        return table[index]
    width = 1 if isinstance(action, AngleAction) else action.dim
    if actions.dtype == torch.bool or actions.is_complex():
        raise ValueError(f"actions must be real numbers (not bool or complex), got {actions.dtype}")
    arr = actions.reshape(-1, width).to(torch.float64)
    calm = bool((arr * arr).sum() <= _TAME_SQ)  # False for a NaN, an infinity, a huge value
    if not calm:
        finite = arr.isfinite().all(dim=1)
        if not bool(finite.all()):
            row = int((~finite).to(torch.uint8).argmax())
            raise ValueError(f"action of {_name(row, n)} must be finite, got {arr[row].tolist()}")
    if isinstance(action, AngleAction):
        a = arr[:, 0]
        if not calm:  # |a| >= 2**53 is an even integer: heading 0
            a = torch.where(a.abs() < 2.0**53, a, 0.0)
        angle = a * math.pi
        return torch.stack([_elementwise(np.cos, angle), _elementwise(np.sin, angle)], dim=-1)
    return arr if calm else _shorten_huge(arr)


def _norm(rows: torch.Tensor) -> torch.Tensor:
    """``(..., 1)``: the length of each row ``(..., dim)``, its squares summed in order."""
    sq = rows[..., :1] * rows[..., :1]
    for k in range(1, rows.shape[-1]):
        sq = sq + rows[..., k : k + 1] * rows[..., k : k + 1]
    return torch_view.sqrt(sq)


def unit_requests(actions: torch.Tensor) -> torch.Tensor:
    """``actions.unit_requests``: rows scaled to unit length, zero rows stay zero."""
    norm = _norm(actions)
    return torch.where(norm > 0, actions / torch.where(norm > 0, norm, 1.0), 0.0)


def _rotate(frames: torch.Tensor, body: torch.Tensor) -> torch.Tensor:
    out = frames[..., :, 0] * body[..., 0, None]
    for k in range(1, body.shape[-1]):
        out = out + frames[..., :, k] * body[..., k, None]
    return out


def to_world(frames: torch.Tensor, body: torch.Tensor) -> torch.Tensor:
    """``actions.to_world``: body-frame vectors ``(..., dim)`` in world axes, ``frames (...,
    dim, dim) @ body`` summed over the body axes in order; a vector whose rotation would
    overflow is rotated at a quarter of its length (exact)."""
    out = _rotate(frames, body)
    bad = ~out.isfinite().all(dim=-1, keepdim=True)
    if bool(bad.any()):
        out = torch.where(bad, _rotate(frames, body * 0.25), out)
    return out


def _over(counts: torch.Tensor, denom: float) -> torch.Tensor:
    """``counts / denom`` as the kernels write it: divided in float64, stored in float32."""
    return (counts.to(torch.float64) / denom).to(torch.float32)


_NETWORK_UP_TO = 64  # neighbour slots up to which the sorting network beats torch's sort


def _network(n: int) -> list[tuple[int, int]]:
    """Batcher's odd-even merge sort of ``n`` values as compare-exchanges ``(a, b)``, ``a < b``,
    in order: that of the next power of two, those with an end past ``n`` dropped (as if the
    missing values were below every other, already in place)."""
    size = 1 << max(n - 1, 0).bit_length()
    out = []
    p = 1
    while p < size:
        k = p
        while k >= 1:
            for j in range(k % p, size - k, 2 * k):
                for i in range(min(k, size - j - k)):
                    lo, hi = i + j, i + j + k
                    if lo // (2 * p) == hi // (2 * p) and hi < n:
                        out.append((lo, hi))
            k //= 2
        p *= 2
    return out


def _sort_rows_descending(rows: torch.Tensor) -> torch.Tensor:
    """Each column of ``rows`` ``(k, m)`` sorted descending, in place: a sorting network of
    whole rows (maxima and minima of contiguous rows) for ``k <= _NETWORK_UP_TO``, several times
    faster than ``torch.sort`` over many short columns on the CPU; the same values either way (a
    sort's output is unique)."""
    k = rows.shape[0]
    if k > _NETWORK_UP_TO:
        return rows.copy_(rows.sort(dim=0, descending=True).values)
    spare = torch.empty_like(rows[0])
    for a, b in _network(k):
        hi, lo = rows[a], rows[b]
        torch.maximum(hi, lo, out=spare)
        torch.minimum(hi, lo, out=lo)
        hi.copy_(spare)
    return rows


def _sorted(view: TorchRangeView, visibility: float, slots: int, denom: float) -> torch.Tensor:
    """``kernels.frames._sorted_frames``: each agent's visible ranges / V in float32, descending,
    padded with ``SENTINEL`` (the largest ``slots`` kept), then the count over ``denom``.

    Laid out neighbour first, ``(n, B n)``: row ``j`` holds every agent's range to agent ``j``,
    so the sort compares whole contiguous rows. The ranges not visible become ``SENTINEL``
    (never a range, which is >= 0) by arithmetic on a float mask, exact: ``r * 1 + 0`` is ``r``,
    ``r * 0 + SENTINEL`` is ``SENTINEL``."""
    batch, n = view.n_neighbors.shape
    scaled = (view.ranges / visibility).to(torch.float32)  # divided in float64, then rounded
    rows = scaled.permute(2, 0, 1).reshape(n, batch * n)
    seen = view.visible.permute(2, 0, 1).reshape(n, batch * n).to(torch.float32)
    rows.mul_(seen)
    rows.add_(seen.sub_(1.0).mul_(-SENTINEL))
    kept = min(slots, n)
    top = _sort_rows_descending(rows)[:kept].view(kept, batch, n).permute(1, 2, 0)
    out = torch.full((batch, n, slots + 1), SENTINEL, dtype=torch.float32, device=top.device)
    out[:, :, :kept] = top
    out[:, :, slots] = _over(view.n_neighbors, denom)
    return out


def _histogram(view: TorchRangeView, visibility: float, bins: int, denom: float) -> torch.Tensor:
    """``kernels.frames._histogram_frames``: neighbours per range bin over ``denom``, the count
    over ``denom`` and ``d_max / V``."""
    batch, n = view.n_neighbors.shape
    # Every pair gets a bin (those not visible count 0); a range is finite and >= 0.
    index = (view.ranges / visibility * bins).to(torch.int64).clamp_(0, bins - 1)
    counts = torch.zeros((batch, n, bins), dtype=torch.int64, device=index.device)
    counts.scatter_add_(2, index, view.visible.to(torch.int64))
    out = torch.empty((batch, n, bins + 2), dtype=torch.float32, device=index.device)
    out[:, :, :bins] = _over(counts, denom)
    out[:, :, bins] = _over(view.n_neighbors, denom)
    out[:, :, bins + 1] = (view.farthest / visibility).to(torch.float32)
    return out


def encode(encoding: Any, view: TorchRangeView, visibility: float) -> torch.Tensor:
    """The frames ``(B, n, frame_size)`` float32 of the built-in ``encoding``
    (``SortedRanges`` or ``RangeHistogram``) of a float64 ``view``: its numpy ``frames``'s
    bits."""
    denom = view.n_neighbors.shape[1] - 1.0
    if isinstance(encoding, SortedRanges):
        return _sorted(view, visibility, encoding.max_neighbors, denom)
    return _histogram(view, visibility, encoding.bins, denom)


@dataclass
class TorchHistory:
    """``observations.History`` on tensors: each agent's current frame and, with ``k > 0``, its
    last ``k`` frames and its own last ``k`` body-frame requests, batch-first float32."""

    frame: torch.Tensor
    past_frames: torch.Tensor
    past_actions: torch.Tensor

    @classmethod
    def empty(cls, batch: int, n: int, frame_size: int, k: int, dim: int, device) -> TorchHistory:
        def zeros(*shape: int) -> torch.Tensor:
            return torch.zeros(shape, dtype=torch.float32, device=device)

        return cls(
            zeros(batch, n, frame_size), zeros(batch, n, k, frame_size), zeros(batch, n, k, dim)
        )

    def reset(self, frame: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """Start the history of swarms ``rows`` (indices) from their frames ``frame`` ``(len(rows),
        n, frame_size)``: the past as if each had stood still. Returns the whole batch's
        observations."""
        self.frame[rows] = frame
        if self.past_frames.shape[2]:
            self.past_frames[rows] = frame[:, :, None]
            self.past_actions[rows] = 0.0
        return self.observations()

    def push(self, frame: torch.Tensor, requests: torch.Tensor) -> torch.Tensor:
        """Record the body-frame requests ``(B, n, dim)`` float64 just made and the new frames;
        returns the observations."""
        if self.past_frames.shape[2]:
            self.past_frames = torch.cat([self.frame[:, :, None], self.past_frames[:, :, :-1]], 2)
            norm = _norm(requests)
            # The core projects requests longer than 1 onto the unit sphere; record what it used.
            used = (requests / torch.clamp(norm, min=1.0)).to(torch.float32)
            self.past_actions = torch.cat([used[:, :, None], self.past_actions[:, :, :-1]], 2)
        self.frame = frame
        return self.observations()

    def observations(self) -> torch.Tensor:
        """``[frame_t, frame_{t-1}, ..., frame_{t-k}, a_{t-1}, ..., a_{t-k}]`` ``(B, n, size)``."""
        if not self.past_frames.shape[2]:
            return self.frame.clone()
        b, n = self.frame.shape[:2]
        parts = [
            self.frame,
            self.past_frames.reshape(b, n, -1),
            self.past_actions.reshape(b, n, -1),
        ]
        return torch.cat(parts, dim=2)


_PAIRWISE_BLOCK = 128  # numpy's PW_BLOCKSIZE


def _numpy_sum(a: torch.Tensor) -> torch.Tensor:
    """The sum over the last axis of ``a`` as numpy sums a contiguous row (its pairwise sum,
    ``pairwise_sum`` in numpy's loops): sequential below 8 values, eight running sums combined
    as a tree up to 128, halves (multiples of 8) beyond; so the bits of ``ndarray.sum(axis=-1)``,
    whose order is fixed by numpy's source, not by the machine."""
    k = a.shape[-1]
    if k < 8:
        total = torch.zeros(a.shape[:-1], dtype=a.dtype, device=a.device)
        for i in range(k):
            total = total + a[..., i]
        return total
    if k <= _PAIRWISE_BLOCK:
        r = a[..., :8].clone()
        i = 8
        while i < k - k % 8:
            r += a[..., i : i + 8]
            i += 8
        left = (r[..., 0] + r[..., 1]) + (r[..., 2] + r[..., 3])
        total = left + ((r[..., 4] + r[..., 5]) + (r[..., 6] + r[..., 7]))
        for j in range(i, k):
            total = total + a[..., j]
        return total
    half = k // 2
    half -= half % 8
    return _numpy_sum(a[..., :half]) + _numpy_sum(a[..., half:])


def measure(reward: Any, view: TorchRangeView, diameter: torch.Tensor, visibility: float):
    """The quantity of the built-in ``reward`` (``Diameter``: ``(B,)``; ``LocalSpread``:
    ``(B, n)``) from the round's float64 ``view`` and ``diameter`` in world units: the numpy
    ``measure``'s bits."""
    if isinstance(reward, LocalSpread):
        sums = _numpy_sum(view.ranges * view.visible)  # RangeView.range_sums
        return sums / view.n_neighbors.clamp(min=1).to(sums.dtype) / visibility
    return diameter / visibility
