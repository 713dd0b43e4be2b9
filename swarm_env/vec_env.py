"""Older import path of the vector environment, kept for existing code.

``SwarmBatch`` and ``SWARM_FIELDS`` live in ``swarm_env.batch``; ``SwarmVecEnv`` and
``make_vec_env`` in ``swarm_env.sb3`` (which imports Stable-Baselines3, so they are imported from
here on first use only: importing this module needs no SB3).
"""

from __future__ import annotations

from swarm_env.batch import SWARM_FIELDS, SwarmBatch

__all__ = ["SWARM_FIELDS", "SwarmBatch", "SwarmVecEnv", "make_vec_env"]  # noqa: F822


def __getattr__(name: str):
    if name in ("SwarmVecEnv", "make_vec_env"):  # they need stable_baselines3
        from swarm_env import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
