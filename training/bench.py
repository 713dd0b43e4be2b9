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

``run_policy_bench`` (``swarm-env bench --policies``, the suite ``policies``) times the shipped
models' policy step as ``swarm-env evaluate`` runs it, without torch: a chunk of ``CHUNK_RUNS``
swarms of the sparse group at N = 10, 100 and 1000 (``POLICY_SIZES``), each round's observation
of the range view, ``ModelPolicy.act`` and the engine's step, under each forward
(``blas``, ``fixed``; ``training.policy.model_policy.FORWARDS``). Rows: ``component: "policy"``,
``model``, ``forward``, ``n_agents``, ``agent_steps_per_s`` (the whole round, simulation
included), ``policy_share`` (the part of it in ``act``), ``steps``, ``seconds``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = [
    "POLICY_SIZES",
    "SETTINGS",
    "bench_policy",
    "bench_training",
    "run_policy_bench",
    "run_training_bench",
]

SETTINGS = ("sparse-n10", "any-n-ppo")
POLICY_SIZES = (10, 100, 1000)
"""The swarm sizes of ``run_policy_bench``: ``any-n`` at each, ``sparse-n10`` at 10 (its size)."""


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


def bench_policy(
    model: str, n_agents: int, seconds: float, forward: str = "blas", runs: int | None = None
) -> dict:
    """One row: a shipped model evaluated as ``swarm-env evaluate`` runs it (a chunk of ``runs``
    swarms, ``CHUNK_RUNS`` by default, of the sparse group), rounds timed after a warm-up round
    until ``seconds`` have passed, BLAS on one thread (as every chunk runs)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from baselines.experiments.study import CHUNK_RUNS, _Mover, study_engine
    from baselines.experiments.study_config import StudyConfig
    from baselines.policies import shipped_models
    from swarm_env.task.topologies import get_topology
    from training.policy.model_policy import ModelPolicy

    runs = CHUNK_RUNS if runs is None else int(runs)
    policy = ModelPolicy.load(shipped_models()[model], forward=forward)
    config = StudyConfig(runs=runs, rounds=10**6, n_agents=n_agents, groups=("sparse",))
    rng = np.random.default_rng(0)
    engine = study_engine(config)
    state = engine.new_state(runs)
    start = get_topology("sparse").sample(rng, runs, n_agents, config.dim, config.visibility)
    engine.reset(state, None, dict(enumerate(start)))
    mover = _Mover(policy, rng, engine, runs)
    acting = [0.0]
    act = policy.act

    def timed_act(obs, generator, positions=None):
        t = time.perf_counter()
        out = act(obs, generator, positions=positions)
        acting[0] += time.perf_counter() - t
        return out

    policy.act = timed_act
    with threadpool_limits(limits=1, user_api="blas"):
        engine.advance(state, mover(state))  # warm-up: the kernels, the encoder's history
        acting[0], rounds, begin = 0.0, 0, time.perf_counter()
        while True:
            engine.advance(state, mover(state))
            rounds += 1
            if (elapsed := time.perf_counter() - begin) >= seconds:
                break
    steps = rounds * runs * n_agents
    return {
        "component": "policy",
        "model": model,
        "forward": forward,
        "n_agents": n_agents,
        "agent_steps_per_s": steps / elapsed,
        "policy_share": acting[0] / elapsed,
        "steps": steps,
        "seconds": elapsed,
    }


def run_policy_bench(
    seconds: float = 1.5, report: Callable[[dict], None] | None = None, runs: int | None = None
) -> list[dict]:
    """A row per shipped model, size and forward: ``any-n`` at each of ``POLICY_SIZES``,
    ``sparse-n10`` at 10, each under the ``blas`` and the ``fixed`` forward (no torch)."""
    rows = []
    cases = [("sparse-n10", 10)] + [("any-n", n) for n in POLICY_SIZES]
    for model, n in cases:
        for forward in ("blas", "fixed"):
            rows.append(bench_policy(model, n, seconds, forward, runs))
            if report:
                report(rows[-1])
    return rows
