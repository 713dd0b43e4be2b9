"""Policies in a ``swarm_env.parallel_env``: one round (``act_in_env``), one episode."""

from __future__ import annotations

import numpy as np

from baselines.policies.base import Policy
from swarm_env.task.actions import VectorAction

__all__ = ["act_in_env", "check_env", "run_env_episode"]


def check_env(policy: Policy, env) -> None:
    problems = []
    if type(env.engine.action) is not VectorAction:
        problems.append(f"action_type='vector' (got {env.options.action_type!r})")
    if (policy.privileged or not policy.body_frame) and not env.options.compass:
        problems.append("compass=True (it acts in the world frame)")
    if problems:
        raise ValueError(
            f"policy {policy.describe()!r} needs an environment with " + "; ".join(problems)
        )


def act_in_env(policy: Policy, env, observations: dict, rng: np.random.Generator) -> dict:
    """One round of ``policy`` in a ``swarm_env.parallel_env``: observations dict -> actions dict.

    Call ``policy.reset(1, o.n_agents, o.dim, rng)`` (``o = env.options``) after each
    ``env.reset``. A policy that observes encodes what the agents sense its own way
    (``policy.observe`` of the environment's ``range_view()``), whatever the environment's
    observation options, so ``observations`` is not read (it is kept for older callers).
    Privileged policies read ``env.state()`` (positions relative to the centroid, units of V)
    and need ``compass=True``; ValueError when the environment's options do not fit the policy.
    """
    check_env(policy, env)
    agents = env.possible_agents
    obs = policy.observe(env.range_view(), env.options.visibility) if policy.observes else None
    positions = (
        env.state().reshape(1, env.options.n_agents, env.options.dim) if policy.privileged else None
    )
    req = np.asarray(policy.act(obs, rng, positions=positions), dtype=np.float64)[0]
    return {a: req[i].astype(np.float32) for i, a in enumerate(agents)}


def run_env_episode(policy: Policy, env, seed: int) -> dict:
    """Play one episode of ``policy`` in ``env`` from ``reset(seed=seed)``; the last infos."""
    rng = np.random.default_rng(seed)
    observations, infos = env.reset(seed=seed)
    policy.reset(1, env.options.n_agents, env.options.dim, rng)
    while env.agents:
        observations, _, _, _, infos = env.step(act_in_env(policy, env, observations, rng))
    return infos
