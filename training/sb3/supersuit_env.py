"""The generic path: the PettingZoo environment through SuperSuit, as in PettingZoo's SB3 tutorials.

The recipe::

    env = swarm_env.parallel_env(**options)
    env = ss.pettingzoo_env_to_vec_env_v1(env)       # one slot per agent
    env = ss.concat_vec_envs_v1(env, copies, num_cpus=0, base_class="stable_baselines3")

SuperSuit 3.x leaves two gaps (``tests/training/sb3/test_training_supersuit.py`` shows both):

- **no seeding**: its SB3 wrapper has no working ``seed``: ``PPO(..., seed=s)`` raises
  ``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'`` (and so does
  ``reset(seed=...)``), so a run cannot be made repeatable;
- **no** ``TimeLimit.truncated``: it folds truncation into ``dones`` and drops the flag, so SB3
  treats every ``max_cycles`` cut as a true end and never bootstraps the value there.

``supersuit_vec_env(options, copies)`` builds that recipe and, with ``fix_gaps=True`` (the
default), wraps it in ``SuperSuitFixes``: ``seed(s)`` is kept for the next ``reset()``, which
seeds copy ``i`` with ``s + i`` (as ``SwarmVecEnv`` seeds swarm ``i``: the same starts), and the
infos of truncated slots get ``TimeLimit.truncated``. Everything else is SuperSuit's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

__all__ = ["supersuit_vec_env"]


class SuperSuitFixes(VecEnvWrapper):
    """Seeding and ``TimeLimit.truncated`` for SuperSuit's SB3 vector env."""

    def __init__(self, inner):
        self._seed: int | None = None
        super().__init__(inner)

    def get_attr(self, attr_name: str, indices=None) -> list:
        if attr_name == "render_mode":  # SuperSuit's wrapper answers with a nested list
            return [self.venv.render_mode] * self.venv.num_envs
        return super().get_attr(attr_name, indices)

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self):
        # The gymnasium ConcatVecEnv under SuperSuit's SB3 wrapper seeds copy i with seed + i.
        obs, self.reset_infos = self.venv.venv.reset(seed=self._seed)
        self._seed = None
        return obs

    def step_wait(self):
        obs, rewards, terminated, truncated, infos = self.venv.venv.step_wait()
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards, dones, infos


def supersuit_vec_env(options: dict[str, Any], copies: int, fix_gaps: bool = True):
    """``copies`` PettingZoo environments as one SB3 vector env of ``copies * n_agents`` slots."""
    import supersuit as ss

    import swarm_env

    venv = ss.pettingzoo_env_to_vec_env_v1(swarm_env.parallel_env(**options))
    venv = ss.concat_vec_envs_v1(venv, copies, num_cpus=0, base_class="stable_baselines3")
    if not fix_gaps:
        return venv

    return SuperSuitFixes(venv)
