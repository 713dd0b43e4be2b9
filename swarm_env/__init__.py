"""swarm-env: range-only swarm dispersion with a certified-radius safety shield.

The names a user reaches from the top package (each defined in the module named beside it; code
inside ``swarm_env`` imports from that module, never from here):

- the PettingZoo environment (``swarm_env.envs.pettingzoo``): ``parallel_env``, ``env`` (AEC,
  wrapped), ``raw_env`` (the class);
- ``make_vec_env`` (``swarm_env.envs.sb3.vec_env``): the Stable-Baselines3 vector env, imported on
  first use, so ``import swarm_env`` imports no SB3 or torch (the ``train`` extra);
- ``make_torchrl_env`` (``swarm_env.envs.torchrl``): the batched TorchRL env, imported on first
  use, so ``import swarm_env`` imports no TorchRL (the ``recipes`` extra);
- ``EnvOptions`` (``swarm_env.options``): every environment option, declared once;
- the registries, by name: ``TOPOLOGIES`` (``swarm_env.task.topologies``), ``OBSERVATIONS``
  (``swarm_env.task.observations``), ``REWARDS`` (``swarm_env.task.rewards``), ``ACTIONS``
  (``swarm_env.task.actions``); the reference policies' ``POLICIES`` is ``baselines.policies``'s;
- the model (``swarm_env.sim.core``, ``swarm_env.sim.band``): ``step``, ``StepResult``,
  ``certified_radius``, ``pairwise_ranges``, ``farthest_range``, ``visibility_graph``,
  ``random_directions``, ``ToleranceBand``, ``DEFAULT_BAND``.
"""

from __future__ import annotations

from typing import Any

from swarm_env.envs.pettingzoo import env, parallel_env, raw_env
from swarm_env.options import EnvOptions
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import (
    StepResult,
    certified_radius,
    farthest_range,
    pairwise_ranges,
    random_directions,
    step,
    visibility_graph,
)
from swarm_env.task.actions import ACTIONS
from swarm_env.task.observations import OBSERVATIONS
from swarm_env.task.rewards import REWARDS
from swarm_env.task.topologies import TOPOLOGIES

__version__ = "0.1.0"

# ``make_vec_env`` and ``make_torchrl_env`` are left out of ``__all__`` (and ``dir()``): ``from
# swarm_env import *`` and tools that list a module's members must not need Stable-Baselines3 or
# TorchRL.
__all__ = [
    "ACTIONS",
    "DEFAULT_BAND",
    "EnvOptions",
    "OBSERVATIONS",
    "REWARDS",
    "StepResult",
    "TOPOLOGIES",
    "ToleranceBand",
    "certified_radius",
    "env",
    "farthest_range",
    "pairwise_ranges",
    "parallel_env",
    "random_directions",
    "raw_env",
    "step",
    "visibility_graph",
]


def __getattr__(name: str) -> Any:
    # Only on a name not found above: ``swarm_env.make_vec_env`` imports the SB3 adapter then.
    if name == "make_vec_env":
        try:
            from swarm_env.envs.sb3.vec_env import make_vec_env
        except ImportError as err:
            hint = f'{err}; pip install "swarm-env[train]"'
            raise ImportError(f"swarm_env.make_vec_env needs Stable-Baselines3 ({hint})") from err
        return make_vec_env
    if name == "make_torchrl_env":
        try:
            from swarm_env.envs.torchrl import make_torchrl_env
        except ImportError as err:
            hint = f'{err}; pip install "swarm-env[recipes]"'
            raise ImportError(f"swarm_env.make_torchrl_env needs TorchRL ({hint})") from err
        return make_torchrl_env
    raise AttributeError(f"module 'swarm_env' has no attribute {name!r}")
