"""Swarms of several sizes in one Stable-Baselines3 vector env: one ``SwarmVecEnv`` per size."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from swarm_env.envs.sb3.vec_env import SwarmVecEnv

__all__ = ["MixedSizeVecEnv"]


class MixedSizeVecEnv(VecEnv):
    """Swarms of several sizes in one SB3 ``VecEnv``: one ``SwarmVecEnv`` (one engine) per size,
    their slots one after the other (the first part's ``num_swarms * n`` slots, then the next's).

    ``MixedSizeVecEnv(sizes, num_swarms=16, **options)``: ``num_swarms`` swarms of each size in
    ``sizes`` (an int for all, or one per size), every part built with ``options`` and its own
    ``n_agents``. Every part must give the same observation and action spaces, so the ``sorted``
    observation needs ``max_neighbors`` set (slots beyond a swarm's ``n - 1`` are padding) and
    ``histogram`` works as it is; a policy that reads its neighbours as a set
    (``training.features.NeighbourSet``) then learns from every size at once. Each slot behaves
    as in its part (auto-reset per swarm, the same infos); ``seed(s)`` gives the swarms seeds
    ``s, s + 1, ...`` in slot order, so no two swarms share one. ``get_attr`` / ``set_attr`` /
    ``env_method`` go to each slot's part; ``swarm_starts`` marks each swarm's first slot.
    """

    def __init__(self, sizes, num_swarms=16, agent_infos: bool = False, **env_kwargs: Any):
        from swarm_env import checks

        sizes = [checks.integer("sizes", n, 2) for n in sizes]
        if not sizes or len(set(sizes)) != len(sizes):
            raise ValueError(f"sizes must be distinct swarm sizes, got {sizes}")
        counts = [num_swarms] * len(sizes) if isinstance(num_swarms, int) else list(num_swarms)
        if len(counts) != len(sizes):
            raise ValueError(f"num_swarms: give one count, or one per size ({len(sizes)})")
        env_kwargs.pop("n_agents", None)
        self.parts = [
            SwarmVecEnv(b, agent_infos=agent_infos, n_agents=n, **env_kwargs)
            for n, b in zip(sizes, counts, strict=True)
        ]
        first = self.parts[0]
        for part in self.parts[1:]:
            if part.observation_space != first.observation_space:
                raise ValueError(
                    f"swarms of {part.n_agents} and of {first.n_agents} agents observe shapes "
                    f"{part.observation_space.shape} and {first.observation_space.shape}: set "
                    "max_neighbors (one slot count for every size)"
                )
        self.sizes = sizes
        self.render_mode = None
        self._bounds = np.cumsum([0] + [p.num_envs for p in self.parts])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)

    def _split(self, indices) -> list[tuple[SwarmVecEnv, list[int]]]:
        """The slots ``indices`` as ``(part, its slots)``, in order, runs of one part together."""
        out: list[tuple[SwarmVecEnv, list[int]]] = []
        for slot in self._get_indices(indices):
            k = int(np.searchsorted(self._bounds, slot, side="right")) - 1
            local = slot - int(self._bounds[k])
            if out and out[-1][0] is self.parts[k]:
                out[-1][1].append(local)
            else:
                out.append((self.parts[k], [local]))
        return out

    def seed(self, seed: int | None = None) -> list[int | None]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        seeds: list[int | None] = []
        for part in self.parts:
            seeds += part.seed(seed)
            seed += part.num_swarms
        return seeds

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        if isinstance(options, list):
            for part, lo in zip(self.parts, self._bounds, strict=False):
                part.set_options(options[lo : lo + part.num_envs])
        else:
            for part in self.parts:
                part.set_options(options)

    def reset(self) -> np.ndarray:
        obs = np.concatenate([part.reset() for part in self.parts])
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Checks every part's actions before any part takes them: a refused step changes
        nothing."""
        from swarm_env.engine import check_rows

        what = " and ".join(f"{p.num_swarms} swarm(s) of {p.n_agents} agents" for p in self.parts)
        check_rows(actions, self.num_envs, self.action_space.shape or (), what)
        requests = [
            part.batch.decode(actions[lo:hi], first_slot=int(lo))
            for part, lo, hi in zip(self.parts, self._bounds[:-1], self._bounds[1:], strict=True)
        ]
        for part, req in zip(self.parts, requests, strict=True):
            part._requests = req

    def step_wait(self):
        outs = [part.step_wait() for part in self.parts]
        self.reset_infos = [info for part in self.parts for info in part.reset_infos]
        obs, rewards, dones = (np.concatenate([o[k] for o in outs]) for k in range(3))
        return obs, rewards, dones, [info for o in outs for info in o[3]]

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [v for part, slots in self._split(indices) for v in part.get_attr(attr_name, slots)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if attr_name == "max_cycles" and indices is None:
            for part in self.parts:
                part.set_attr(attr_name, value)
            return
        for part, slots in self._split(indices):
            part.set_attr(attr_name, value, slots)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [
            v
            for part, slots in self._split(indices)
            for v in part.env_method(method_name, *method_args, indices=slots, **method_kwargs)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [
            v
            for part, slots in self._split(indices)
            for v in part.env_is_wrapped(wrapper_class, slots)
        ]

    @property
    def swarm_starts(self) -> np.ndarray:
        return np.concatenate([part.swarm_starts for part in self.parts])

    def get_images(self) -> list[np.ndarray | None]:
        return [None] * sum(part.num_swarms for part in self.parts)
