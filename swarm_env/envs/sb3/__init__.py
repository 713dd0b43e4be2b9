"""The Stable-Baselines3 adapters (they import SB3: the ``train`` extra; ``import swarm_env`` does
not): ``SwarmVecEnv`` (``vec_env``), ``MixedSizeVecEnv`` (``mixed``), ``evaluate_swarms``
(``evaluation``) and ``SwarmEvalCallback`` (``callbacks``)."""

from swarm_env.envs.sb3.callbacks import SwarmEvalCallback
from swarm_env.envs.sb3.evaluation import evaluate_swarms
from swarm_env.envs.sb3.mixed import MixedSizeVecEnv
from swarm_env.envs.sb3.vec_env import SwarmVecEnv, make_vec_env

__all__ = [
    "MixedSizeVecEnv",
    "SwarmEvalCallback",
    "SwarmVecEnv",
    "evaluate_swarms",
    "make_vec_env",
]
