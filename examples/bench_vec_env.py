"""Throughput of the native vector env against the generic SuperSuit path, alone and inside PPO.

    python examples/bench_vec_env.py [--swarms 64] [--timesteps 1000000] [--out runs/bench_vec]

1. Alone: agent steps per second of ``SwarmVecEnv`` and of the PettingZoo env through SuperSuit
   (``training.sb3.supersuit_env``), ``--swarms`` swarms of N = 10, random actions drawn in advance.
2. Inside PPO: the ``sparse-n10`` setting of ``training/configs/ppo.yaml`` trained for
   ``--timesteps`` agent steps on each path, one after the other in this process; the numbers are
   the medians over the rows of each run's ``progress.csv`` (``steps_per_s``: training, learning
   included; ``env_steps_per_s``: time inside the vector env only).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from swarm_env.envs.sb3 import make_vec_env
from training.sb3.config_file import load_config
from training.sb3.supersuit_env import supersuit_vec_env
from training.sb3.train import train
from training.shipped import configs_folder

CONFIG = (configs_folder() or Path("training/configs")) / "ppo.yaml"
"""The shipped PPO config, found from the package: the script runs from any folder."""
OPTIONS = {"n_agents": 10, "topology": "sparse", "max_cycles": 200, "history": 2}


def alone(venv, seconds: float = 3.0) -> float:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, venv.num_envs, 2)).astype(np.float32)
    venv.seed(0)
    venv.reset()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        venv.step(actions[steps % 64])
        steps += 1
    return steps * venv.num_envs / (time.perf_counter() - start)


def median_column(path: Path, column: str) -> float:
    with open(path, newline="") as f:
        values = [float(r[column]) for r in csv.DictReader(f)][:-1]  # the last row is partial
    return float(np.median(values))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--swarms", type=int, default=64)
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--out", default="runs/bench_vec")
    args = parser.parse_args()

    native = alone(make_vec_env(args.swarms, **OPTIONS))
    generic = alone(supersuit_vec_env(OPTIONS, args.swarms))
    print(f"alone, {args.swarms} swarms x 10 agents, random actions (agent steps/s):")
    print(f"  SwarmVecEnv {native:12,.0f}")
    print(f"  SuperSuit   {generic:12,.0f}   ratio {native / generic:.1f}x")

    rows = []
    for path in ("native", "supersuit"):
        cfg, _ = load_config(
            CONFIG,
            "sparse-n10",
            [
                f"vec_env={path}",
                f"num_swarms={args.swarms}",
                f"total_timesteps={args.timesteps}",
                f"log_every={max(args.timesteps // 10, 1)}",
                "checkpoint_every=0",
                "eval_runs=20",
            ],
        )
        out = Path(args.out) / path
        summary = train(cfg, out, setting="sparse-n10", progress=False)
        progress = out / "progress.csv"
        train_rate = median_column(progress, "steps_per_s")
        env_rate = median_column(progress, "env_steps_per_s")
        rows.append((path, train_rate, env_rate, summary["train_seconds"]))
    print(f"\ninside PPO ({args.timesteps:,} agent steps each; medians of progress.csv rows):")
    print("  path        train steps/s   env steps/s   wall s")
    for path, train_rate, env_rate, wall in rows:
        print(f"  {path:<10} {train_rate:14,.0f} {env_rate:13,.0f} {wall:8.1f}")
    print(f"  ratio      {rows[0][1] / rows[1][1]:13.1f}x {rows[0][2] / rows[1][2]:12.1f}x")
    for path in ("native", "supersuit"):
        run = Path(args.out) / path
        print(f"wrote {run}: {', '.join(sorted(p.name for p in run.iterdir() if p.is_file()))}")


if __name__ == "__main__":
    main()
