"""A recurrent policy beside the shipped one: sb3-contrib's RecurrentPPO (an LSTM) on N = 10.

    pip install -c constraints.txt -e ".[train,recurrent]"
    python examples/recurrent_trial.py [--steps 3000000] [--swarms 64] [--runs 200] \
        [--out runs/recurrent]

The shipped policies remember one round (``history: 1``) and read how their ranges changed
(``RangeChanges``, ``NeighbourSet``). An LSTM could remember more. This trains ``RecurrentPPO``
(``MlpLstmPolicy``, an LSTM of 64 before a 64 MLP) on the ``sparse-n10`` setting with the
current frame alone (``history: 0``: the LSTM is its memory), the ``local`` reward and the whole
radius, then runs it, ``random`` and the shipped ``sparse-n10`` model on the same ``--runs``
fresh ``sparse`` starts (200 rounds; the vector env seeded 20260101, the swarms' starts checked
equal across the three), deterministic actions, and prints the medians of the final diameter
and the paired differences to random with 95% bootstrap intervals. ``ModelPolicy`` runs no
LSTM, so the recurrent model is evaluated with SB3's ``predict`` on the vector env here, not by
``swarm-env evaluate``. Measured numbers: README, "One policy for every swarm size".
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from baselines.experiments.evaluate import bootstrap_median_interval
from baselines.policies import shipped_models
from swarm_env.envs.sb3 import SwarmVecEnv
from training.policy.model_policy import load_model
from training.sb3.envs import FullRadius

ENV = {"n_agents": 10, "topology": "sparse", "max_cycles": 200, "reward": "local"}
EVAL_SEED = 20260101
SHIPPED = "sparse-n10"  # a shipped model, by name (baselines.policies.shipped_models)


def train_recurrent(steps: int, seed: int = 1, num_swarms: int = 64):
    from sb3_contrib import RecurrentPPO

    venv = FullRadius(SwarmVecEnv(num_swarms, **ENV, history=0))
    model = RecurrentPPO(
        "MlpLstmPolicy",
        venv,
        n_steps=32,
        batch_size=4096,
        n_epochs=5,
        learning_rate=3e-4,
        gamma=0.99,
        gae_lambda=0.95,
        seed=seed,
        device="cpu",
        verbose=0,
        policy_kwargs={"lstm_hidden_size": 64, "net_arch": [64]},
    )
    model.learn(total_timesteps=steps, callback=Progress(steps))
    return model


class Progress(BaseCallback):
    """A tqdm bar over agent steps (SB3's own needs the ``rich`` package)."""

    def __init__(self, total: int):
        super().__init__()
        self.bar = tqdm(total=total, unit="step", unit_scale=True, desc="RecurrentPPO")

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


def final_diameters(act, history: int, runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Each swarm's final diameter after one 200-round episode under ``act(obs, starts)``, and
    its start (to check that every policy began from the same ones)."""
    venv = FullRadius(SwarmVecEnv(runs, **ENV, history=history))
    venv.seed(EVAL_SEED)
    obs = venv.reset()
    starts = np.array(venv.get_attr("positions", list(range(0, venv.num_envs, 10))))
    final = np.full(runs, np.nan)
    episode_start = np.ones(venv.num_envs, dtype=bool)
    while np.isnan(final).any():
        obs, _, dones, infos = venv.step(act(obs, episode_start))
        episode_start = dones
        for b in np.flatnonzero(dones[::10]):
            if np.isnan(final[b]):
                final[b] = infos[b * 10]["diameter"]
    return final, starts


def paired(policy: np.ndarray, random: np.ndarray) -> dict:
    diff = policy - random
    lo, hi = bootstrap_median_interval(diff)
    return {
        "median": float(np.median(policy)),
        "median_difference": float(np.median(diff)),
        "ci95": [lo, hi],
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=3_000_000, help="agent steps to train")
    parser.add_argument("--swarms", type=int, default=64, help="training swarms of 10 agents")
    parser.add_argument("--runs", type=int, default=200, help="evaluation starts")
    parser.add_argument("--out", type=Path, default=Path("runs/recurrent"))
    args = parser.parse_args(argv)
    start = time.perf_counter()
    model = train_recurrent(args.steps, num_swarms=args.swarms)
    train_s = time.perf_counter() - start
    rng = np.random.default_rng(0)
    state = {"lstm": None}

    def recurrent(obs, episode_start):
        actions, state["lstm"] = model.predict(
            obs, state=state["lstm"], episode_start=episode_start, deterministic=True
        )
        return actions

    def random(obs, _):
        return rng.standard_normal((len(obs), 2))  # unit-scaled: a uniform direction

    shipped_model = load_model(shipped_models()[SHIPPED] / "model.zip")

    def shipped(obs, _):
        return shipped_model.predict(obs, deterministic=True)[0]

    rand, starts = final_diameters(random, 0, args.runs)
    rec, starts_rec = final_diameters(recurrent, 0, args.runs)
    ship, starts_ship = final_diameters(shipped, 1, args.runs)
    if not (np.array_equal(starts, starts_rec) and np.array_equal(starts, starts_ship)):
        raise AssertionError("the policies did not start from the same configurations")
    result = {
        "steps": model.num_timesteps,
        "swarms": args.swarms,
        "runs": args.runs,
        "train_seconds": round(train_s, 1),
        "random": {"median": float(np.median(rand))},
        "recurrent_ppo": paired(rec, rand),
        "sparse-n10": paired(ship, rand),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "recurrent_ppo.zip")
    (args.out / "recurrent_trial.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    print(f"wrote {args.out / 'recurrent_ppo.zip'} and {args.out / 'recurrent_trial.json'}")
    return result


if __name__ == "__main__":
    main()
