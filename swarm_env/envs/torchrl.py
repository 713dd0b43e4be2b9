"""The TorchRL env: ``num_envs`` swarms as one batched TorchRL ``EnvBase``, as VMAS's is.

``SwarmTorchRLEnv`` (and ``make_torchrl_env``, which ``swarm_env.make_torchrl_env`` names) steps
``num_envs`` swarms behind TorchRL's interface: on the default numba backend the numpy engine of
``swarm_env.envs.batch.SwarmBatch`` (what the SB3 vector env steps), on the torch backend
``swarm_env.envs.torch_swarms.TorchSwarms``, whose state stays on the device. The interface:
batch size ``[num_envs]``, one group ``"agent"`` of shape ``(num_envs, n_agents)`` holding
``("agent", "observation")``, ``("agent", "action")`` and ``("agent", "reward")``, and per swarm
``"state"`` (privileged) and ``done`` / ``terminated`` / ``truncated``. BenchMARL's task in
``examples/benchmarl_recipe.py`` is built on it.

It imports torch, TorchRL and TensorDict (the ``recipes`` extra, or the ``benchmarl`` one: it
runs on TorchRL 0.11 and 0.15 alike, using only ``EnvBase`` and the specs ``Composite``,
``Bounded``, ``Unbounded`` and ``Categorical``); ``import swarm_env`` imports none of them.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_env import checks
from swarm_env.envs.batch import SwarmBatch
from swarm_env.envs.torch_swarms import TorchSwarms, resident_gaps
from swarm_env.options import EnvOptions
from swarm_env.task import torch_task
from swarm_env.task.actions import unit_requests

__all__ = ["GROUP", "SwarmTorchRLEnv", "make_torchrl_env"]

GROUP = "agent"
"""The one group of agents (``agent_0`` ... ``agent_<n-1>``, as TorchRL's PettingZoo wrapper
and VMAS's env name them)."""


class SwarmTorchRLEnv(EnvBase):
    """``num_envs`` swarms of the environment as one batched TorchRL env.

    The tensordicts hold, for batch size ``[num_envs]`` (``B``) and ``n = n_agents``:

    - ``("agent", "observation")`` ``(B, n, obs_dim)`` float32: each agent's range-only
      observation, as ``parallel_env`` gives it (a ``Bounded`` spec, the observation space's
      bounds; ``Unbounded`` where those are infinite);
    - ``("agent", "action")``: ``(B, n, dim)`` float32 for ``action_type="vector"``,
      ``(B, n, 1)`` for ``"angle"`` (``Bounded`` in ``[-1, 1]``), ``(B, n)`` int64 for
      ``"discrete"`` (``Categorical`` of ``n_directions + 1``);
    - ``("agent", "reward")`` ``(B, n, 1)`` float32: each agent's reward (a swarm-wide reward is
      every agent's, as the PettingZoo env hands it out), the float64 reward cast to float32;
    - ``"state"`` ``(B, n * dim)`` float32: ``parallel_env().state()``, positions relative to
      each centroid in units of V (privileged: for a centralised critic);
    - ``"done"``, ``"terminated"``, ``"truncated"`` ``(B, 1)`` bool, per swarm: a
      ``max_cycles`` cut is a truncation, never a termination.

    The group's tensordict has batch size ``(B, n)``, as its specs have it (``Composite``
    of shape ``(B, n)``), so BenchMARL and TorchRL's multi-agent modules read it as VMAS's.

    Resets: ``reset()`` starts every swarm; a tensordict with ``"_reset"`` ``(B, 1)`` (what
    TorchRL's collectors send after some swarms ended) restarts only the swarms it names, the
    others keep their state. Seeds: ``set_seed(s)`` (or ``seed=s``) gives swarm ``k`` the seed
    ``s + k``, so swarm ``k`` replays ``parallel_env(**options).reset(seed=s + k)`` step for step
    under the same actions (observations, rewards, state and ends).

    Device: ``device`` is where the tensors lie and where the actions are read from. With the
    torch backend (``backend="torch"``, or any ``device`` but ``"cpu"``, which implies it) the
    swarms' state stays on ``device`` too (``swarm_env.envs.torch_swarms.TorchSwarms``): a round
    runs there end to end, and only the swarms that restart are drawn on the host and moved.
    Where it does not cover the options (range noise, asynchronous activation, the unshielded
    mode, the ``tree_stretch`` reward, a registered component: ``resident_gaps``) the env
    says so in one warning at construction and steps the host engine, its rounds on the device
    (the positions cross each round). Either way the data equal the default numba engine's, bit
    for bit in float64 on the CPU.

    Attributes:
        swarms: what is stepped: a ``TorchSwarms`` (``resident``) or a ``SwarmBatch`` (its
            ``options`` are the engine's).
        resident: whether the swarms' state stays on ``device`` between rounds.
        n_agents: agents per swarm.
        full_radius: whether each vector action is scaled to unit length before the env reads
            it.
        group_map: ``{"agent": ["agent_0", ..., "agent_<n-1>"]}``, as BenchMARL reads it.
    """

    def __init__(
        self,
        num_envs: int,
        seed: int | None = None,
        device: Any = "cpu",
        full_radius: bool = False,
        **options: Any,
    ):
        """Build the swarms and the specs.

        Args:
            num_envs: the swarms stepped together (the batch size), >= 1.
            seed: None (the swarms' own entropy) or an integer >= 0: ``set_seed(seed)``.
            device: a torch device (name or ``torch.device``): the tensors' and, unless it is
                ``"cpu"``, the engine's (``EnvOptions.device``, so ``backend="torch"``).
            full_radius: scale each action to unit length before the env reads it (directions
                only, the whole certified radius), as ``swarm-env train``'s ``full_radius`` does
                and the exported policies act; ``action_type="vector"`` only.
            **options: the options of ``swarm_env.parallel_env`` (``backend`` among them; the
                option ``device`` is the argument above).

        Raises:
            ValueError: a bad option (as ``parallel_env``), ``num_envs`` below 1, or
                ``full_radius`` with another action type than ``"vector"``.
            TypeError: a keyword that is not an option.
        """
        num_envs = checks.integer("num_envs", num_envs, 1)
        device = torch.device(device)
        if device.type != "cpu":
            options["device"] = str(device)
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.resident = False
        if options.get("backend") == "torch" or device.type != "cpu":
            missing = resident_gaps(EnvOptions.from_kwargs(**options))
            self.resident = not missing
            if missing:
                warnings.warn(
                    f"make_torchrl_env: the swarms' state stays on the host, not covered on "
                    f"the device: {', '.join(missing)}",
                    stacklevel=3,
                )
        self.swarms: SwarmBatch | TorchSwarms = (
            TorchSwarms(num_envs, device, **options)
            if self.resident
            else SwarmBatch(num_envs, **options)
        )
        self.full_radius = bool(full_radius)
        opts = self.swarms.options
        if self.full_radius and opts.action_type != "vector":
            raise ValueError("full_radius applies to action_type 'vector' only")
        n = opts.n_agents
        self.n_agents = n
        self.group_map = {GROUP: [f"agent_{i}" for i in range(n)]}
        act = self.swarms.action_space
        self._discrete = isinstance(act, spaces.Discrete)
        b = (num_envs, n)
        self.observation_spec = Composite(
            {
                GROUP: Composite({"observation": _box(self.swarms.observation_space, b)}, shape=b),
                "state": Unbounded(shape=(num_envs, n * opts.dim), dtype=torch.float32),
            },
            shape=(num_envs,),
        )
        if isinstance(act, spaces.Discrete):
            action = Categorical(n=int(act.n), shape=b, dtype=torch.int64)
        else:
            action = _box(act, b)
        self.action_spec = Composite({GROUP: Composite({"action": action}, shape=b)}, shape=b[:1])
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(*b, 1))}, shape=b)}, shape=b[:1]
        )
        flag = Categorical(n=2, shape=(num_envs, 1), dtype=torch.bool)
        self.done_spec = Composite(
            {"done": flag, "terminated": flag.clone(), "truncated": flag.clone()}, shape=b[:1]
        )
        if seed is not None:
            self.set_seed(seed)

    @property
    def num_envs(self) -> int:
        """The swarms stepped together (the batch size)."""
        return int(self.batch_size[0])

    def _set_seed(self, seed: int | None) -> None:
        """Swarm ``k`` takes ``seed + k``, as ``parallel_env().reset(seed=seed + k)`` would."""
        if seed is None:
            return
        self.swarms.seed([seed + k for k in range(self.num_envs)])

    def _tensor(self, array: Any, dtype: torch.dtype | None = None) -> torch.Tensor:
        # A tensor of its own on the env's device (the numpy engine reuses its arrays).
        if isinstance(array, torch.Tensor):
            return array.to(self.device, dtype)
        return torch.tensor(array, dtype=dtype, device=self.device)

    def _observed(self, obs: Any, terminated=None, truncated=None) -> TensorDict:
        zeros = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        terminated = zeros if terminated is None else self._tensor(terminated, torch.bool)
        truncated = zeros if truncated is None else self._tensor(truncated, torch.bool)
        flags = {"done": terminated | truncated, "terminated": terminated, "truncated": truncated}
        group = TensorDict(
            {"observation": self._tensor(obs, torch.float32)},
            batch_size=tuple(obs.shape[:2]),
            device=self.device,
        )  # the group's own batch dims (swarm, agent), as its specs have them
        out = {
            GROUP: group,
            "state": self._tensor(self.swarms.state(), torch.float32),
            **{k: v.reshape(-1, 1) for k, v in flags.items()},
        }
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs: Any) -> TensorDict:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1)
            if not self.resident:
                mask = mask.cpu().numpy()
        return self._observed(self.swarms.reset_swarms(mask))

    def _step(self, tensordict: TensorDict) -> TensorDict:
        actions = tensordict.get((GROUP, "action")).detach()
        if self.resident:
            if self.full_radius:
                actions = torch_task.unit_requests(actions.to(torch.float64))
            obs, rewards, terminated, truncated = self.swarms.step(actions)
        else:
            array = actions.cpu().numpy()
            if self._discrete:
                array = array.reshape(-1).astype(np.int64)
            else:
                array = array.reshape(-1, array.shape[-1]).astype(np.float64)
                if self.full_radius:
                    array = unit_requests(array)
            obs, rewards, terminated, truncated = self.swarms.step(array)
        out = self._observed(obs, terminated, truncated)
        rewards = self._tensor(rewards, torch.float32).reshape(len(obs), -1)
        out.set((GROUP, "reward"), rewards.expand(obs.shape[:2])[..., None].clone())
        return out


def _box(space: Any, batch: tuple[int, int]) -> Any:
    """A gymnasium ``Box`` of one agent as a spec of shape ``(*batch, *space.shape)``:
    ``Bounded`` by its bounds where they are finite, else ``Unbounded``."""
    shape = (*batch, *space.shape)
    if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
        return Unbounded(shape=shape, dtype=torch.float32)
    low = torch.as_tensor(space.low, dtype=torch.float32).expand(shape).clone()
    high = torch.as_tensor(space.high, dtype=torch.float32).expand(shape).clone()
    return Bounded(low=low, high=high, shape=shape, dtype=torch.float32)


def make_torchrl_env(
    num_envs: int,
    device: Any = "cpu",
    *,
    seed: int | None = None,
    full_radius: bool = False,
    **options: Any,
) -> SwarmTorchRLEnv:
    """``num_envs`` swarms of the environment as one batched TorchRL env (``SwarmTorchRLEnv``).

    Args:
        num_envs: the swarms stepped together (the batch size ``[num_envs]``), >= 1.
        device: the torch device of the tensors; any other than ``"cpu"`` is also the
            engine's (``backend="torch"``), whose state then stays there (``SwarmTorchRLEnv``).
        seed: None or an integer >= 0: swarm ``k`` replays ``parallel_env(**options)``
            ``.reset(seed=seed + k)``.
        full_radius: scale each vector action to unit length before the env reads it.
        **options: the options of ``swarm_env.parallel_env``.

    Returns:
        A ``SwarmTorchRLEnv`` of batch size ``[num_envs]`` and one group ``"agent"``.

    Raises:
        ValueError: a bad option (as ``parallel_env``) or ``num_envs`` below 1.
        TypeError: a keyword that is not an option.
    """
    return SwarmTorchRLEnv(num_envs, seed=seed, device=device, full_radius=full_radius, **options)
