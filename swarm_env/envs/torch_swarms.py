"""``TorchSwarms``: ``B`` swarms whose state stays on a torch device between rounds.

The engine (``swarm_env.engine``) holds its state in numpy on the host; with the torch backend
its rounds run on the device, but the positions and requests cross to it and back every round.
``TorchSwarms`` keeps the positions, body frames, history, reward measure and counters as tensors
on the device and runs a round there end to end: the actions decoded (``task.torch_task``), the
shielded round and the view of the new positions (``sim.torch_round``, into held buffers), the
frames, the reward and the ends. Nothing crosses to the host in a round but the few booleans its
checks and the exact no-loss check read. Resets draw the starts on the host, from the swarms'
own generators (a ``SwarmBatch`` on the numba kernels, never stepped), and move them: swarm
``k`` seeded ``s`` starts where ``parallel_env(**options).reset(seed=s)`` starts, and in float64
every round after that equals the numpy engine's bit for bit (positions, observations, rewards,
ends; ``tests/swarm_env/envs/test_torch_swarms.py``).

What it covers (``resident_gaps``): the paper's dynamics (exact ranges, synchronous rounds, the
shield on) in 2-D and 3-D, every swarm size on all pairs, the ``vector``, ``angle`` and
``discrete`` actions with or without body frames, the ``sorted`` and ``histogram`` encodings
with any history, and the ``diameter`` and ``local`` rewards (no ``loss_penalty``: the options
refuse one under the exact shield). Range noise, asynchronous activation, the unshielded mode,
the ``tree_stretch`` reward and registered components stay on the host engine
(``swarm_env.envs.torchrl`` says so in one line and steps that one).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from swarm_env import checks
from swarm_env.envs.batch import SwarmBatch
from swarm_env.options import EnvOptions
from swarm_env.sim import torch_round, torch_view
from swarm_env.sim.core import coordinate_limit
from swarm_env.task import torch_task

__all__ = ["TorchSwarms", "resident_gaps"]


def resident_gaps(options: EnvOptions) -> list[str]:
    """What of ``options`` ``TorchSwarms`` does not cover, one short phrase each (empty: all)."""
    out = []
    if not options.dynamics.ideal:
        out.append("range noise, asynchronous activation or the unshielded mode")
    return out + torch_task.gaps(options)


class TorchSwarms:
    """``num_swarms`` swarms of the environment stepped on ``device``, their state kept there.

    Attributes:
        options: the ``EnvOptions`` (``backend`` and ``device`` as given).
        device: the torch device of every tensor.
        num_swarms, n_agents: the batch and the swarm size.
        observation_space, action_space: one agent's, as ``parallel_env``'s.
        positions: ``(B, n, dim)`` float64 world units (replaced each round: read, not kept).
        cycle: ``(B,)`` int64 rounds since each swarm's reset.
        host: the ``SwarmBatch`` that draws the starts (its state is that of the last reset).
    """

    def __init__(self, num_swarms: int, device: Any = "cpu", **options: Any):
        """Build the swarms (not yet reset).

        Args:
            num_swarms: the swarms, >= 1.
            device: a torch device or its name.
            **options: the options of ``swarm_env.parallel_env`` (``backend`` and ``device``
                among them are ignored here: the rounds run on ``device`` in torch).

        Raises:
            ValueError: a bad option, or one ``resident_gaps`` names.
            TypeError: a keyword that is not an option.
        """
        num_swarms = checks.integer("num_swarms", num_swarms, 1)
        self.device = torch.device(device)
        self.options = EnvOptions.from_kwargs(**options)
        missing = resident_gaps(self.options)
        if missing:
            raise ValueError(f"the device-resident swarms do not cover {', '.join(missing)}")
        host = {**options, "backend": "numba", "device": "cpu"}
        self.host = SwarmBatch(num_swarms, **host)
        engine = self.host.engine
        o = self.options
        self.num_swarms, self.n_agents, self.dim = num_swarms, o.n_agents, o.dim
        self.observation_space: spaces.Box = self.host.observation_space
        self.action_space: spaces.Space = self.host.action_space
        self._action, self._encoding, self._reward = engine.action, engine.encoding, engine.reward
        self._vis = o.visibility
        self._args = torch_view.shield_args(o.visibility, o.band, torch.float64)
        self._limit = coordinate_limit(o.visibility)
        b, n, d = num_swarms, o.n_agents, o.dim
        dev = self.device
        self.positions = torch.zeros((b, n, d), dtype=torch.float64, device=dev)
        self._frames = (
            None if o.compass else torch.zeros((b, n, d, d), dtype=torch.float64, device=dev)
        )
        self.cycle = torch.zeros(b, dtype=torch.int64, device=dev)
        self._beyond = torch.zeros(b, dtype=torch.bool, device=dev)
        shape = (b, n) if engine.reward.per_agent else (b,)
        self._measure = torch.zeros(shape, dtype=torch.float64, device=dev)
        frame = engine.encoding.frame_size
        self._history = torch_task.TorchHistory.empty(b, n, frame, o.history, d, dev)
        self._view = torch_view.empty_view(b, n, torch.float64, dev)
        self._started = False

    @property
    def max_cycles(self) -> int:
        """The rounds after which an episode is truncated (settable, as on the engine)."""
        return self.host.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.host.max_cycles = value

    def seed(self, seeds: list[int | None]) -> None:
        """One seed per swarm (None: fresh entropy), taking effect at its next reset."""
        self.host.seed(seeds)

    def reset_swarms(self, swarms: torch.Tensor | np.ndarray | None = None) -> torch.Tensor:
        """New episodes for ``swarms`` (a bool mask ``(B,)``; None: all); the others keep theirs.

        Returns:
            The observations of the whole batch, ``(B, n, obs_size)`` float32 on the device.
        """
        if swarms is None:
            idx = np.arange(self.num_swarms)
        else:
            mask = torch.as_tensor(swarms).reshape(-1).to("cpu", torch.bool).numpy()
            if mask.shape != (self.num_swarms,):
                raise ValueError(f"swarms must be a mask of shape ({self.num_swarms},)")
            idx = np.flatnonzero(mask)
        if idx.size == 0:
            return self._history.observations()
        self.host.reset_swarms(idx)
        state, dev = self.host.swarms, self.device
        rows = torch.as_tensor(idx, device=dev)
        starts = torch.as_tensor(state.positions[idx], device=dev)
        self.positions[rows] = starts
        if self._frames is not None:
            self._frames[rows] = torch.as_tensor(state.frames[idx], device=dev)
        self.cycle[rows] = 0
        self._beyond[rows] = False
        self._measure[rows] = torch.as_tensor(state.measure[idx], device=dev)
        vis, vis_sq, margin, boundary = self._args
        view = torch_view.range_view(starts, vis_sq, vis, margin, boundary)
        self._started = True
        return self._history.reset(torch_task.encode(self._encoding, view, vis), rows)

    def step(
        self, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One round of every swarm from actions ``(B, n, ...)`` on the device (one row per
        agent); no auto-reset.

        Returns:
            ``(observations, rewards, terminated, truncated)``: ``(B, n, obs_size)`` float32,
            float64 ``(B,)`` (a swarm-wide reward) or ``(B, n)`` (``local``), ``(B,)`` bool
            each: absorbed, and cut at ``max_cycles`` or past the coordinate bound.

        Raises:
            RuntimeError: before the first reset.
            ValueError: a bad action (nothing moves), or a swarm that passed the coordinate
                bound and was not reset.
        """
        if not self._started:
            raise RuntimeError("reset the swarms first")
        b, n, d = self.num_swarms, self.n_agents, self.dim
        actions = torch.as_tensor(actions, device=self.device)
        if actions.shape[:2] != (b, n):
            raise ValueError(f"actions must have shape ({b}, {n}, ...), got {tuple(actions.shape)}")
        flat = actions.reshape(b * n, *actions.shape[2:])
        body = torch_task.decode(self._action, flat, n).reshape(b, n, d)
        if bool(self._beyond.any()):
            raise ValueError(
                "a swarm passed the coordinate bound in the last round (its episode was "
                "truncated): reset it before stepping on"
            )
        world = body if self._frames is None else torch_task.to_world(self._frames, body)
        vis, vis_sq, margin, boundary = self._args
        out, view, diameter = torch_round.observed_shielded_step(
            self.positions, world, None, vis, vis_sq, margin, boundary, view_out=self._view
        )
        self.positions = out.positions
        self.cycle += 1
        self._beyond = self.positions.abs().amax(dim=(1, 2)) > self._limit
        measure = torch_task.measure(self._reward, view, diameter, vis)
        rewards = measure - self._measure
        self._measure = measure
        obs = self._history.push(torch_task.encode(self._encoding, view, vis), body)
        truncated = (self.cycle >= self.max_cycles) | self._beyond
        return obs, rewards, out.absorbing, truncated

    def state(self) -> torch.Tensor:
        """``(B, n * dim)`` float32: positions relative to each centroid in units of V (the
        engine's ``global_state``: privileged, for centralised critics)."""
        pos = self.positions
        total = pos[:, 0]
        for i in range(1, self.n_agents):  # summed agent after agent, as numpy's mean does
            total = total + pos[:, i]
        rel = (pos - (total / self.n_agents)[:, None]) / self._vis
        return rel.to(torch.float32).reshape(self.num_swarms, -1)
