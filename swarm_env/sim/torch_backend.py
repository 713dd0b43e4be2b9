"""The torch side of ``backend.TorchBackend``, the all-pairs view backend on torch tensors on any
torch device: ``TorchRounds``, its view and rounds.

What an engine holds stays as it is: numpy positions, a ``core.RangeView`` and a
``core.StepResult`` of numpy buffers. Each method converts at its boundary: the positions and
requests go to the device as tensors (without a copy on the CPU), the rounds of ``torch_round``
and the view of ``torch_view`` run there, and their outputs are copied back into the engine's
buffers in place, so the engine never asks which backend it holds. In float64 every output
equals ``DenseBackend``'s bit for bit (``torch_view`` says why), so an environment on this
backend replays the numba one exactly.

What stays on the host: a reset's statistics (``start_stats``, the numba connectivity kernel on
the starts), the held view between rounds, and the range noise of the noisy modes (the engine's
``dynamics.Dynamics.measure``, on the view this backend returns). No tensor is kept between
calls: the engine's arrays may change between rounds (a reset writes into them), so each round
reads them anew.

float32. ``dtype=torch.float32`` runs the rounds in float32 under ``torch_view``'s rule: the
band's margin must be at least ``torch_view.FLOAT32_MARGIN_FLOOR`` (``torch_view.FLOAT32_BAND``
is one such band), else a ValueError at construction. The positions must then be float32
numbers (held in float64 arrays): a round refuses others (ValueError), since rounding them to
float32 would move the agents outside the shield. Not an environment option: the engine's
starts are float64 draws.

Imported only when chosen (``backend.TorchBackend``, ``backend.choose_backend(...,
backend="torch")``): ``import swarm_env`` imports no torch.
"""

from __future__ import annotations

import numpy as np
import torch

from swarm_env import memory
from swarm_env.sim import torch_round, torch_view
from swarm_env.sim.band import ToleranceBand
from swarm_env.sim.core import RangeView, StepResult

__all__ = ["TorchRounds", "device_bytes"]


def device_bytes(device: torch.device) -> int:
    """Bytes a new allocation on ``device`` can get now: the free memory of a CUDA device, the
    host's available memory (``memory.available_bytes``) for the CPU and other devices."""
    if device.type == "cuda":
        free, _ = torch.cuda.mem_get_info(device)
        return int(free)
    return memory.available_bytes()


def _copy(dst: np.ndarray, src: torch.Tensor) -> None:
    """``src`` into the numpy buffer ``dst`` in place (through the host when on a device)."""
    np.copyto(dst, src.detach().cpu().numpy(), casting="unsafe")


def _range_view(view: torch_view.TorchRangeView, out: RangeView | None = None) -> RangeView:
    """The numpy ``RangeView`` of ``view``: into ``out``'s buffers when given, else new
    C-contiguous arrays."""
    if out is None:
        return RangeView(
            ranges=np.ascontiguousarray(view.ranges.cpu().numpy(), dtype=np.float64),
            visible=np.ascontiguousarray(view.visible.cpu().numpy()),
            n_neighbors=np.ascontiguousarray(view.n_neighbors.cpu().numpy()),
            farthest=np.ascontiguousarray(view.farthest.cpu().numpy(), dtype=np.float64),
            radius=np.ascontiguousarray(view.radius.cpu().numpy(), dtype=np.float64),
        )
    for name in ("ranges", "visible", "n_neighbors", "farthest", "radius"):
        _copy(getattr(out, name), getattr(view, name))
    return out


class TorchRounds:
    """The torch side of ``backend.TorchBackend``: its view and rounds on ``device``, the
    engine's numpy arrays converted at the boundary (module docstring).

    Args:
        visibility: ``V``.
        band: the tolerance band.
        device: a torch device or its name (``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...).
        dtype: ``torch.float64`` (the numba kernels' bits) or ``torch.float32`` (only with a
            band whose margin is at least ``torch_view.FLOAT32_MARGIN_FLOOR``).

    Raises:
        ValueError: a device torch does not know or cannot reach; another dtype; float32 with a
            band under which the shield is not exact in float32 (naming the band to use).
    """

    def __init__(
        self,
        visibility: float,
        band: ToleranceBand,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float64,
    ):
        try:
            self.device = torch.device(device)
            torch.empty(0, device=self.device)
        except (RuntimeError, AssertionError, ValueError, TypeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise ValueError(f"device {str(device)!r} cannot be used by torch: {first}") from None
        if dtype not in (torch.float64, torch.float32):
            raise ValueError(f"dtype must be torch.float64 or torch.float32, got {dtype}")
        self.dtype, self.visibility = dtype, visibility
        try:
            self._shield_args = torch_view.shield_args(visibility, band, dtype)
        except ValueError as err:
            raise ValueError(
                f"the torch backend in float32 needs a band margin >= "
                f"{torch_view.FLOAT32_MARGIN_FLOOR:.4g} (e.g. band_margin="
                f"{torch_view.FLOAT32_BAND.margin}, band_lock={torch_view.FLOAT32_BAND.lock}): "
                f"{err}"
            ) from None
        self._like = torch.empty(0, dtype=dtype, device=self.device)

    def free_bytes(self) -> int:
        """Bytes a new allocation on the device can get now (``device_bytes``)."""
        return device_bytes(self.device)

    def _tensor(self, positions: np.ndarray) -> torch.Tensor:
        """``positions`` on the device in the backend's dtype; in float32, ValueError unless
        every coordinate is a float32 number (rounding would move agents outside the shield)."""
        if self.dtype == torch.float32 and not np.array_equal(
            positions, positions.astype(np.float32).astype(np.float64)
        ):
            raise ValueError(
                "a float32 torch round needs positions that are float32 numbers; rounding them "
                "would move the agents outside the shield"
            )
        return torch_view.as_tensor(positions, like=self._like)

    def _requests(self, req: np.ndarray) -> torch.Tensor:
        """Requests on the device in the backend's dtype (rounded in float32: any request is
        shielded, so a rounded one is only another request)."""
        return torch_view.as_tensor(req, like=self._like)

    def _moving(self, moving: np.ndarray) -> torch.Tensor | None:
        return None if moving.shape[0] == 0 else torch.as_tensor(moving, device=self.device)

    def view(self, positions):
        """What the agents of ``positions`` sense: ``torch_view.range_view``, as a numpy
        ``RangeView`` (new C-contiguous arrays)."""
        vis, vis_sq, margin, boundary = self._shield_args
        return _range_view(
            torch_view.range_view(self._tensor(positions), vis_sq, vis, margin, boundary)
        )

    def shielded_round(self, view, positions, req, active, moving, observe, out, diameter):
        """``backend.DenseBackend.shielded_round`` on the device:
        ``torch_round.observed_shielded_step`` (the view and the diameter written into ``view``
        and ``diameter``) with ``observe``,
        else ``torch_round.shielded_step`` with the held ``view.farthest``; the outputs copied
        into ``out``."""
        pos, r = self._tensor(positions), self._requests(req)
        if observe:
            # On the CPU in float64 the round writes the view into the held arrays themselves.
            into = view if self._writes_into(view) else None
            res, new, widest = torch_round.observed_shielded_step(
                pos, r, self._moving(moving), *self._shield_args, view_out=into
            )
            if into is None:
                _range_view(new, view)
            _copy(diameter, widest)
            if self.visibility != 1.0:  # dividing by 1.0 is exact: skip it
                diameter /= self.visibility
        else:
            held = torch.as_tensor(view.farthest, device=self.device).to(self.dtype)
            res = torch_round.shielded_step(
                pos,
                r,
                torch.as_tensor(active, device=self.device),
                self._moving(moving),
                *self._shield_args,
                farthest_next=held,
            )
        self._store_result(res, out)
        return view

    def _writes_into(self, view: RangeView) -> bool:
        """A round can write its view into ``view``'s arrays in place: float64 on the CPU, and
        arrays of the dtypes ``core.RangeView`` holds, C-contiguous and writable."""
        if self.device.type != "cpu" or self.dtype != torch.float64:
            return False
        dtypes = (np.float64, np.bool_, np.int64, np.float64, np.float64)
        arrays = (view.ranges, view.visible, view.n_neighbors, view.farthest, view.radius)
        return all(
            a.dtype == d and a.flags.c_contiguous and a.flags.writeable
            for a, d in zip(arrays, dtypes, strict=True)
        )

    def _store_result(self, res: torch_round.TorchStepResult, out: StepResult) -> None:
        for name in (
            "positions",
            "radius",
            "farthest",
            "farthest_next",
            "edges_lost",
            "edges_gained",
            "reverted",
            "absorbing",
        ):
            _copy(getattr(out, name), getattr(res, name))

    def free_round(self, view, positions, req, out: StepResult, agent_losses, diameter) -> None:
        """``backend.DenseBackend.free_round`` on the device: ``torch_round.free_step`` by
        ``out.radius``, then ``torch_view.range_view`` of the new positions into ``view`` and
        their widest range over V into ``diameter`` (range noise is the caller's to add)."""
        pos, r = self._tensor(positions), self._requests(req)
        radius = torch.as_tensor(out.radius, device=self.device).to(self.dtype)
        vis, vis_sq, margin, boundary = self._shield_args
        new, lost, gained, by_agent = torch_round.free_step(pos, r, radius, vis_sq)
        _copy(out.positions, new)
        _copy(out.edges_lost, lost)
        _copy(out.edges_gained, gained)
        _copy(agent_losses, by_agent)
        out.reverted.fill(0)
        into = view if self._writes_into(view) else None
        measured = torch_view.range_view(new, vis_sq, vis, margin, boundary, into)
        if into is None:
            _range_view(measured, view)
        np.divide(view.ranges.max(axis=(1, 2)), self.visibility, out=diameter)
