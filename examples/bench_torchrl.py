"""Agent-steps per second of the TorchRL env (``swarm_env.make_torchrl_env``) with random actions,
beside the numpy batch it wraps and the recipe's older path, TorchRL's ``PettingZooWrapper``.

    python examples/bench_torchrl.py [--num-envs 4096] [--n-agents 10] [--seconds 2]
                                     [--device cpu] [--backend numba] [--json FILE]

Needs TorchRL (the ``recipes`` extra, or the ``benchmarl`` venv). Rows (``component:
"torchrl"``), each timed for ``--seconds`` after a few warm-up steps, in one process on one torch
thread:

- ``torchrl_env``: ``make_torchrl_env(B, device=..., n_agents=N, backend=...)`` stepped by
  ``step_and_maybe_reset`` (as TorchRL's collectors step it: the swarms cut at ``max_cycles``
  restart), random actions in ``[-1, 1]`` drawn on the device;
- ``swarm_batch``: ``swarm_env.envs.batch.SwarmBatch(B)``, the numpy core under it, stepped with
  random numpy actions, the ended swarms reset (the ceiling: the difference is TorchRL's and the
  tensors' cost);
- ``pettingzoo_wrapper``: TorchRL's ``PettingZooWrapper(swarm_env.parallel_env(n_agents=N))``, one
  swarm per env, as ``examples/torchrl_recipe.py`` builds it (and BenchMARL would run ``B`` of
  them one after the other in a ``SerialEnv``, so its rate does not grow with ``B``).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
import torch

import swarm_env
from swarm_env.envs.batch import SwarmBatch
from swarm_env.run import bench_backends

WARMUP = 3
"""Steps before the clock starts (the numba kernels compile on the first)."""


def _timed(step, seconds: float) -> tuple[int, float]:
    """``(steps, wall seconds)`` of calling ``step()`` for about ``seconds``."""
    for _ in range(WARMUP):
        step()
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        steps += 1
    return steps, elapsed


def _row(path: str, num_envs: int, n: int, steps: int, wall: float, **extra) -> dict:
    return {
        "component": "torchrl",
        "path": path,
        "num_envs": num_envs,
        "n_agents": n,
        **extra,
        "steps": steps,
        "wall_s": round(wall, 3),
        "agent_steps_per_s": round(steps * num_envs * n / wall, 1),
    }


def bench_torchrl_env(
    num_envs: int, n: int, seconds: float, device="cpu", backend="numba", seed=0
) -> dict:
    """The ``torchrl_env`` row: ``swarm-env bench --torchrl``'s row of the package's TorchRL env
    (``swarm_env.run.bench_backends.bench_torchrl_env``), stepped as a collector steps it."""
    row = bench_backends.bench_torchrl_env(backend, num_envs, n, device, seconds, seed)
    return {"path": "torchrl_env", **row, "wall_s": round(row["seconds"], 3)}


def bench_swarm_batch(num_envs: int, n: int, seconds: float, backend="numba", seed=0) -> dict:
    """The ``swarm_batch`` row: the numpy core the TorchRL env wraps."""
    batch = SwarmBatch(num_envs, n_agents=n, backend=backend)
    batch.seed([seed + k for k in range(num_envs)])
    batch.reset_swarms()
    rng = np.random.default_rng(seed)

    def step():
        actions = rng.uniform(-1, 1, size=(num_envs * n, batch.options.dim))
        _, _, terminated, truncated = batch.step(actions)
        ended = terminated | truncated
        if ended.any():
            batch.reset_swarms(ended)

    steps, wall = _timed(step, seconds)
    return _row("swarm_batch", num_envs, n, steps, wall, device="cpu", backend=backend)


def bench_pettingzoo_wrapper(n: int, seconds: float, seed=0) -> dict:
    """The ``pettingzoo_wrapper`` row: one swarm in TorchRL's ``PettingZooWrapper``."""
    from torchrl.envs import PettingZooWrapper

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = PettingZooWrapper(swarm_env.parallel_env(n_agents=n), seed=seed)
    spec = env.full_action_spec["agent", "action"]
    generator = torch.Generator().manual_seed(seed)
    td = env.reset()

    def step():
        nonlocal td
        td.set(("agent", "action"), torch.rand(spec.shape, generator=generator) * 2 - 1)
        _, td = env.step_and_maybe_reset(td)

    steps, wall = _timed(step, seconds)
    return _row("pettingzoo_wrapper", 1, n, steps, wall, device="cpu", backend="numba")


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=4096)
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--backend", default="numba", choices=("numba", "torch"))
    parser.add_argument("--json", default=None, help="write the rows to this file")
    args = parser.parse_args(argv)
    try:
        import torchrl  # noqa: F401
    except ImportError as err:
        raise SystemExit(
            f"bench_torchrl: {err}; it needs TorchRL: "
            'pip install -c constraints.txt -e ".[recipes]" (docs/recipes.md)'
        ) from None
    torch.set_num_threads(1)  # the env steps in numpy; one thread, as the bench suites take
    rows = [
        bench_torchrl_env(args.num_envs, args.n_agents, args.seconds, args.device, args.backend),
        bench_swarm_batch(args.num_envs, args.n_agents, args.seconds, args.backend),
        bench_pettingzoo_wrapper(args.n_agents, args.seconds),
    ]
    for row in rows:
        print(
            f"{row['path']:>18}: {row['num_envs']:>5} swarm(s) of {row['n_agents']} on "
            f"{row['device']} ({row['backend']}): {row['agent_steps_per_s']:>12,.0f} agent-steps/s"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
            f.write("\n")
        print(f"wrote {args.json}")
    return rows


if __name__ == "__main__":
    main()
