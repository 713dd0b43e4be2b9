"""Train a tiny direction policy with PPO and set it beside the baselines, in about 30 s.

    python examples/train_tiny.py [--out runs/tiny]

Trains the ``tiny`` setting of ``training/configs/ppo.yaml`` (the recipe of the shipped
``sparse-n10`` policy on 8 swarms of 10 agents, 50 rounds an episode) for 1,000,000 agent steps,
then runs it, ``random``, ``ballistic``, ``tumble`` and ``centroid`` on the same 100 fresh
``sparse`` starts (200 rounds) and prints the median final diameters. Measured on an earlier
machine of this project (2 vCPUs, AVX2) on 2026-12-14: 27.1 and 28.5 s in all (22.7 and 23.0 s of
training) with the machine otherwise lightly loaded, 47.0 s (38.8 s of training) with a load of
about 4. The same as::

    swarm-env train --config training/configs/ppo.yaml --setting tiny \\
        --set total_timesteps=1000000 --out runs/tiny
    swarm-env evaluate --policy runs/tiny/model.zip --topology sparse --runs 100 --rounds 200 \\
        --out runs/tiny/evaluate

A budget this small learns little; ``docs/training-sb3.md`` has the full-size result.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines.experiments.evaluate import evaluate
from baselines.experiments.study_config import StudyConfig
from training.policy.model_policy import ModelPolicy
from training.sb3.config_file import load_config
from training.sb3.train import train
from training.shipped import configs_folder

CONFIG = (configs_folder() or Path("training/configs")) / "ppo.yaml"
"""The shipped PPO config, found from the package: the script runs from any folder."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/tiny")
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    args = parser.parse_args()

    cfg, setting = load_config(CONFIG, "tiny", [f"total_timesteps={args.timesteps}"])
    summary = train(cfg, args.out, setting=setting, progress=True)
    print(
        f"trained {summary['trained_timesteps']:,} agent steps in {summary['train_seconds']:.1f} s "
        f"({summary['steps_per_s']:,.0f} steps/s)"
    )

    policy = ModelPolicy.load(f"{args.out}/model.zip")
    config = StudyConfig(n_agents=10, runs=100, rounds=200, groups=("sparse",))
    result = evaluate(policy, config, workers=2, progress=False)
    rows = result["comparison"]["policies"]["sparse"]
    gaps = result["comparison"]["gap_closed"]["sparse"]
    print("\nsparse, N = 10, 100 runs x 200 rounds: median final diameter / V [95% CI]")
    for name, row in rows.items():
        lo, hi = row["ci95"]
        label = "tiny PPO" if name == policy.describe() else name
        gap = gaps.get(name, {}).get("fraction")
        extra = f"   gap closed {gap:+.0%}" if gap is not None else ""
        print(f"  {label:<10} {row['median']:.3f} [{lo:.3f}, {hi:.3f}]{extra}")
    out = Path(args.out)
    print(f"\nwrote {out}: {', '.join(sorted(p.name for p in out.iterdir() if p.is_file()))}")


if __name__ == "__main__":
    main()
