"""Reinforcement after imitation (``guide`` in a training config, ``training.sb3.guide``): the
teacher's term, its schedule, the config's checks, and a short run's frozen and slow actor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from training.sb3.config_file import load_config
from training.sb3.guide import bc_coefficient, bc_loss, check_guide
from training.sb3.rules import ConfigError
from training.shipped import resolve_config


def test_the_teacher_term_is_zero_at_the_teacher_and_positive_elsewhere():
    target = torch.tensor([[0.05, 0.0], [0.0, -0.05], [0.6, 0.8]])
    weight = torch.tensor([400.0, 400.0, 1.0])
    assert bc_loss(target.clone(), target, weight).item() == 0.0
    off = target + torch.tensor([[0.01, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert bc_loss(off, target, weight).item() > 0.0
    # a label the teacher cannot give weighs nothing
    assert bc_loss(off, target, torch.tensor([0.0, 400.0, 1.0])).item() == 0.0


def test_the_coefficient_anneals_linearly_to_zero():
    spec = {"bc_coef": 2.0, "bc_anneal": 100}
    assert [bc_coefficient(spec, t) for t in (0, 50, 100, 200)] == [2.0, 1.0, 0.0, 0.0]
    assert bc_coefficient({"bc_coef": 2.0, "bc_anneal": 0}, 10**9) == 2.0


def test_the_setting_loads_and_validates():
    cfg, name = load_config(resolve_config("ppo"), "any-n-rl")
    assert name == "any-n-rl" and cfg.init == "any-n" and not cfg.full_radius
    assert cfg.guide["teacher"] == "probe(away=2, crowd=3)"  # the teacher of any-n, its init
    assert cfg.guide["actor_learning_rate"] > 0
    assert cfg.hyperparams["policy_kwargs"]["log_std_init"] < -1.0  # noise of a few % of a step
    from baselines.experiments.leaderboard import LEADERBOARD_SEED

    assert cfg.eval_seed != LEADERBOARD_SEED and cfg.seed != LEADERBOARD_SEED


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("guide.bc_coeff=1", "guide.bc_coeff: unknown key"),
        ("guide.teacher=random", "guide.teacher must be one of"),
        ("guide.bc_coef=-1", "guide.bc_coef must be"),
        ("guide.actor_learning_rate=0", "guide.actor_learning_rate must be"),
        ("env.history=1", "env.history >= 4"),
    ],
)
def test_the_config_refuses_a_bad_guide(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config(resolve_config("ppo"), "any-n-rl", [override])


def test_check_guide_fills_the_defaults():
    cfg, _ = load_config(resolve_config("ppo"), "any-n-rl", ["guide={}"])
    assert cfg.guide == {}
    cfg.guide = {"bc_coef": 3}
    from swarm_env.options import EnvOptions
    from training.sb3.config import teachers

    spec = check_guide(cfg, teachers(), EnvOptions.from_kwargs(**cfg.env))
    assert spec["bc_coef"] == 3.0 and spec["critic_warmup"] == 0
    assert spec["actor_learning_rate"] is None


def _tiny(tmp_path, *sets):
    from training.sb3.train import train

    cfg, _ = load_config(
        resolve_config("ppo"),
        "any-n-rl",
        [
            "sizes=[6]",
            "num_swarms=2",
            "env.n_agents=6",
            "hyperparams.n_steps=8",
            "hyperparams.batch_size=32",
            "hyperparams.n_epochs=2",
            "total_timesteps=192",
            "log_every=96",
            "checkpoint_every=0",
            "eval_every=0",
            "eval_runs=2",
            "eval_rounds=5",
            "eval_seed=72070001",
            *sets,
        ],
    )
    out = tmp_path / "run"
    train(cfg, out, setting="any-n-rl", progress=False)
    from training.policy.model_policy import load_model
    from training.shipped import models_folder

    return load_model(out / "model.zip"), load_model(models_folder() / "any-n" / "model.zip")


def _actor_and_critic(model):
    from training.sb3.guide import actor_parameters

    actor = {id(p) for p in actor_parameters(model.policy)}
    named = dict(model.policy.named_parameters())
    return (
        {k: p.detach().numpy().copy() for k, p in named.items() if id(p) in actor},
        {k: p.detach().numpy().copy() for k, p in named.items() if id(p) not in actor},
    )


def test_a_warm_up_keeps_the_actor_and_trains_the_critic(tmp_path):
    model, shipped = _tiny(tmp_path, "guide.critic_warmup=1000")
    actor, critic = _actor_and_critic(model)
    actor0, critic0 = _actor_and_critic(shipped)
    for k, v in actor.items():
        if k == "log_std":
            setting, _ = load_config(resolve_config("ppo"), "any-n-rl")
            noise = setting.hyperparams["policy_kwargs"]["log_std_init"]
            np.testing.assert_allclose(v, noise)  # the config's noise, not the shipped model's
        else:
            np.testing.assert_array_equal(v, actor0[k])
    assert any(not np.array_equal(v, critic0[k]) for k, v in critic.items())


def test_after_the_warm_up_the_actor_moves_and_the_pipeline_writes_its_logs(tmp_path):
    model, shipped = _tiny(tmp_path, "guide.critic_warmup=0", "guide.actor_learning_rate=1e-4")
    actor, _ = _actor_and_critic(model)
    actor0, _ = _actor_and_critic(shipped)
    moved = [k for k, v in actor.items() if k != "log_std" and not np.array_equal(v, actor0[k])]
    assert moved
    assert (tmp_path / "run" / "progress.csv").read_text().count("\n") >= 2


@pytest.mark.parametrize("seed", [None, 72_060_001])
def test_the_tuning_objective_evaluates_on_validation_seeds_only(seed):
    import importlib.util
    from pathlib import Path

    from baselines.experiments.leaderboard import LEADERBOARD_SEED

    path = Path(__file__).parents[3] / "examples" / "tune_any_n_rl.py"
    spec = importlib.util.spec_from_file_location("tune_any_n_rl", path)
    tune = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune)
    assert tune.TUNE_SEED != LEADERBOARD_SEED
    values = {
        "actor_learning_rate": 1e-5,
        "log_std_init": -3.0,
        "bc_coef": 1.0,
        "bc_anneal_fraction": 0.5,
    }
    cfg = tune.trial_config(values, 1000, 0, seed or tune.TUNE_SEED)
    assert cfg.eval_seed == (seed or tune.TUNE_SEED) != LEADERBOARD_SEED
    assert cfg.guide["bc_anneal"] == 500
    with pytest.raises(ValueError, match="held-out"):
        tune.trial_config(values, 1000, 0, LEADERBOARD_SEED)
    with pytest.raises(ValueError, match="held-out"):
        tune.paired_against_any_n(Path("unused.zip"), 10, 2, 5, LEADERBOARD_SEED)


def test_dagger_first_then_the_guided_run_writes_both_logs(tmp_path):
    _tiny(
        tmp_path,
        "imitate={teacher: probe, iterations: 1, rounds: 4, epochs: 1}",
        "guide.critic_warmup=96",
    )
    assert (tmp_path / "run" / "imitation.csv").read_text().count("\n") == 2
    assert (tmp_path / "run" / "progress.csv").exists()
