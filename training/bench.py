"""PPO training throughput of the shipped settings (``swarm-env bench --training``).

Each setting of ``training/configs/ppo.yaml`` in ``SETTINGS`` (``sparse-n10``: the MLP on range
changes; ``any-n-ppo``: the ``NeighbourSet`` set network on swarms of 6 to 32, as PPO trains it;
the shipped ``any-n`` is a wider one taught by imitation) is built exactly as
``swarm-env train`` builds it (``make_training_env``, the resolved hyperparameters, one torch
thread), trained for one rollout as a warm-up (numba kernels, torch's first calls), then for
whole rollouts (collection and the PPO update: what ``steps_per_s`` of ``progress.csv`` counts)
until ``seconds`` have passed. Rows: ``component: "train"``, ``setting``, ``agent_steps_per_s``,
``steps`` (agent steps timed), ``seconds``. ``run_training_bench`` is the entry point of
``swarm_env.bench_suites`` (``train``) through which ``swarm_env.run.bench`` finds it without
importing this layer.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["SETTINGS", "bench_training", "run_training_bench"]

SETTINGS = ("sparse-n10", "any-n-ppo")


def bench_training(setting: str, seconds: float, overrides: tuple = ()) -> dict:
    """One setting's row: agent steps per second of PPO training, whole rollouts timed."""
    import torch

    from training.policy.model_file import algorithm_class, env_options
    from training.sb3.config_file import load_config
    from training.sb3.envs import make_training_env
    from training.sb3.train import _resolve_hyperparams
    from training.shipped import resolve_config

    cfg, _ = load_config(resolve_config("ppo"), setting, overrides)
    torch.set_num_threads(cfg.torch_threads)
    venv = make_training_env(cfg)
    try:
        model = algorithm_class(cfg.algo)(
            cfg.policy,
            venv,
            seed=cfg.seed,
            device="cpu",
            verbose=0,
            **_resolve_hyperparams(cfg, env_options(cfg.env)),
        )
        rollout = model.n_steps * venv.num_envs
        model.learn(total_timesteps=rollout)  # warm-up
        steps, start = 0, time.perf_counter()
        while True:
            model.learn(total_timesteps=rollout, reset_num_timesteps=False)
            steps += rollout
            if (elapsed := time.perf_counter() - start) >= seconds:
                break
    finally:
        venv.close()
    return {
        "component": "train",
        "setting": setting,
        "agent_steps_per_s": steps / elapsed,
        "steps": steps,
        "seconds": elapsed,
    }


def run_training_bench(
    seconds: float = 1.5, report: Callable[[dict], None] | None = None, overrides: tuple = ()
) -> list[dict]:
    """A row per setting of ``SETTINGS`` (``overrides``: ``--set`` strings applied to each, e.g.
    a smaller ``num_swarms`` for a smoke test). UsageError, before any work, where the train
    extra is missing."""
    from training.commands import TRAIN_EXTRA, _require

    _require(TRAIN_EXTRA, "bench --training needs the train extra", "train")
    rows = []
    for setting in SETTINGS:
        rows.append(bench_training(setting, seconds, overrides))
        if report:
            report(rows[-1])
    return rows
