"""Evaluation over swarm episodes: ``evaluate_swarms`` counts each swarm once, not its ``n``
slots (SB3's ``evaluate_policy`` counts a swarm of 10 under a team reward as 10 episodes)."""

from __future__ import annotations

import numpy as np

__all__ = ["evaluate_swarms"]


def _swarm_layout(venv) -> tuple[int, int]:
    """``(num_swarms, n_agents)`` of a ``SwarmVecEnv``, wrapped or not; ValueError otherwise."""
    try:
        num_swarms = int(venv.get_attr("num_swarms", [0])[0])
        n = int(venv.get_attr("n_agents", [0])[0])
    except (AttributeError, TypeError, ValueError):
        num_swarms = n = 0
    if num_swarms < 1 or n < 1 or num_swarms * n != venv.num_envs:
        raise ValueError(
            "evaluate_swarms needs a SwarmVecEnv (wrapped or not): num_envs = num_swarms * "
            f"n_agents slots; got {type(venv).__name__} with {venv.num_envs} envs"
        )
    return num_swarms, n


def evaluate_swarms(
    model, venv, n_episodes: int = 10, deterministic: bool = True, seed: int | None = None
) -> tuple[list[float], list[int]]:
    """Run ``model`` on a ``SwarmVecEnv`` for ``n_episodes`` swarm episodes, not slot episodes.

    ``model`` is anything with SB3's ``predict(obs, state, episode_start, deterministic)``; the
    vector env may be wrapped (``VecNormalize`` ...: the returns are read from the unwrapped
    env's ``episode`` infos, so they are the raw rewards, as with SB3's ``Monitor``). As
    ``evaluate_policy`` does, the episodes are divided among the swarms in advance (swarm ``b``
    plays ``(n_episodes + b) // num_swarms``), so short episodes are not favoured. With
    ``seed``, ``venv.seed(seed)`` before the reset: the same starts every call.

    Returns ``(returns, lengths)``, one entry per swarm episode in the order they ended:
    the episode's return averaged over the swarm's agents (with a team reward, every agent's
    return is the team return, so this is the team return; with a per-agent reward, ``"local"``,
    the mean of the agents' returns) and its length in rounds.
    """
    if isinstance(n_episodes, bool) or int(n_episodes) != n_episodes or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    num_swarms, n = _swarm_layout(venv)
    targets = np.array([(int(n_episodes) + b) // num_swarms for b in range(num_swarms)])
    counts = np.zeros(num_swarms, dtype=int)
    returns: list[float] = []
    lengths: list[int] = []
    if seed is not None:
        venv.seed(seed)
    obs = venv.reset()
    states = None
    episode_starts = np.ones(venv.num_envs, dtype=bool)
    while (counts < targets).any():
        actions, states = model.predict(
            obs, state=states, episode_start=episode_starts, deterministic=deterministic
        )
        obs, _, dones, infos = venv.step(actions)
        episode_starts = dones
        # Every slot of a swarm ends together: the swarm's first slot says.
        for b in np.flatnonzero(np.asarray(dones).reshape(num_swarms, n)[:, 0]).tolist():
            if counts[b] >= targets[b]:
                continue
            episodes = [infos[b * n + k].get("episode") for k in range(n)]
            if any(e is None for e in episodes):
                raise ValueError(
                    f"swarm {b} ended without Monitor's 'episode' infos: a wrapper removed them"
                )
            returns.append(float(np.mean([e["r"] for e in episodes])))
            lengths.append(int(episodes[0]["l"]))
            counts[b] += 1
    return returns, lengths
