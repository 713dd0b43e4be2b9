"""Memory checks made before any work: an estimate of what a run holds against what is free.

The size model of the environment is here, once: what one agent observes
(``observation_size``), what one swarm of an ``EnvOptions`` holds (``env_bytes``, checked by
``check_env`` when the options are built) and what a batch of swarms of the engine holds
(``swarm_bytes``, checked by ``check_swarms`` before a state is allocated). Each reads the
encoding's own frame size (``Encoding.frame_size``) and the view backend's pairs
(``sim.backend``: ``pair_bytes``) from the objects it is given, so this module imports nothing
of the model.

Each experiment estimates the bytes it would hold at its peak from its sizes alone (its module
says how: ``study_memory``, ``two_agent_memory`` and ``bellman_memory`` of
``baselines.experiments.study``, ``.two_agent`` and ``.bellman``) and calls ``check_fits``, which
raises a ``ValueError`` naming both figures when the estimate exceeds the memory available now.
The estimates are meant to be of the right size (within a factor of about two), not exact: they
decide between "runs" and "cannot run here", not how close to the limit a run may go.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = [
    "available_bytes",
    "check_env",
    "check_fits",
    "check_swarms",
    "env_bytes",
    "format_bytes",
    "observation_size",
    "swarm_bytes",
]


def available_bytes() -> int:
    """Bytes a new allocation can get now: ``MemAvailable`` on Linux, else free physical pages.

    Where neither can be read, a very large number (the check then never refuses).
    """
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def format_bytes(nbytes: float) -> str:
    """``1536`` -> ``'1.5 KiB'``; three significant digits, binary units up to EiB."""
    try:
        value = float(nbytes)
    except OverflowError:  # an int past float's range (sizes like 10**400)
        return "more than 1e308 EiB"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024:
            return f"{value:.3g} {unit}"
        value /= 1024
    return f"{value:.3g} EiB"


def check_fits(needed: float, what: str, available: int | None = None) -> None:
    """Raise ValueError if ``needed`` bytes exceed the memory available (``available_bytes``).

    ``what`` names the request in the message, e.g. ``"two-agent with --rounds 1000000000"``.
    """
    free = available_bytes() if available is None else int(available)
    if needed > free:
        raise ValueError(
            f"{what} would need about {format_bytes(needed)} of memory, but only "
            f"{format_bytes(free)} is available; reduce the sizes"
        )


def observation_size(frame_size: int, history: int, dim: int) -> int:
    """The length of one agent's observation.

    Args:
        frame_size: the numbers of one frame of the encoding (``Encoding.frame_size``).
        history: the frames and own requests remembered.
        dim: 2 or 3.

    Returns:
        ``history + 1`` frames and ``history`` requests of ``dim`` numbers.
    """
    return frame_size * (history + 1) + history * dim


def _obs_size(options: Any) -> int:
    return observation_size(options.components.encoding.frame_size, options.history, options.dim)


def env_bytes(options: Any, backend: Any) -> int:
    """Estimated bytes one swarm of ``options`` holds in an environment.

    Args:
        options: the ``EnvOptions`` (their components resolved).
        backend: the view backend of the options (``sim.backend.choose_backend``).

    Returns:
        Per agent a few float32 copies of its observation (the frames, the history, the dict
        a step returns, the space's bounds) and its pairs as the backend holds them (all
        pairs, or the grid's neighbour lists of up to 32 neighbours an agent).
    """
    n = options.n_agents
    per_agent = 8 * 4 * _obs_size(options) + 24 * 8 * options.dim
    return int(n * per_agent + backend.pair_bytes(min(n - 1.0, 32.0)))


def check_env(options: Any, backend: Any) -> None:
    """Check that one swarm of ``options`` fits in the memory available now.

    Args:
        options: the ``EnvOptions`` (their components resolved).
        backend: their view backend.

    Raises:
        ValueError: it does not, naming the sizes (``bins=10**9`` would allocate gigabytes
            before any other refusal) and the encoding's own size parameters.
    """
    encoding = options.components.encoding
    what = f"an environment of n_agents={options.n_agents}"
    sized = encoding.size_params()
    if sized:
        what += "".join(f", {name}={value}" for name, value in sized.items())
    else:
        what += f", obs_mode={options.obs_mode!r} ({encoding.frame_size} a frame)"
    check_fits(env_bytes(options, backend), what + f" and history={options.history}")


def swarm_bytes(options: Any, backend: Any, degree_bound: float) -> float:
    """Estimated bytes one swarm of an engine's state and a round's temporaries take.

    Args:
        options: the ``EnvOptions`` of the engine.
        backend: its view backend.
        degree_bound: a bound on an agent's mean neighbours in an episode
            (``Engine.degree_bound``).

    Returns:
        The view (twice in a round; a round's range noise where there is some), the agents'
        arrays and the observations (history, stacked, returned).
    """
    n, d = options.n_agents, options.dim
    frame, k = options.components.encoding.frame_size, options.history
    pairs = backend.pair_bytes(degree_bound)  # the view, twice in a round
    if options.dynamics.noisy:
        pairs += 8 * n * n  # a round's draws of range noise
    agents = n * (4 * 8 * d + 8 * d * d + 8 * 8)
    observations = 4 * n * (frame * (k + 1) + k * d) * 3  # history, stacked, returned
    return pairs + agents + observations


def check_swarms(options: Any, backend: Any, degree_bound: float, num_swarms: int) -> None:
    """Check, before allocating, that ``num_swarms`` swarms of an engine fit in memory.

    Args:
        options: the ``EnvOptions`` of the engine.
        backend: its view backend.
        degree_bound: as ``swarm_bytes``.
        num_swarms: the swarms of the state.

    Raises:
        ValueError: they would need more than half of the memory available now (the rest is
            the learner's and the other processes'), naming how many such swarms fit.
    """
    per_swarm = swarm_bytes(options, backend, degree_bound)
    obs_size = _obs_size(options)
    need = per_swarm * num_swarms + 2 * 4 * obs_size  # and the space's bounds
    budget = available_bytes() // 2
    if need > budget:
        fit = max(int((budget - 8 * obs_size) // per_swarm), 0)
        o = options
        raise ValueError(
            f"{num_swarms} swarm(s) of n_agents={o.n_agents} with obs_mode={o.obs_mode!r}, "
            f"history={o.history} would need about {format_bytes(need)} of memory; a state "
            f"may take half of the memory available, {format_bytes(budget)} (about {fit} "
            "such swarm(s) fit)"
        )
