"""What RLlib runs: the swarm as a multi-agent env, its callbacks, the PPO config, the export.

``SwarmMultiAgentEnv`` wraps the PettingZoo env for RLlib under ``ENV_NAME``; every agent maps to
the one module ``MODULE_ID``; ``build_config`` makes the ``PPOConfig`` of an ``RllibConfig``
(``check_hyperparams`` first: what RLlib would refuse only after Ray starts); ``export_actor``
writes the shared module's actor as numpy arrays (``training.policy.numpy_policy``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from training.policy import numpy_policy
from training.policy.model_file import env_options
from training.rllib.config import RllibConfig
from training.sb3.rules import ConfigError

__all__ = [
    "ENV_NAME",
    "MODULE_ID",
    "SwarmMultiAgentEnv",
    "build_config",
    "check_hyperparams",
    "export_actor",
    "numpy_actor",
    "start_ray",
]

ENV_NAME = "swarm_env"
MODULE_ID = "shared"


class SwarmMultiAgentEnv(ParallelPettingZooEnv):
    """``swarm_env.parallel_env(**env_config["env"])`` as an RLlib ``MultiAgentEnv``; with
    ``env_config["full_radius"]`` each ``vector`` action is scaled to unit length first."""

    def __init__(self, env_config: dict):
        import swarm_env

        self.full_radius = bool(env_config.get("full_radius", False))
        super().__init__(swarm_env.parallel_env(**env_config["env"]))

    def step(self, action_dict):
        if self.full_radius:
            from swarm_env.task.actions import unit_requests

            action_dict = {a: unit_requests(np.asarray(v)) for a, v in action_dict.items()}
        return super().step(action_dict)


class SwarmCallbacks(RLlibCallback):
    """Logs each ended episode's final normalised diameter as ``env_runners/final_diameter``."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        infos = episode.get_infos(-1)
        diameters = [
            i["diameter"] for i in infos.values() if isinstance(i, dict) and "diameter" in i
        ]
        if diameters and metrics_logger is not None:
            metrics_logger.log_value(
                "final_diameter", float(diameters[0]), reduce="mean", window=10_000
            )


def _policy_mapping(agent_id, *args, **kwargs) -> str:
    return MODULE_ID


# -- the algorithm ------------------------------------------------------------------------------


def check_hyperparams(cfg: RllibConfig) -> None:
    """ConfigError for a ``hyperparams`` key that ``PPOConfig.training`` does not take."""
    import inspect

    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    params = []
    for method in (PPOConfig.training, AlgorithmConfig.training):  # PPO's passes **kwargs on
        params += [p for p in inspect.signature(method).parameters if p not in ("self", *params)]
    for key in cfg.hyperparams:
        if key not in params:
            raise ConfigError(
                f"hyperparams.{key}: not a parameter of PPOConfig.training; known: "
                f"{', '.join(p for p in params if p not in ('model', 'kwargs'))}"
            )


def build_config(cfg: RllibConfig) -> PPOConfig:
    """The ``PPOConfig`` of ``cfg``: new API stack, the swarm env, a shared module."""
    register_env(ENV_NAME, SwarmMultiAgentEnv)
    for name in ("ray", "ray.rllib"):  # warnings such as "running PPO on the new API stack"
        logging.getLogger(name).setLevel(logging.ERROR)
    model = {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh", **cfg.model}
    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(
            ENV_NAME, env_config={"env": env_options(cfg.env), "full_radius": cfg.full_radius}
        )
        .env_runners(
            num_env_runners=cfg.num_env_runners, num_envs_per_env_runner=cfg.num_envs_per_env_runner
        )
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_policy_mapping)
        .rl_module(model_config=model)
        .callbacks(SwarmCallbacks)
        .debugging(seed=cfg.seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    try:
        return config.training(**cfg.hyperparams)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"hyperparams: PPOConfig.training rejects them: {err}") from None


def start_ray(cfg: RllibConfig, address: str | None) -> None:
    quiet = {"logging_level": logging.ERROR, "log_to_driver": False}
    if address:
        ray.init(address=address, **quiet)
    else:
        # Logical CPUs: one per env runner and one for the driver's learner, even on a smaller
        # machine (the processes then share the cores, as any other jobs do).
        cpus = max(os.cpu_count() or 1, cfg.num_env_runners + 1)
        ray.init(num_cpus=cpus, include_dashboard=False, **quiet)


# -- the numpy export ---------------------------------------------------------------------------


def numpy_actor(module) -> tuple[list, tuple, tuple, float]:
    """``(body, mean, log_std, log_std_clip)`` of RLlib's default PPO torch RLModule: the actor
    encoder's MLP and the pi head's hidden layers as ``ModelPolicy`` layers, the pi head's last
    linear layer split into the mean and log-std rows (RLlib's diagonal Gaussian reads
    ``action_dist_inputs`` as ``[mean, log_std]``), and the head's log-std clip."""
    import torch.nn as nn

    from training.policy.model_policy import _layers

    encoder = module.encoder  # actor_encoder (and critic_encoder), or one shared encoder
    actor = encoder.actor_encoder if hasattr(encoder, "actor_encoder") else encoder.encoder
    body = _layers(actor.net.mlp)
    head = _layers(module.pi.net.mlp)
    if not head or not isinstance(head[-1], tuple) or isinstance(head[-1][0], str):
        raise ValueError("the pi head does not end in a linear layer")
    if any(isinstance(m, nn.LayerNorm) for m in module.modules()):
        raise ValueError("the numpy export does not run layer norms")
    w, b = head[-1]
    if w.shape[0] % 2:
        raise ValueError("the pi head's output is not [mean, log_std] (free_log_std?)")
    half = w.shape[0] // 2
    clip = getattr(module.pi, "log_std_clip_param", 20.0)
    return body + head[:-1], (w[:half], b[:half]), (w[half:], b[half:]), float(clip)


def export_actor(module, meta: dict, folder: Path) -> Path:
    """Write the shared module's actor to ``folder/policy_numpy.npz`` (``numpy_policy``)."""
    body, mean, log_std, clip = numpy_actor(module)
    heads = {"mean": mean, "log_std": log_std}
    return numpy_policy.write(folder, body, heads, meta, "gaussian", log_std_clip=clip)
