"""The Stable-Baselines3 vector environment: ``B`` swarms of ``n`` agents as ``B * n`` slots.

Importing this module imports Stable-Baselines3 (the ``train`` extra). ``SwarmVecEnv`` is a plain
``VecEnv`` over a ``swarm_env.vec_env.SwarmBatch`` (the engine and the state of ``B`` swarms): it
adds only SB3's conventions (flat slots, auto-reset, ``terminal_observation``, Monitor's
``episode`` infos, ``get_attr`` / ``set_attr`` / ``env_method``). See ``swarm_env.vec_env`` for the
semantics, the seeding and the parity with the PettingZoo environment.
"""

from __future__ import annotations

import inspect
import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from swarm_env.vec_env import SWARM_FIELDS, SwarmBatch

__all__ = ["SwarmVecEnv", "make_vec_env"]


class SwarmVecEnv(VecEnv):
    """SB3 ``VecEnv``: ``num_swarms`` swarms x ``n_agents`` slots; slot ``b * n + i`` is agent
    ``i`` of swarm ``b`` (one policy acts for every agent).

    ``SwarmVecEnv(num_swarms=64, agent_infos=False, **parallel_env_options)``; with
    ``agent_infos=True`` every step's infos are the PettingZoo environment's per-agent dicts
    (slower: ``B * n`` dicts a step).
    """

    def __init__(self, num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
        self.batch = SwarmBatch(num_swarms, **env_kwargs)
        self.agent_infos = bool(agent_infos)
        self.num_swarms = self.batch.num_swarms
        self.n_agents = self.batch.n_agents
        self._slot_attrs: dict[int, dict[str, Any]] = {}
        super().__init__(
            self.num_swarms * self.n_agents, self.batch.observation_space, self.batch.action_space
        )
        self._returns = np.zeros(self.num_envs)
        self._start = time.perf_counter()
        self._actions = None

    # -- the VecEnv API -------------------------------------------------------------------

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seeds for the next ``reset()``: swarm ``b`` gets ``seed + b`` (a random base if None).

        Returns the seed of each slot (its swarm's).
        """
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        n = self.n_agents
        self._seeds = [seed + slot // n for slot in range(self.num_envs)]
        return list(self._seeds)

    def reset(self) -> np.ndarray:
        n = self.n_agents
        self.batch.seed([self._seeds[b * n] for b in range(self.num_swarms)])
        positions = {}
        for b in range(self.num_swarms):
            opts = self._options[b * n] or {}
            if opts.get("positions") is not None:
                positions[b] = opts["positions"]
        obs = self.batch.reset_swarms(None, positions)
        self._returns[:] = 0.0
        self.reset_infos = self._reset_infos(np.arange(self.num_swarms))
        self._reset_seeds()
        self._reset_options()
        return obs.reshape(self.num_envs, -1)

    def _reset_infos(self, swarms: np.ndarray) -> list[dict[str, Any]]:
        infos = self.reset_infos if len(self.reset_infos) == self.num_envs else []
        infos = infos or [{} for _ in range(self.num_envs)]
        n = self.n_agents
        for b in swarms:
            for i, info in enumerate(self.batch.agent_infos(int(b))):
                infos[b * n + i] = info
        return infos

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        batch, n = self.batch, self.n_agents
        obs, rewards, terminated, truncated = batch.step(self._actions)
        slot_rewards = np.repeat(rewards, n) if rewards.ndim == 1 else rewards.reshape(-1)
        self._returns += slot_rewards
        done = terminated | truncated
        if self.agent_infos:
            infos = [info for b in range(self.num_swarms) for info in batch.agent_infos(b)]
        else:
            infos = [{} for _ in range(self.num_envs)]
        obs = obs.reshape(self.num_envs, -1)
        if done.any():
            ended = np.flatnonzero(done)
            elapsed = round(time.perf_counter() - self._start, 6)
            for b in ended.tolist():
                swarm = batch.swarm_info(b)
                cut = bool(truncated[b] and not terminated[b])
                length = int(batch.cycle[b])
                for slot in range(b * n, (b + 1) * n):
                    info = infos[slot]
                    info.update(swarm)
                    info["terminal_observation"] = obs[slot].copy()
                    info["TimeLimit.truncated"] = cut
                    info["episode"] = {"r": float(self._returns[slot]), "l": length, "t": elapsed}
                self._returns[b * n : (b + 1) * n] = 0.0
            obs = batch.reset_swarms(ended).reshape(self.num_envs, -1)
            self.reset_infos = self._reset_infos(ended)
        return obs, slot_rewards.astype(np.float32), np.repeat(done, n), infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        out = []
        for slot in self._get_indices(indices):
            own = self._slot_attrs.get(slot, {})
            if attr_name in own:
                out.append(own[attr_name])
            elif attr_name in SWARM_FIELDS:
                value = getattr(self.batch, attr_name)[slot // self.n_agents]
                out.append(value.copy() if isinstance(value, np.ndarray) else value.item())
            elif attr_name in ("render_mode", "num_swarms", "agent_infos"):
                out.append(getattr(self, attr_name, None))
            else:
                out.append(getattr(self.batch, attr_name))  # AttributeError if unknown
        return out

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        slots = list(self._get_indices(indices))
        if attr_name == "max_cycles":
            if len(set(slots)) != self.num_envs:
                raise ValueError("max_cycles is shared by every slot: set it with indices=None")
            self.batch.max_cycles = value
            return
        if hasattr(self.batch, attr_name) or attr_name in SWARM_FIELDS:
            raise ValueError(
                f"{attr_name} is fixed when the vector environment is built; make a new one"
            )
        for slot in slots:
            self._slot_attrs.setdefault(slot, {})[attr_name] = value

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        method = getattr(self.batch, method_name)
        per_swarm = "swarm" in inspect.signature(method).parameters
        out = []
        for slot in self._get_indices(indices):
            kwargs = (
                dict(method_kwargs, swarm=slot // self.n_agents) if per_swarm else method_kwargs
            )
            out.append(method(*method_args, **kwargs))
        return out

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self):
        raise NotImplementedError(
            "the vector environment does not render; use swarm_env.parallel_env(render_mode=...)"
        )


def make_vec_env(num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
    """``SwarmVecEnv(num_swarms, agent_infos, **env_kwargs)``: B swarms as ``B * n`` SB3 slots."""
    return SwarmVecEnv(num_swarms, agent_infos=agent_infos, **env_kwargs)
