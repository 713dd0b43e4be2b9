"""A training run's config: one typed dataclass, its fields and their checks, before it starts.

``TrainConfig`` holds everything one run of ``swarm-env train`` needs; ``validate`` checks every
field, the environment options (the environment is built from them), the hyperparameters
(``training.sb3.rules``), ``imitate``, ``init`` and ``sizes``, and that the run fits in memory
(``training.sb3.sizing``). Configs are read from YAML by ``training.sb3.config_file``. Every
error is a ``ConfigError`` (a ValueError) that names the key.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
from dataclasses import dataclass, field
from typing import Any

from baselines.experiments.study_config import PAPER_SEED
from training.policy.model_file import env_options
from training.sb3.rules import (
    ConfigError,
    _integer,
    _number,
    check_env_use,
    check_hyperparams,
    check_rules,
    check_teacher,
    check_teacher_setting,
    check_threads,
    check_wandb_installed,
)
from training.sb3.sizing import check_evaluation, check_size, imitation_memory, vec_env_sizes

__all__ = ["TrainConfig", "check_imitate", "teachers", "validate"]


VEC_ENVS = ("native", "supersuit")
# Keyword arguments of the SB3 algorithm that the pipeline sets itself.
_RESERVED_HYPERPARAMS = ("policy", "env", "seed", "device", "tensorboard_log", "verbose")

MAX_TIMESTEPS = 10**12
"""The most agent steps a run may ask for (``total_timesteps``): about 100 days at 10^5 agent
steps per second, this project's throughput on one core."""
MAX_INT = 2**63 - 1
"""The largest integer any other key takes (numpy's int64)."""
MAX_SEED = 2**32 - 1
"""The largest seed: what ``numpy.random.seed`` (SB3's ``set_random_seed``) accepts."""


@dataclass
class TrainConfig:
    """Everything one training run needs. Step counts are agent steps: slots x rounds."""

    algo: str = "ppo"
    """SB3 algorithm: ``ppo`` or ``a2c`` (on-policy), ``sac`` or ``td3`` (off-policy, continuous
    actions only)."""
    env: dict = field(default_factory=dict)
    """Options of ``swarm_env.parallel_env`` (render options excepted); the vector env takes the
    same. Missing ones take the environment's defaults, and the resolved set is saved."""
    full_radius: bool = False
    """Scale every ``vector`` action to unit length: the agents always use their whole certified
    radius (the step fraction is fixed at 1, the paper's choice) and the policy picks directions
    only; a zero action still means stay. Saved with the model and applied at evaluation."""
    num_swarms: int = field(default=32, metadata={"min": 1})
    """Swarms stepped together; the vector env has ``num_swarms * n_agents`` slots."""
    sizes: list = field(default_factory=list)
    """Swarm sizes to train on at once (``[]``: ``env.n_agents`` alone): ``num_swarms`` swarms
    of each, one engine per size in one vector env (``swarm_env.envs.sb3.MixedSizeVecEnv``), all
    with the options of ``env`` but ``n_agents``. ``sorted`` observations need
    ``env.max_neighbors`` (one slot count for every size). ``env.n_agents`` stays the size the
    evaluations and the saved options use."""
    vec_env: str = "native"
    """``native`` (``swarm_env.envs.sb3.SwarmVecEnv``) or ``supersuit`` (the generic PettingZoo
    path: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``, one copy per swarm)."""
    total_timesteps: int = field(default=1_000_000, metadata={"min": 0, "max": MAX_TIMESTEPS})
    """Agent steps to train for (SB3's ``num_timesteps`` counts every slot); 0 only with
    ``imitate`` (the imitated model as it is)."""
    seed: int = field(default=0, metadata={"min": 0, "max": MAX_SEED})
    """Seeds SB3 (torch, numpy, the action space) and the swarms: same seed, same run."""
    policy: str = "MlpPolicy"
    """SB3 policy class name."""
    hyperparams: dict = field(default_factory=dict)
    """Keyword arguments of the algorithm (``learning_rate``, ``n_steps``, ``policy_kwargs``...)."""
    torch_threads: int = field(default=1, metadata={"min": 1})
    """``torch.set_num_threads``: 1 keeps runs repeatable and leaves a core to the env."""
    log_every: int = field(default=50_000, metadata={"min": 1})
    """Agent steps between rows of ``progress.csv``."""
    checkpoint_every: int = field(default=500_000, metadata={"min": 0})
    """Agent steps between checkpoints in ``checkpoints/`` (0: none but the final model); each
    is taken at the first rollout boundary after a multiple, so a resumed run steps in the same
    rollouts as an uninterrupted one."""
    eval_every: int = field(default=0, metadata={"min": 0})
    """Agent steps between evaluations against ``random`` (0: only the final one)."""
    eval_runs: int = field(default=100, metadata={"min": 1})
    """Runs of each evaluation (the topology study's runner, paired against ``random``)."""
    eval_rounds: int = field(default=0, metadata={"min": 0})
    """Rounds of each evaluation run (0: the environment's ``max_cycles``)."""
    eval_group: str = ""
    """Topology group of the evaluations ("": the environment's ``topology``)."""
    eval_seed: int = field(default=PAPER_SEED, metadata={"min": 0, "max": MAX_SEED})
    """Base seed of the evaluations: its starts are drawn apart from the training swarms'."""
    init: str = ""
    """Start the networks from a trained model's weights instead of at random (a curriculum's
    next stage): a shipped model's name (``any-n``), a ``model.zip`` or a training folder (its
    ``model.zip``); "" starts fresh. Only the weights are read, without unpickling anything,
    and every one must match this config's network by name and shape; the optimiser, the
    step count and the seeds start anew."""
    imitate: dict = field(default_factory=dict)
    """Before any step of ``algo``, fit the actor to a range-only teacher by DAgger
    (``training.sb3.imitation``): ``{teacher: probe, iterations: 4, rounds: 200, epochs: 4,
    learning_rate: 1e-3, batch_size: 4096}``, missing keys at those values; ``{}``: none. A
    resumed run does not imitate again."""
    guide: dict = field(default_factory=dict)
    """During PPO, keep the actor near a range-only teacher and slow (``training.sb3.guide``):
    ``{teacher: probe, bc_coef: 1.0, bc_anneal: 0, bc_batch_size: 4096, actor_learning_rate:
    null, critic_warmup: 0}``, missing keys at those values; ``{}``: plain PPO."""
    tensorboard: bool = False
    """Log SB3's scalars and ours (``progress/*``, ``eval/*``: ``training.sb3.tracking``) to
    ``tensorboard/`` (tensorboard is in the ``train`` extra; without it, a note and no log)."""
    wandb: bool = False
    """Log the same scalars, and the resolved config, to a Weights & Biases run (the ``wandb``
    extra; ``WANDB_MODE=offline`` keeps it on disk, in ``wandb/`` unless ``WANDB_DIR`` is set)."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
_TYPES = {
    "algo": str,
    "env": dict,
    "full_radius": bool,
    "num_swarms": int,
    "sizes": list,
    "vec_env": str,
    "total_timesteps": int,
    "seed": int,
    "policy": str,
    "hyperparams": dict,
    "torch_threads": int,
    "log_every": int,
    "checkpoint_every": int,
    "eval_every": int,
    "eval_runs": int,
    "eval_rounds": int,
    "eval_group": str,
    "eval_seed": int,
    "init": str,
    "imitate": dict,
    "guide": dict,
    "tensorboard": bool,
    "wandb": bool,
}


def _check_value(key: str, value: Any) -> Any:
    kind, given = _TYPES[key], value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)  # 4e6 in YAML
            else:
                raise ConfigError(f"{key} must be an integer, got {value!r}")
        low, high = _FIELDS[key].metadata.get("min"), _FIELDS[key].metadata.get("max")
        if high is not None and low is not None and not low <= value <= high:
            raise ConfigError(f"{key} must be an integer in [{low}, {high:,}], got {given!r}")
        if value > MAX_INT:
            raise ConfigError(f"{key} must be an integer <= 2**63 - 1, got {given!r}")
        if low is not None and value < low:
            raise ConfigError(f"{key} must be an integer >= {low}, got {given!r}")
    elif kind is bool and not isinstance(value, bool):
        raise ConfigError(f"{key} must be true or false, got {value!r}")
    elif kind is str and not isinstance(value, str):
        raise ConfigError(f"{key} must be a string, got {value!r}")
    elif kind is list:
        value = [] if value is None else value
        bad = not isinstance(value, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 2 for n in value
        )
        if bad or len(set(value)) != len(value):
            raise ConfigError(f"{key} must be a list of distinct integers >= 2, got {value!r}")
    elif kind is dict:
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
    return value


def validate(cfg: TrainConfig) -> TrainConfig:
    """Check every field, the environment options and the hyperparameter names, and that
    ``wandb`` imports when ``wandb`` is on; ConfigError."""
    from training.policy.model_file import ALGORITHMS, algorithm_class

    for key in _FIELDS:
        setattr(cfg, key, _check_value(key, getattr(cfg, key)))
    if cfg.algo not in ALGORITHMS:
        raise ConfigError(f"algo must be one of {', '.join(ALGORITHMS)}; got {cfg.algo!r}")
    if cfg.vec_env not in VEC_ENVS:
        raise ConfigError(f"vec_env must be one of {', '.join(VEC_ENVS)}; got {cfg.vec_env!r}")
    known = env_options({})
    for key in cfg.env:
        if key.startswith("render"):
            raise ConfigError(f"env.{key}: training environments do not render")
        if key not in known:
            raise ConfigError(
                f"env.{key}: unknown environment option; known: {', '.join(sorted(known))}"
            )
        value, default = cfg.env[key], known[key]
        integer = isinstance(default, int) and not isinstance(default, bool)
        if (integer or key == "max_neighbors") and isinstance(value, float) and value.is_integer():
            cfg.env[key] = int(value)  # n_agents: 1e3 is the integer a person means
    from swarm_env.envs.pettingzoo import RangeOnlyDispersion

    try:
        probe = RangeOnlyDispersion(**cfg.env)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env: {err}") from None
    _check_sizes(cfg)
    continuous = f"algo {cfg.algo!r} needs continuous actions"
    needed = continuous if ALGORITHMS[cfg.algo].continuous_only else None
    check_env_use(probe, cfg.full_radius, cfg.eval_group, needed)
    _check_init(cfg.init)
    check_hyperparams(cfg.hyperparams, cfg.algo)  # policy_kwargs a mapping, from here on
    extractor = (cfg.hyperparams.get("policy_kwargs") or {}).get("features_extractor_class")
    if extractor is not None:
        from training.inputs import EXTRACTORS

        key = "hyperparams.policy_kwargs.features_extractor_class"
        if extractor not in EXTRACTORS:
            raise ConfigError(f"{key} must be one of {', '.join(EXTRACTORS)}; got {extractor!r}")
        from swarm_env.task.observations import encoding_class

        encoding = encoding_class(cfg.env.get("obs_mode", "sorted"))
        if encoding is None or not encoding.neighbour_set or cfg.env.get("history", 0) < 1:
            raise ConfigError(f"{key} {extractor} needs env.obs_mode 'sorted' and env.history >= 1")
    params = inspect.signature(algorithm_class(cfg.algo).__init__).parameters
    accepted = [p for p in params if p not in ("self", *_RESERVED_HYPERPARAMS)]
    for key in cfg.hyperparams:
        if key in _RESERVED_HYPERPARAMS:
            raise ConfigError(f"hyperparams.{key} is set by the pipeline; remove it")
        if key not in params:
            raise ConfigError(
                f"hyperparams.{key}: not a parameter of {cfg.algo.upper()}; "
                f"known: {', '.join(accepted)}"
            )
    if cfg.imitate:
        cfg.imitate = check_imitate(cfg, probe)
    elif cfg.total_timesteps == 0:
        raise ConfigError("total_timesteps must be >= 1 (0 only with imitate), got 0")
    if cfg.guide:
        from training.sb3.guide import check_guide

        cfg.guide = check_guide(cfg, teachers(), probe.options)
    check_threads(cfg.torch_threads)
    check_size(cfg, probe, params)
    check_evaluation(cfg, env_options(cfg.env))
    if cfg.wandb:
        check_wandb_installed()
    return cfg


IMITATE_DEFAULTS = {
    "teacher": "probe",
    "iterations": 4,
    "rounds": 200,
    "epochs": 4,
    "learning_rate": 1e-3,
    "batch_size": 4096,
}
"""The keys of ``imitate`` and the values a missing one takes."""

_IMITATE_RULES = {
    "iterations": _integer(1, 100),
    "rounds": _integer(1, 100_000),
    "epochs": _integer(1, 1000),
    "learning_rate": _number(0.0, 1.0, low_open=True),
    "batch_size": _integer(1),
}


def teachers() -> list[str]:
    """Names ``imitate.teacher`` accepts: the registered baselines with ``window_requests``
    (their next request from an observation window alone; ``training.sb3.imitation``)."""
    from baselines.policies import POLICIES

    return [name for name, cls in POLICIES.items() if hasattr(cls, "window_requests")]


def check_imitate(cfg, env) -> dict[str, Any]:
    """``cfg.imitate`` with its defaults filled in; ConfigError naming the key it refuses, what
    the rest of the config must be for the teacher to label its observations, or that the
    labels of the training agents (``env``: the environment of ``cfg.env``) would not fit in
    memory."""
    given = cfg.imitate
    unknown = sorted(set(given) - set(IMITATE_DEFAULTS))
    if unknown:
        raise ConfigError(
            f"imitate.{unknown[0]}: unknown key; known: {', '.join(IMITATE_DEFAULTS)}"
        )
    spec = {**IMITATE_DEFAULTS, **given}
    check_teacher("imitate", spec["teacher"], teachers())
    check_rules(spec, _IMITATE_RULES, "imitate.")
    if cfg.algo not in ("ppo", "a2c"):
        raise ConfigError(f"imitate: fits the Gaussian actor of ppo or a2c, not {cfg.algo!r}")
    check_teacher_setting("imitate", spec["teacher"], env.options, cfg.full_radius)
    from swarm_env.memory import check_fits

    obs_size, _, slots = vec_env_sizes(cfg, env)
    try:
        check_fits(
            imitation_memory(spec, slots, obs_size, env.options.dim),
            f"imitate with iterations {spec['iterations']} and rounds {spec['rounds']}",
        )
    except ValueError as err:
        raise ConfigError(f"imitate: {err}") from None
    return spec


def _check_init(spec: str) -> None:
    """``init``: "" or a model as ``--policy`` names one: a shipped model's name, or a path (a
    ``/`` or a ``.zip`` suffix; ``baselines.policies.names_a_path``). A bare name is never a
    folder of the working directory: ConfigError, saying ``did you mean ./NAME`` where there is
    one."""
    from baselines.policies import names_a_path, shipped_models

    if not spec or names_a_path(spec):
        return
    shipped = shipped_models()
    if spec in shipped:
        return
    here = f"; did you mean ./{spec} (a file or folder here)?" if os.path.lexists(spec) else ""
    raise ConfigError(
        f"init: {spec!r} is not a shipped model ({', '.join(shipped) or 'none installed'}); a "
        f"trained model is given by its path (./{spec}, DIR/model.zip){here}"
    )


def _check_sizes(cfg: TrainConfig) -> None:
    """``sizes``: the native vector env, one observation size for all, each size valid."""
    if not cfg.sizes:
        return
    from swarm_env.envs.pettingzoo import RangeOnlyDispersion

    if cfg.vec_env != "native":
        raise ConfigError("sizes: swarms of several sizes need vec_env 'native'")
    from swarm_env.task.observations import encoding_class

    encoding = encoding_class(cfg.env.get("obs_mode", "sorted"))
    sized_by_slots = encoding is not None and "max_neighbors" in encoding.size_options
    if sized_by_slots and cfg.env.get("max_neighbors") is None:
        raise ConfigError("sizes: set env.max_neighbors (one slot count for every size)")
    for n in cfg.sizes:
        try:
            RangeOnlyDispersion(**dict(cfg.env, n_agents=n))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"sizes: n_agents={n}: {err}") from None
