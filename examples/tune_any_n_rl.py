"""Tune the ``any-n-rl`` setting's guide with Optuna: a few short runs, the best values printed.

    python examples/tune_any_n_rl.py --trials 6 --steps 180224 --out runs/tune-any-n-rl

Each trial trains the ``any-n-rl`` setting of ``training/configs/ppo.yaml`` (PPO from the shipped
``any-n``'s imitated weights, ``training.sb3.guide``) for ``--steps`` agent steps with the values
Optuna's TPE sampler proposes for the actor's learning rate, the initial log standard deviation,
the behaviour-cloning coefficient and how long it takes to anneal, then evaluates the model and
the shipped ``any-n`` on the same ``--runs`` N = ``--n-agents`` ``sparse`` starts of the tuning
seed. The objective is the median paired difference of final diameter, trial model minus
``any-n`` (maximised). The tuning seed is a validation seed: not the leaderboard's held-out seed
(``baselines.experiments.leaderboard.LEADERBOARD_SEED``), whose starts no tuning may see, and
not the training run's own evaluation seed (``eval_seed``); ``check_seed`` refuses the
leaderboard's. Why Optuna and not a search of our own: a maintained sampler (TPE), pruning and
the study's bookkeeping, which a hand-written grid would have to re-invent.

Writes ``OUT/trial_<k>/`` (each trial's run folder) and ``OUT/study.json``: every trial's
number, state, parameters, value and seconds (JSON, not a pickle), and the best trial.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

TUNE_SEED = 72_060_001
"""The tuning's validation seed: starts no training run draws and the leaderboard never uses."""


def check_seed(seed: int) -> int:
    """``seed`` if a tuning may evaluate on it; ValueError for the leaderboard's held-out seed."""
    from baselines.experiments.leaderboard import LEADERBOARD_SEED

    if seed == LEADERBOARD_SEED:
        raise ValueError(f"seed {seed} is the leaderboard's held-out seed; tune on another")
    return seed


def suggest(trial) -> dict[str, float]:
    """One trial's values (Optuna's ``trial.suggest_*``)."""
    return {
        "actor_learning_rate": trial.suggest_float("actor_learning_rate", 3e-6, 3e-4, log=True),
        "log_std_init": trial.suggest_float("log_std_init", -4.5, -2.0),
        "bc_coef": trial.suggest_float("bc_coef", 0.03, 10.0, log=True),
        "bc_anneal_fraction": trial.suggest_float("bc_anneal_fraction", 0.25, 2.0),
    }


def trial_config(values: dict, steps: int, warmup: int, eval_seed: int):
    """The validated config of one trial: the ``any-n-rl`` setting with ``values``, ``steps``
    agent steps (``bc_anneal`` their ``bc_anneal_fraction``) and its evaluations on
    ``eval_seed`` (never the leaderboard's)."""
    from training.sb3.config_file import load_config
    from training.shipped import resolve_config

    sets = [
        f"guide.actor_learning_rate={values['actor_learning_rate']}",
        f"hyperparams.policy_kwargs.log_std_init={values['log_std_init']}",
        f"guide.bc_coef={values['bc_coef']}",
        f"guide.bc_anneal={int(values['bc_anneal_fraction'] * steps)}",
        f"total_timesteps={steps}",
        f"guide.critic_warmup={warmup}",
        f"eval_seed={check_seed(eval_seed)}",
        "eval_every=0",
        "checkpoint_every=0",
        "eval_runs=20",
    ]
    cfg, _ = load_config(resolve_config("ppo"), "any-n-rl", sets)
    return cfg


def paired_against_any_n(model: Path, n_agents: int, runs: int, rounds: int, seed: int) -> dict:
    """The model and the shipped ``any-n`` on the same ``sparse`` starts of ``seed``: the
    medians and the median paired difference (model - any-n) with its 95% interval."""
    import numpy as np

    from baselines.experiments.evaluate import bootstrap_median_interval
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig
    from training.policy.model_policy import ModelPolicy
    from training.shipped import models_folder

    config = StudyConfig(
        n_agents=n_agents, runs=runs, rounds=rounds, groups=("sparse",), seed=check_seed(seed)
    )
    final = {}
    shipped = models_folder() / "any-n" / "model.zip"
    for name, spec in (("model", model), ("any-n", shipped)):
        result = run_topology_study(config, progress=False, policy=ModelPolicy.load(spec))
        final[name] = np.asarray(result["per_run"]["sparse"]["final_diameter"])
    diff = final["model"] - final["any-n"]
    lo, hi = bootstrap_median_interval(diff)
    return {
        "model_median": float(np.median(final["model"])),
        "any_n_median": float(np.median(final["any-n"])),
        "paired_difference": float(np.median(diff)),
        "ci95": [lo, hi],
    }


def main(argv=None) -> dict:
    import optuna
    import torch

    from training.sb3.train import train

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=6)
    parser.add_argument("--steps", type=int, default=180_224, help="agent steps a trial trains")
    parser.add_argument("--warmup", type=int, default=45_056, help="critic warm-up steps")
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--runs", type=int, default=100, help="runs of each evaluation")
    parser.add_argument("--rounds", type=int, default=200)
    parser.add_argument("--seed", type=int, default=TUNE_SEED, help="the tuning's validation seed")
    parser.add_argument("--sampler-seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    check_seed(args.seed)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    records: list[dict] = []

    def objective(trial) -> float:
        start = time.perf_counter()
        cfg = trial_config(suggest(trial), args.steps, args.warmup, args.seed)
        folder = args.out / f"trial_{trial.number}"
        train(cfg, folder, setting="any-n-rl", progress=False)
        figures = paired_against_any_n(
            folder / "model.zip", args.n_agents, args.runs, args.rounds, args.seed
        )
        trial.set_user_attr("figures", figures)
        trial.set_user_attr("seconds", round(time.perf_counter() - start, 1))
        print(f"trial {trial.number}: {trial.params} -> {figures}", flush=True)
        return figures["paired_difference"]

    sampler = optuna.samplers.TPESampler(seed=args.sampler_seed, n_startup_trials=3)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    study.optimize(objective, n_trials=args.trials)
    for t in study.trials:
        records.append(
            {
                "number": t.number,
                "state": t.state.name,
                "params": t.params,
                "value": t.value,
                **t.user_attrs,
            }
        )
    summary = {
        "seed": args.seed,
        "steps": args.steps,
        "n_agents": args.n_agents,
        "runs": args.runs,
        "rounds": args.rounds,
        "trials": records,
        "best": {
            "number": study.best_trial.number,
            "params": study.best_params,
            "value": study.best_value,
        },
    }
    (args.out / "study.json").write_text(json.dumps(summary, indent=2) + "\n")
    print("best:", json.dumps(summary["best"]))
    return summary


if __name__ == "__main__":
    main()
