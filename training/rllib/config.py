"""Configurations of the RLlib backend of ``swarm-env train``: ``RllibConfig``, read from the
same YAML layout as the Stable-Baselines3 settings (``training/configs/rllib_ppo.yaml``)::

    sparse-n10:
      algo: rllib_ppo          # what sends `swarm-env train` here (training.commands)
      iterations: 200          # PPO iterations (algo.train() calls) to train for
      num_env_runners: 2       # Ray actors stepping environments
      env: {n_agents: 10, topology: sparse, history: 1, reward: local}
      hyperparams: {lr: 3.0e-4, train_batch_size_per_learner: 4000}   # PPOConfig.training
      model: {fcnet_hiddens: [64, 64], fcnet_activation: tanh}        # the RLModule

``--set key=value`` overrides work as for SB3 (dotted keys reach into ``env``, ``hyperparams``
and ``model``). Reading a config needs no Ray: the hyperparameter names are checked against
``PPOConfig.training`` by ``training.rllib.train`` before Ray starts. Errors are
``training.sb3.rules.ConfigError`` naming the key.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.experiments.study_config import PAPER_SEED
from training.policy.model_file import env_options
from training.sb3.config import MAX_INT, MAX_SEED, MAX_TIMESTEPS
from training.sb3.config_file import _settings, parse_override, read_setting
from training.sb3.rules import (
    _COEF,
    ConfigError,
    _integer,
    _number,
    _optional,
    check_env_use,
    check_net_arch,
    check_rules,
    check_threads,
    check_wandb_installed,
)
from training.sb3.sizing import check_evaluation

__all__ = ["RLLIB_ALGOS", "MODEL_KEYS", "RllibConfig", "config_algo", "load_rllib_config"]

RLLIB_ALGOS = ("rllib_ppo",)
"""``algo`` values that ``swarm-env train`` runs with RLlib."""
MODEL_KEYS = (
    "fcnet_hiddens",
    "fcnet_activation",
    "head_fcnet_hiddens",
    "head_fcnet_activation",
    "vf_share_layers",
)
"""Keys of ``model`` (RLlib's ``model_config`` of the default PPO RLModule) the numpy export
runs exactly."""
_ACTIVATIONS = ("tanh", "relu", "silu", "swish", "elu", "linear")
# Keyword arguments of PPOConfig.training the pipeline sets itself (or that break the export).
RESERVED_HYPERPARAMS = ("model",)


@dataclass
class RllibConfig:
    """One RLlib training run. Step counts are agent steps (every agent's step counts)."""

    algo: str = "rllib_ppo"
    """``rllib_ppo``: PPO on RLlib's new API stack (RLModule, Learner), one policy shared by
    every agent."""
    env: dict = field(default_factory=dict)
    """Options of ``swarm_env.parallel_env`` (render options excepted); resolved and saved."""
    full_radius: bool = False
    """Scale every ``vector`` action to unit length (as the SB3 path's ``full_radius``);
    saved with the export and applied at evaluation."""
    iterations: int = field(default=10, metadata={"min": 1})
    """Training iterations (``algo.train()`` calls) to run in all: the target of ``--resume``."""
    total_timesteps: int = field(default=0, metadata={"min": 0})
    """Agent steps to stop at (0: no step target); training stops at the first target met."""
    seed: int = field(default=0, metadata={"min": 0})
    """``PPOConfig.debugging(seed=...)``: torch, numpy and each env runner's environments."""
    num_env_runners: int = field(default=2, metadata={"min": 0})
    """Ray actors that step environments (0: the driver steps them itself)."""
    num_envs_per_env_runner: int = field(default=1, metadata={"min": 1})
    """Environment copies (swarms) each env runner steps."""
    hyperparams: dict = field(default_factory=dict)
    """Keyword arguments of ``PPOConfig.training`` (``lr``, ``gamma``, ``lambda_``,
    ``train_batch_size_per_learner`` (env steps), ``minibatch_size``, ``num_epochs``...)."""
    model: dict = field(default_factory=dict)
    """RLlib's ``model_config`` of the RLModule: ``fcnet_hiddens``, ``fcnet_activation``
    (``tanh``, ``relu``, ``silu``, ``elu``, ``linear``), ``head_fcnet_hiddens``,
    ``head_fcnet_activation``, ``vf_share_layers``."""
    torch_threads: int = field(default=1, metadata={"min": 1})
    """``torch.set_num_threads`` of the driver (the learner)."""
    checkpoint_every: int = field(default=10, metadata={"min": 0})
    """Iterations between checkpoints ``checkpoints/iter_<K>`` (0: only the final one)."""
    eval_every: int = field(default=0, metadata={"min": 0})
    """Agent steps between evaluations against ``random`` (0: only the final one); each runs
    after the first iteration that reaches a multiple, on the actor exported then."""
    eval_runs: int = field(default=100, metadata={"min": 1})
    """Runs of each evaluation against ``random`` (the topology study's runner)."""
    eval_rounds: int = field(default=0, metadata={"min": 0})
    """Rounds of each evaluation run (0: the environment's ``max_cycles``)."""
    eval_group: str = ""
    """Topology group of the evaluation ("": the environment's ``topology``)."""
    eval_seed: int = field(default=PAPER_SEED, metadata={"min": 0})
    """Base seed of the evaluation's starts."""
    tensorboard: bool = False
    """Log RLlib's learner and episode scalars and the CSVs' columns (``progress/*``,
    ``eval/*``: ``training.sb3.tracking``) to ``tensorboard/run_<k>/``."""
    wandb: bool = False
    """Log the same scalars, and the resolved config, to a Weights & Biases run (the ``wandb``
    extra; ``WANDB_MODE=offline`` keeps it on disk, in ``wandb/`` unless ``WANDB_DIR`` is set)."""

    def to_dict(self) -> dict[str, Any]:
        """Every field, as saved in ``config.yaml``."""
        return dataclasses.asdict(self)


MAX_ITERATIONS = 10**6
"""The most training iterations a run may ask for: a day or more at the smallest batches."""
_FIELDS = {f.name: f for f in dataclasses.fields(RllibConfig)}
_DICTS = ("env", "hyperparams", "model")
_HYPERPARAM_RULES = {
    "lr": _number(0.0, 1.0, low_open=True),
    "gamma": _number(0.0, 1.0),
    "lambda_": _number(0.0, 1.0),
    "clip_param": _number(0.0, _COEF, low_open=True),
    "vf_clip_param": _number(0.0, _COEF, low_open=True),
    "entropy_coeff": _number(0.0, _COEF),
    "vf_loss_coeff": _number(0.0, _COEF),
    "kl_coeff": _number(0.0, _COEF),
    "kl_target": _number(0.0, _COEF, low_open=True),
    "grad_clip": _optional(_number(0.0, _COEF, low_open=True)),
    "train_batch_size_per_learner": _integer(1),
    "minibatch_size": _integer(1),
    "num_epochs": _integer(1),
}
"""What the ``PPOConfig.training`` values a config may give accept (``training.sb3.rules``:
NaN and infinities refused, each in its range)."""


def _check(key: str, value: Any) -> Any:
    kind, given = type(getattr(RllibConfig(), key)), value
    if kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        low = _FIELDS[key].metadata.get("min")
        high = {
            "seed": MAX_SEED,
            "eval_seed": MAX_SEED,
            "total_timesteps": MAX_TIMESTEPS,
            "iterations": MAX_ITERATIONS,
        }.get(key, MAX_INT)
        if value > high:
            raise ConfigError(f"{key} must be an integer <= {high:,}, got {given!r}")
        if low is not None and value < low:
            raise ConfigError(f"{key} must be an integer >= {low}, got {value!r}")
    elif kind is bool and not isinstance(value, bool):
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    elif kind is str and not isinstance(value, str):
        raise ConfigError(f"{key} must be a string, got {value!r}")
    elif kind is dict:
        value = {} if value is None else value
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
    return value


def validate(cfg: RllibConfig) -> RllibConfig:
    """Check every field, the environment options and the model keys; ConfigError naming it."""
    for key in _FIELDS:
        setattr(cfg, key, _check(key, getattr(cfg, key)))
    if cfg.algo not in RLLIB_ALGOS:
        raise ConfigError(f"algo must be one of {', '.join(RLLIB_ALGOS)}; got {cfg.algo!r}")
    known = env_options({})
    for key in cfg.env:
        if key.startswith("render") or key not in known:
            names = sorted(k for k in known if not k.startswith("render"))
            raise ConfigError(
                f"env.{key}: not an option of a training environment; known: {', '.join(names)}"
            )
    from swarm_env.envs.pettingzoo import RangeOnlyDispersion

    try:
        probe = RangeOnlyDispersion(**cfg.env)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env: {err}") from None
    why = (
        "env.action_type: the RLlib backend trains continuous actions, which the numpy export runs"
    )
    check_env_use(probe, cfg.full_radius, cfg.eval_group, why)
    for key, value in cfg.model.items():
        if key not in MODEL_KEYS:
            raise ConfigError(
                f"model.{key}: not a key the numpy export runs; known: {', '.join(MODEL_KEYS)}"
            )
        if key.endswith("hiddens"):
            ok = isinstance(value, list) and all(
                isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in value
            )
            if not ok:
                raise ConfigError(f"model.{key} must be a list of layer sizes, got {value!r}")
            check_net_arch(value, f"model.{key}")
        elif key.endswith("activation") and value not in _ACTIVATIONS:
            raise ConfigError(f"model.{key} must be one of {', '.join(_ACTIVATIONS)}")
        elif key == "vf_share_layers" and not isinstance(value, bool):
            raise ConfigError("model.vf_share_layers must be true or false")
    for key in cfg.hyperparams:
        if key in RESERVED_HYPERPARAMS:
            raise ConfigError(f"hyperparams.{key}: set the network under `model:` instead")
    check_rules(cfg.hyperparams, _HYPERPARAM_RULES, "hyperparams.")
    check_threads(cfg.torch_threads)
    check_evaluation(cfg, env_options(cfg.env))
    if cfg.wandb:
        check_wandb_installed()
    return cfg


def config_algo(path: str | Path, setting: str | None, overrides=()) -> str | None:
    """The ``algo`` that ``setting`` of ``path`` (with ``--set`` overrides) names, or None when
    the file cannot say (``training.sb3.config_file.load_config`` then reports why)."""
    try:
        settings = _settings(Path(path))
        if setting is None and len(settings) == 1:
            setting = next(iter(settings))
        algo = settings.get(setting, {}).get("algo", "ppo") if setting else None
        for text in overrides:
            keys, value = parse_override(text)
            if keys == ["algo"]:
                algo = value
    except (ConfigError, ImportError, AttributeError):
        return None
    return algo if isinstance(algo, str) else None


def load_rllib_config(
    path: str | Path, setting: str | None = None, overrides: list[str] | tuple = ()
) -> tuple[RllibConfig, str]:
    """``(config, setting name)``: the validated ``RllibConfig`` of ``setting`` in ``path`` with
    the ``--set`` overrides applied; ConfigError naming the key."""
    raw, setting = read_setting(path, setting, overrides, _FIELDS, _DICTS)
    return validate(RllibConfig(**raw)), setting
