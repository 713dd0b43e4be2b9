"""PPO on the native vector env, with a progress bar (docs/training-sb3.md shows this file).

    python examples/ppo_vec_env.py                  # one million agent steps
    python examples/ppo_vec_env.py --timesteps 20480 --out runs/ppo_vec_env

Trains, saves the model (``--out``/model.zip), then evaluates it on 20 swarm episodes from seed
0 and prints their mean return and length.

Needs the ``train`` extra. ``tests/test_docs_examples.py`` runs it on a small budget.
"""

import argparse
from pathlib import Path

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from swarm_env.envs.sb3 import evaluate_swarms, make_vec_env


class Progress(BaseCallback):
    """A tqdm bar over agent steps (SB3's own progress_bar=True also needs rich)."""

    def _on_training_start(self):
        self.bar = tqdm(total=self.locals["total_timesteps"], unit="step", unit_scale=True)

    def _on_step(self):
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self):
        self.bar.close()


ENV = {"n_agents": 10, "topology": "sparse", "history": 1, "reward": "local"}


def train(timesteps: int = 1_000_000) -> PPO:
    """PPO for ``timesteps`` agent steps on 64 swarms of 10 agents (640 slots)."""
    torch.set_num_threads(1)  # as `swarm-env train` does: torch's thread pool would fight the env
    venv = make_vec_env(64, **ENV)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=4096, seed=1, device="cpu")
    return model.learn(timesteps, callback=Progress())


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--timesteps", type=int, default=1_000_000, help="agent steps to train [1000000]"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("runs/ppo_vec_env"), help="folder of model.zip"
    )
    args = parser.parse_args()
    model = train(args.timesteps)
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "model.zip")
    returns, lengths = evaluate_swarms(model, make_vec_env(10, **ENV), n_episodes=20, seed=0)
    print(
        f"trained {args.timesteps:,} agent steps; saved {args.out / 'model.zip'}; "
        f"20 swarm episodes: mean return {sum(returns) / len(returns):.3f}, "
        f"mean length {sum(lengths) / len(lengths):.0f} rounds"
    )
