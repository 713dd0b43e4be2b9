"""How much memory a training run holds, estimated before it starts: SB3's buffer, the vector
env, the imitation labels and the evaluations, each checked against what is available
(``swarm_env.memory``); ``ConfigError`` naming the key to lower when it would not fit.
"""

from __future__ import annotations

import math

from training.sb3.rules import ConfigError

__all__ = ["check_evaluation", "check_size", "imitation_memory", "training_memory", "vec_env_sizes"]


def imitation_memory(spec: dict, slots: int, obs_size: int, dim: int) -> int:
    """Bytes the labels of ``spec`` hold at most: ``iterations`` rollouts of ``rounds`` rounds of
    ``slots`` agents, each an observation, a target and a weight in float32, twice over while
    the newest rollout is joined to the others."""
    return 2 * spec["iterations"] * spec["rounds"] * slots * (obs_size + dim + 1) * 4


def slot_counts(cfg, n_agents: int) -> list[tuple[int, int]]:
    """``(swarms, n)`` of each part of the training vector env: ``num_swarms`` of each size."""
    return [(cfg.num_swarms, n) for n in (cfg.sizes or [n_agents])]


def vec_env_sizes(cfg, env) -> tuple[int, list[tuple[int, int]], int]:
    """``(observation length, slot_counts, slots)`` of the training vector env of ``cfg``
    (``env``: the environment of ``cfg.env``)."""
    obs = math.prod(env.observation_space(env.possible_agents[0]).shape)
    parts = slot_counts(cfg, len(env.possible_agents))
    return obs, parts, sum(b * n for b, n in parts)


def training_memory(cfg, env, params) -> int:
    """Estimated bytes a training run of ``cfg`` holds: SB3's buffer and the vector env.

    On-policy (PPO, A2C): the rollout buffer, ``n_steps x slots`` rows of the observation, the
    action and six float32 scalars. Off-policy (SAC, TD3): the replay buffer, ``buffer_size``
    rows (at least one per slot) of two observations, the action and three scalars. The vector
    env: per slot a few float32 copies of its observation and its position, per swarm a few
    ``n x n`` float64 range matrices. ``params``: the algorithm's signature parameters (defaults).
    """
    import numpy as np

    obs, parts, slots = vec_env_sizes(cfg, env)
    act = max(1, int(np.prod(env.action_space(env.possible_agents[0]).shape)))
    dim = env.options.dim

    def setting(name: str, fallback: int) -> int:
        value = cfg.hyperparams.get(name, getattr(params.get(name), "default", fallback))
        return int(value) if isinstance(value, int | float) else fallback

    from training.policy.model_file import ALGORITHMS

    if ALGORITHMS[cfg.algo].on_policy:
        buffer = setting("n_steps", 2048) * slots * (obs + act + 6) * 4
    else:
        buffer = max(setting("buffer_size", 1_000_000), slots) * (2 * obs + act + 3) * 4
    vec_env = slots * (4 * obs * 4 + 2 * dim * 8) + sum(b * n * n * 8 * 4 for b, n in parts)
    return int(buffer + vec_env)


def check_size(cfg, env, params) -> None:
    """ConfigError naming ``num_swarms`` if the run would not fit in the memory available."""
    from swarm_env.memory import available_bytes, format_bytes

    needed, free = training_memory(cfg, env, params), available_bytes()
    if needed > free:
        raise ConfigError(
            f"num_swarms: {cfg.num_swarms:,} swarms of {len(env.possible_agents)} agents would "
            f"need about {format_bytes(needed)} of memory ({cfg.algo.upper()}'s buffer and the "
            f"vector env), but only {format_bytes(free)} is available; lower num_swarms"
        )


def check_evaluation(cfg, options: dict) -> None:
    """ConfigError naming ``eval_runs`` / ``eval_rounds`` if the evaluations (the policy's runs
    and ``random``'s, kept together) would not fit in the memory available, or the study
    refuses them (what ``run_logs.Evaluator`` builds, checked before any training)."""
    from baselines.experiments.study import study_memory
    from baselines.experiments.study_config import StudyConfig
    from swarm_env.memory import check_fits
    from swarm_env.sim.dynamics import Dynamics

    try:
        study = StudyConfig(
            n_agents=options["n_agents"],
            runs=cfg.eval_runs,
            rounds=cfg.eval_rounds or options["max_cycles"],
            groups=(cfg.eval_group or options["topology"],),
            seed=cfg.eval_seed,
            dim=options["dim"],
            dynamics=Dynamics.from_options(options),
        )
        check_fits(
            study_memory(study, 1, studies=2),
            f"the evaluations with eval_runs {cfg.eval_runs} and eval_rounds {study.rounds}",
        )
    except ValueError as err:
        raise ConfigError(f"eval_runs / eval_rounds: {err}") from None
