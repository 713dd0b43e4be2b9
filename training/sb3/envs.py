"""The vector env an SB3 run trains on: ``native`` (``swarm_env.envs.sb3``), mixed sizes or
SuperSuit's, with the requests made unit length where ``full_radius`` asks, in a timer that keeps
the seconds spent in the env."""

from __future__ import annotations

import time

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from swarm_env.task.actions import unit_requests
from training.sb3.config import TrainConfig

__all__ = ["EnvTimer", "FullRadius", "make_training_env"]


class EnvTimer(VecEnvWrapper):
    """Adds up the seconds spent inside the vector env's ``step`` (``env_seconds``)."""

    def __init__(self, inner):
        super().__init__(inner)
        self.env_seconds = 0.0

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions):
        start = time.perf_counter()
        self.venv.step_async(actions)
        self.env_seconds += time.perf_counter() - start

    def step_wait(self):
        start = time.perf_counter()
        out = self.venv.step_wait()
        self.env_seconds += time.perf_counter() - start
        return out


class FullRadius(VecEnvWrapper):
    """Requests scaled to unit length before the env: the agents always take their whole
    certified radius, and the policy chooses directions only."""

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions):
        self.venv.step_async(unit_requests(np.asarray(actions, dtype=np.float64)))

    def step_wait(self):
        return self.venv.step_wait()


def make_training_env(cfg: TrainConfig):
    """The vector env of ``cfg`` (``native`` or ``supersuit``) in a timer that keeps env time."""
    if cfg.sizes:
        from swarm_env.envs.sb3 import MixedSizeVecEnv

        venv = MixedSizeVecEnv(cfg.sizes, cfg.num_swarms, **cfg.env)
    elif cfg.vec_env == "native":
        from swarm_env.envs.sb3 import make_vec_env

        venv = make_vec_env(cfg.num_swarms, **cfg.env)
    else:
        from training.sb3.supersuit_env import supersuit_vec_env

        venv = supersuit_vec_env(cfg.env, cfg.num_swarms)

    if cfg.full_radius:
        venv = FullRadius(venv)

    return EnvTimer(venv)
