"""Throughput of the core (``swarm-env bench``), counted only over steps that do real work.

Each setting keeps a pool of ``batch`` swarms of ``n`` agents (``sparse`` starts, or ``complete``
for n < 6) and steps all of them with random directions, edge accounting on. A swarm that becomes
absorbing is replaced by a fresh draw before the next step (the time of the redraw is included),
so no measured step starts from a frozen configuration. With ``workers`` W > 1, W processes run
the same measurement at the same time and their rates are added.

Rows: ``component``, ``n_agents``, ``batch``, ``workers``, ``agent_steps_per_s`` and
``env_steps_per_s`` (for the core: swarm-rounds per second, one swarm stepping once). The
``parallel_env`` row times the PettingZoo environment (one swarm of N = 10) through the full dict
API, as ``examples/bench_vs_mpe.py`` does beside mpe2. The ``vec_env`` rows time the SB3 vector
env (``batch`` = swarms) with observations, rewards, auto-resets and infos (with the ``train``
extra only).

``--large`` (``run_large_bench``) instead times single shielded steps of one large swarm (N = 100
to 10^5, 2-D and 3-D) from a geometric start of mean degree about 8 (``geometric_start``), on
the grid index beside the all-pairs kernel up to N = 1000: mean and best ms per step, agent-steps
per second, and at N = 10^5 the peak resident memory of a fresh process (``ru_maxrss``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from swarm_env.run.workers import process_pool, usable_cores
from swarm_env.sim import kernels
from swarm_env.sim.band import DEFAULT_BAND
from swarm_env.sim.core import random_directions, range_sq_threshold
from swarm_env.sim.reference import reference_step
from swarm_env.task.topologies import initial_positions

CORE_SETTINGS = ((10, 1000), (50, 100), (2, 100_000))


def _start_topology(n: int) -> str:
    return "sparse" if n >= 6 else "complete"


def _measure_core(n: int, batch: int, seconds: float, seed: int, start_at: float) -> tuple:
    rng = np.random.default_rng(seed)
    topology = _start_topology(n)
    pos = initial_positions(topology, rng, batch, n)
    new_pos = np.empty_like(pos)
    radius, far, far_next = (np.empty((batch, n)) for _ in range(3))
    lost, gained, reverted = (np.empty(batch, dtype=np.int64) for _ in range(3))
    absorbing = np.zeros(batch, dtype=bool)
    active = np.ones(batch, dtype=bool)
    vis_sq, b_range = range_sq_threshold(1.0), DEFAULT_BAND.boundary_range(1.0)

    def one_step():
        nonlocal pos, new_pos
        req = random_directions(rng, batch, n, 2)
        kernels.shield.shielded_step(
            pos,
            req,
            active,
            kernels.shield.EVERYONE,
            1.0,
            vis_sq,
            DEFAULT_BAND.margin,
            b_range,
            new_pos,
            radius,
            far,
            far_next,
            lost,
            gained,
            reverted,
            absorbing,
        )
        pos, new_pos = new_pos, pos
        if absorbing.any():
            pos[absorbing] = initial_positions(topology, rng, int(absorbing.sum()), n)

    one_step()  # compile (or load from numba's cache) outside the timed loop
    time.sleep(max(0.0, start_at - time.time()))
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        one_step()
        steps += 1
    return steps * batch * n, elapsed


def _measure_reference(n: int, batch: int, seconds: float, seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    pos = initial_positions(_start_topology(n), rng, batch, n)
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        pos = reference_step(pos, random_directions(rng, batch, n, 2), 1.0)["positions"]
        steps += 1
    return steps * batch * n, elapsed


class _ParallelEnvLike(Protocol):
    """What the timings use of a PettingZoo ``ParallelEnv`` (swarm-env's, or MPE's)."""

    @property
    def agents(self) -> list[str]: ...

    @property
    def possible_agents(self) -> list[str]: ...

    def action_space(self, agent: str) -> Any: ...

    def reset(self, seed: int | None = None) -> Any: ...

    def step(self, actions: dict[str, Any]) -> Any: ...

    def close(self) -> None: ...


def draw_actions(env: _ParallelEnvLike, steps: int, rng: np.random.Generator) -> list[dict]:
    """``steps`` action dicts for every possible agent, drawn uniformly from the action space."""
    agents = env.possible_agents
    space = env.action_space(agents[0])
    if hasattr(space, "n"):
        table = rng.integers(0, space.n, (steps, len(agents)))
    else:
        table = rng.uniform(space.low, space.high, (steps, len(agents)) + space.shape)
        table = table.astype(space.dtype)
    return [dict(zip(agents, row, strict=True)) for row in table]


def env_steps_per_second(make: Callable[[], _ParallelEnvLike], steps: int, seed: int) -> float:
    """Environment steps per second over ``steps`` steps of random actions."""
    env = make()
    env.reset(seed=seed)
    actions = draw_actions(env, steps, np.random.default_rng(seed))
    env.step(actions[0])  # warm up (numba kernels are compiled or loaded once per process)
    env.reset(seed=seed)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
        if not env.agents:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return steps / seconds


def env_row(component: str, n: int, env_steps_per_s: float) -> dict:
    """A bench row for an environment holding one swarm of ``n`` agents."""
    return _row(component, n, 1, 1, env_steps_per_s * n)


def bench_parallel_env(n: int = 10, steps: int = 20_000) -> dict:
    """``swarm_env.parallel_env`` through the full Parallel dict API with random actions drawn
    in advance (sampling ``action_space`` each step would time gymnasium, not the env); episodes
    run until absorbing and are reset inside the timed loop. One row."""
    from swarm_env.envs.pettingzoo import parallel_env

    rate = env_steps_per_second(lambda: parallel_env(n_agents=n, max_cycles=10 * steps), steps, 0)
    return env_row("parallel_env", n, rate)


VEC_ENV_SETTINGS = ((10, 1000), (50, 100))


def bench_vec_env(n: int, num_swarms: int, seconds: float = 1.5) -> dict | None:
    """The SB3 vector env (``swarm_env.envs.sb3.SwarmVecEnv``, ``num_swarms`` sparse swarms of ``n``
    agents, ``max_cycles=200``) through ``step``: observations, rewards, auto-resets and the
    infos, random actions drawn in advance. One row, or None without Stable-Baselines3."""
    try:
        from swarm_env.envs.sb3 import make_vec_env
    except ImportError:
        return None
    venv = make_vec_env(num_swarms, n_agents=n, topology=_start_topology(n), max_cycles=200)
    venv.seed(0)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (16, venv.num_envs, 2)).astype(np.float32)
    for k in range(3):  # compile (or load from numba's cache) outside the timed loop
        venv.step(actions[k])
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds:
        venv.step(actions[steps % 16])
        steps += 1
    return _row("vec_env", n, num_swarms, 1, steps * venv.num_envs / elapsed)


def _row(component: str, n: int, batch: int, workers: int, agent_steps_per_s: float) -> dict:
    return {
        "component": component,
        "n_agents": n,
        "batch": batch,
        "workers": workers,
        "agent_steps_per_s": float(agent_steps_per_s),
        "env_steps_per_s": float(agent_steps_per_s / n),
    }


def bench_core(n: int, batch: int, workers: int = 1, seconds: float = 1.5) -> dict:
    """Measure the core at one setting on ``workers`` processes; one row."""
    if workers == 1:
        steps, elapsed = _measure_core(n, batch, seconds, 0, 0.0)
        return _row("core", n, batch, 1, steps / elapsed)
    with process_pool(workers) as pool:
        start_at = time.time() + 2.0
        futures = [
            pool.submit(_measure_core, n, batch, seconds, seed, start_at) for seed in range(workers)
        ]
        rate = sum(steps / elapsed for steps, elapsed in (f.result() for f in futures))
    return _row("core", n, batch, workers, rate)


def bench_reference(n: int, batch: int, seconds: float = 1.5) -> dict:
    """Measure the plain-numpy reference step (``swarm_env.sim.reference``) for scale; one row."""
    steps, elapsed = _measure_reference(n, batch, seconds, 0)
    return _row("numpy_reference", n, batch, 1, steps / elapsed)


LARGE_SIZES = (100, 1_000, 10_000, 100_000)
"""``swarm-env bench --large``: one swarm of each size, 2-D and 3-D."""
LARGE_DEGREE = 8.0
LARGE_RESTART = 50


def geometric_start(rng: np.random.Generator, n: int, dim: int, degree: float = LARGE_DEGREE):
    """One swarm ``(1, n, dim)`` uniform in the disk (ball) at the origin that holds ``n`` agents
    at density ``degree`` per disk (ball) of radius ``V = 1``: radius ``sqrt(n / degree)``
    (``(n / degree)**(1/3)``). An interior agent then has ``degree`` neighbours on average; those
    near the rim fewer, so the mean degree is a little below (the rows report it)."""
    radius = (n / degree) ** (1.0 / dim)
    u = rng.standard_normal((n, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return (u * (radius * rng.random((n, 1)) ** (1.0 / dim)))[None]


def _measure_large(component: str, n: int, dim: int, seconds: float, seed: int) -> dict:
    """Time single shielded steps of one swarm of ``n`` agents (random directions drawn in
    advance), restarting from the same geometric start every ``LARGE_RESTART`` steps so that
    every measured step is at the start's density. Returns the row's numbers, with the process's
    peak resident memory (``ru_maxrss``) at the end."""
    import resource

    from swarm_env.sim import grid
    from swarm_env.sim.core import sparse_range_view

    rng = np.random.default_rng(seed)
    start = geometric_start(rng, n, dim)
    degree = float(sparse_range_view(start, 1.0).n_neighbors.mean())
    requests = [random_directions(rng, 1, n, dim) for _ in range(8)]
    pos, new_pos = start.copy(), np.empty_like(start)
    radius, far, far_next = (np.empty((1, n)) for _ in range(3))
    lost, gained, reverted = (np.empty(1, dtype=np.int64) for _ in range(3))
    absorbing = np.zeros(1, dtype=bool)
    active = np.ones(1, dtype=bool)
    args = (
        active,
        kernels.shield.EVERYONE,
        1.0,
        range_sq_threshold(1.0),
        DEFAULT_BAND.margin,
        DEFAULT_BAND.boundary_range(1.0),
    )
    outs = (new_pos, radius, far, far_next, lost, gained, reverted, absorbing)
    on_grid = component == "grid"

    def one_step(k: int) -> float:
        t0 = time.perf_counter()
        if on_grid:
            grid.shielded_step(pos, requests[k % 8], *args, grid.REACH, *outs)
        else:
            kernels.shield.shielded_step(pos, requests[k % 8], *args, *outs)
        return time.perf_counter() - t0

    one_step(0)  # compile (or load from numba's cache) outside the timed loop
    times: list[float] = []
    total, lost_total = 0.0, 0
    while total < seconds or len(times) < 3:
        if len(times) % LARGE_RESTART == 0:
            pos[...] = start
        dt = one_step(len(times))
        lost_total += int(lost[0])
        pos[...] = new_pos
        times.append(dt)
        total += dt
    return {
        "component": component,
        "dim": dim,
        "n_agents": n,
        "batch": 1,
        "mean_degree": degree,
        "steps": len(times),
        "ms_per_step": 1e3 * total / len(times),
        "best_ms_per_step": 1e3 * min(times),
        "agent_steps_per_s": n * len(times) / total,
        "edges_lost": lost_total,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def bench_large(component: str, n: int, dim: int, seconds: float, fresh: bool = False) -> dict:
    """One ``--large`` row. ``fresh``: measured in a new (spawned) interpreter, so that its
    ``peak_rss_mib`` is that of the imports and this one swarm alone; otherwise ``peak_rss_mib``
    is the calling process's high-water mark so far and is left out (None)."""
    if not fresh:
        row = _measure_large(component, n, dim, seconds, 0)
        row["peak_rss_mib"] = None
        return row
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(_measure_large, component, n, dim, seconds, 0).result()


def run_large_bench(
    seconds: float = 1.5, report: Callable[[dict], None] | None = None
) -> list[dict]:
    """``swarm-env bench --large``: the grid step of one swarm at each of ``LARGE_SIZES``, 2-D
    and 3-D, beside the all-pairs step up to N = 1000; the N = 10^5 rows in a fresh process with
    their peak memory."""
    seconds = check_seconds(seconds)
    rows = []
    for dim in (2, 3):
        for n in LARGE_SIZES:
            components = ("all_pairs", "grid") if n <= 1000 else ("grid",)
            for component in components:
                row = bench_large(component, n, dim, seconds, fresh=n >= 100_000)
                rows.append(row)
                if report:
                    report(row)
    return rows


LARGE_ENV_SETTINGS = ((1_000, 4), (10_000, 1))
"""``--large`` environment rows: (agents, swarms of the vector env)."""


def bench_large_env(component: str, n: int, swarms: int, seconds: float = 1.5) -> dict | None:
    """The PettingZoo env (one swarm) or the SB3 vector env (``swarms`` swarms) of ``n`` agents
    from ``geometric`` starts with ``histogram`` observations (``max_cycles=200``), random
    actions drawn in advance, episodes reset inside the timed loop. One row (None for the vector
    env without Stable-Baselines3)."""
    from swarm_env.envs.pettingzoo import parallel_env

    options: dict[str, Any] = {
        "n_agents": n,
        "topology": "geometric",
        "obs_mode": "histogram",
        "max_cycles": 200,
    }
    rng = np.random.default_rng(0)
    if component == "parallel_env":
        env = parallel_env(**options)
        env.reset(seed=0)
        actions = [
            {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents}
            for _ in range(4)
        ]

        def one(k: int) -> None:
            env.step(actions[k % 4])
            if not env.agents:
                env.reset()

        swarms = 1
    else:
        try:
            from swarm_env.envs.sb3 import make_vec_env
        except ImportError:
            return None
        env = make_vec_env(swarms, **options)
        env.seed(0)
        env.reset()
        batch = rng.uniform(-1, 1, (4, env.num_envs, 2)).astype(np.float32)

        def one(k: int) -> None:
            env.step(batch[k % 4])

    one(0)  # compile (or load from numba's cache) outside the timed loop
    steps, t0 = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - t0) < seconds or steps < 3:
        one(steps)
        steps += 1
    return _row(component, n, swarms, 1, steps * swarms * n / elapsed)


def run_large_env_bench(
    seconds: float = 1.5, report: Callable[[dict], None] | None = None
) -> list[dict]:
    """The ``--large`` environment rows: ``LARGE_ENV_SETTINGS`` through both environments."""
    seconds = check_seconds(seconds)
    rows = []
    for n, swarms in LARGE_ENV_SETTINGS:
        for component in ("parallel_env", "vec_env"):
            row = bench_large_env(
                component, n, 1 if component == "parallel_env" else swarms, seconds
            )
            if row is not None:
                rows.append(row)
                if report:
                    report(row)
    return rows


BENCH_SUITES = "swarm_env.bench_suites"
"""Entry points through which a layer above adds a suite (``train``: ``training.bench``)."""


def bench_suite(name: str) -> Callable | None:
    """The suite ``name`` of ``BENCH_SUITES`` (a function of ``seconds`` and ``report``
    returning rows), or None where no installed package provides it."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=BENCH_SUITES):
        if ep.name == name:
            try:
                return ep.load()
            except ImportError:
                return None
    return None


def check_seconds(seconds) -> float:
    """``seconds`` as a float if it is a finite number > 0, else ValueError."""
    try:
        value = float(seconds)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(seconds, bool) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"seconds must be a finite number > 0, got {seconds!r}")
    return value


def bench_workers(workers: int) -> int:
    """``workers`` capped to the usable cores: more processes than cores measure contention."""
    return max(1, min(int(workers), usable_cores()))


def run_bench(
    workers: int = 1, seconds: float = 1.5, report: Callable[[dict], None] | None = None
) -> list[dict]:
    """All rows: the core at every setting with 1 and ``workers`` processes (capped to the
    usable cores), the numpy reference at the N = 10 and N = 50 settings, the PettingZoo
    environment, and the SB3 vector env where Stable-Baselines3 is installed."""
    seconds = check_seconds(seconds)
    workers = bench_workers(workers)
    rows = []

    def add(row: dict) -> None:
        rows.append(row)
        if report:
            report(row)

    for n, batch in CORE_SETTINGS:
        for w in sorted({1, workers}):
            add(bench_core(n, batch, w, seconds))
    for n, batch in CORE_SETTINGS[:2]:
        add(bench_reference(n, batch, seconds))
    add(bench_parallel_env(10, steps=max(1000, int(13_000 * seconds))))
    for n, swarms in VEC_ENV_SETTINGS:
        row = bench_vec_env(n, swarms, seconds)
        if row is not None:  # needs the train extra (Stable-Baselines3)
            add(row)
    return rows
