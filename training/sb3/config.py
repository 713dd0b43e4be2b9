"""Training configurations: one typed dataclass, YAML files keyed by setting, ``--set`` overrides.

A config file (rl-zoo style, ``training/configs/ppo.yaml``) maps setting names to configs::

    sparse-n10:            # a setting: the environment options and the algorithm's
      algo: ppo            # hyperparameters that train on it, side by side
      total_timesteps: 4000000
      env: {n_agents: 10, topology: sparse, history: 2}
      hyperparams: {n_steps: 32, learning_rate: 3.0e-4}

A file that is one config (its top level has ``algo`` or another field) is a single setting named
after the file. ``--set key=value`` overrides any field after loading; dotted keys reach into
``env`` and ``hyperparams`` (``--set env.history=1 --set hyperparams.gamma=0.99``), values are
read as YAML (``[64, 64]``, ``true``, ``3e-4``). Every error is a ``ConfigError`` (a ValueError)
that names the key.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.study import PAPER_SEED
from training.policy.model_file import env_options

__all__ = ["ConfigError", "TrainConfig", "env_options", "load_config", "parse_override"]


class ConfigError(ValueError):
    """A config key that does not exist, or a value it does not accept; names the key."""


VEC_ENVS = ("native", "supersuit")
# Keyword arguments of the SB3 algorithm that the pipeline sets itself.
_RESERVED_HYPERPARAMS = ("policy", "env", "seed", "device", "tensorboard_log", "verbose")

MAX_CONFIG_BYTES = 1 << 20
"""The largest config file read (1 MiB; ours are a few KiB): a larger one is refused unread."""
MAX_TIMESTEPS = 10**12
"""The most agent steps a run may ask for (``total_timesteps``): about 100 days at 10^5 agent
steps per second, this project's throughput on one core."""
MAX_INT = 2**63 - 1
"""The largest integer any other key takes (numpy's int64)."""
MAX_INT_CHARS = 64
"""The longest integer a config may write (digits, or ``0x``/``0b`` and their digits): every key
takes at most ``MAX_INT``, 19 digits (64 in binary); a longer one is refused as it is read."""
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
    "algo": str, "env": dict, "full_radius": bool, "num_swarms": int, "sizes": list,
    "vec_env": str,
    "total_timesteps": int, "seed": int, "policy": str, "hyperparams": dict,
    "torch_threads": int, "log_every": int, "checkpoint_every": int, "eval_every": int,
    "eval_runs": int, "eval_rounds": int, "eval_group": str, "eval_seed": int,
    "init": str, "imitate": dict, "tensorboard": bool, "wandb": bool,
}  # fmt: skip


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
    if ALGORITHMS[cfg.algo].continuous_only and cfg.env.get("action_type", "vector") == "discrete":
        raise ConfigError(
            f"algo {cfg.algo!r} needs continuous actions: env.action_type 'vector' or 'angle'"
        )
    if cfg.full_radius and cfg.env.get("action_type", "vector") != "vector":
        raise ConfigError("full_radius applies to env.action_type 'vector' (the others use it)")
    if cfg.eval_group:
        from swarm_env.task.topologies import TOPOLOGIES

        if cfg.eval_group not in TOPOLOGIES:
            raise ConfigError(
                f"eval_group must be one of {', '.join(TOPOLOGIES)} or empty; "
                f"got {cfg.eval_group!r}"
            )
    elif cfg.env.get("topology", "sparse") not in ("complete", "path", "sparse", "medium", "dense"):
        raise ConfigError("eval_group: set it when env.topology is not a single named group")
    _check_init(cfg.init)
    check_hyperparams(cfg.hyperparams, cfg.algo)  # policy_kwargs a mapping, from here on
    extractor = (cfg.hyperparams.get("policy_kwargs") or {}).get("features_extractor_class")
    if extractor is not None:
        from training.features import EXTRACTORS

        key = "hyperparams.policy_kwargs.features_extractor_class"
        if extractor not in EXTRACTORS:
            raise ConfigError(f"{key} must be one of {', '.join(EXTRACTORS)}; got {extractor!r}")
        if cfg.env.get("obs_mode", "sorted") != "sorted" or cfg.env.get("history", 0) < 1:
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
    check_threads(cfg.torch_threads)
    check_size(cfg, probe, params)
    check_evaluation(cfg, env_options(cfg.env))
    if cfg.wandb:
        check_wandb_installed()
    return cfg


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_threads(threads: int, key: str = "torch_threads") -> None:
    """ConfigError unless ``threads`` is at most the usable cores (torch crashes far above)."""
    cores = usable_cores()
    if threads > cores:
        raise ConfigError(
            f"{key} must be an integer in [1, {cores}] (the cores this machine lets the run "
            f"use), got {threads!r}"
        )


def _real(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(low: float, high: float = math.inf, low_open=False, high_open=False):
    """A rule: a finite real number in the interval (the brackets as given)."""
    lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
    text = (
        f"a finite number in {lo}{low:g}, {high:g}{hi}"
        if math.isfinite(high)
        else (f"a finite number {'>' if low_open else '>='} {low:g}")
    )

    def check(value: Any) -> str | None:
        if not _real(value) or not math.isfinite(value):
            return text
        if (
            value < low
            or (low_open and value == low)
            or value > high
            or (high_open and value == high)
        ):
            return text
        return None

    return check


def _integer(low: int, high: int = 2**31 - 1):
    def check(value: Any) -> str | None:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
            return f"an integer in [{low}, {high:,}]"
        return None

    check.integer = True
    return check


def _optional(rule):
    def check(value: Any) -> str | None:
        if value is None:
            return None
        reason = rule(value)
        return None if reason is None else f"null or {reason}"

    return check


def _boolean(value: Any) -> str | None:
    return None if isinstance(value, bool) else "true or false"


def _ent_coef(value: Any) -> str | None:  # SAC: "auto", "auto_<initial value>" or a number
    allowed = "'auto', 'auto_<initial value in (0, 1e6]>' or a finite number in [0, 1e+06]"
    if isinstance(value, str):
        head, _, initial = value.partition("_")
        if head != "auto":
            return allowed
        if not initial:
            return None
        try:
            start = float(initial)
        except ValueError:
            return allowed
        return None if 0.0 < start <= _COEF else allowed
    return None if _number(0.0, _COEF)(value) is None else allowed


def _train_freq(value: Any) -> str | None:  # SAC, TD3: n, or [n, "step" | "episode"]
    if isinstance(value, list) and len(value) == 2 and value[1] in ("step", "episode"):
        value = value[0]
    reason = _integer(1)(value)
    return None if reason is None else "an integer >= 1 or [n, 'step' | 'episode']"


_COEF = 1e6
"""The largest coefficient or clip a config may give: far above any useful one, far below where
torch's float32 overflows (``clip_range: 1e308`` ended in an overflow after training started)."""

_HYPERPARAM_RULES = {
    "learning_rate": _number(0.0, 1.0, low_open=True),
    "gamma": _number(0.0, 1.0),
    "gae_lambda": _number(0.0, 1.0),
    "clip_range": _number(0.0, _COEF, low_open=True),
    "clip_range_vf": _optional(_number(0.0, _COEF, low_open=True)),
    "vf_coef": _number(0.0, _COEF),
    "max_grad_norm": _number(0.0, _COEF, low_open=True),
    "target_kl": _optional(_number(0.0, _COEF, low_open=True)),
    "tau": _number(0.0, 1.0, low_open=True),
    "target_policy_noise": _number(0.0, _COEF),
    "target_noise_clip": _number(0.0, _COEF),
    "rms_prop_eps": _number(0.0, 1.0, low_open=True),
    "n_steps": _integer(1),
    "batch_size": _integer(1),
    "n_epochs": _integer(1),
    "buffer_size": _integer(1),
    "learning_starts": _integer(0),
    "gradient_steps": _integer(-1),
    "policy_delay": _integer(1),
    "sde_sample_freq": _integer(-1),
    "stats_window_size": _integer(1),
    "target_update_interval": _integer(1),
    "train_freq": _train_freq,
    "normalize_advantage": _boolean,
    "use_sde": _boolean,
    "use_rms_prop": _boolean,
    "use_sde_at_warmup": _boolean,
    "optimize_memory_usage": _boolean,
}
"""What each SB3 hyperparameter accepts from a config (a rule returns what is allowed, or None
when the value is allowed); ``ent_coef`` depends on the algorithm (SAC's may be ``"auto"``)."""

MAX_NET_PARAMETERS = 10**9
"""The most weights a ``net_arch`` may ask for (4 GiB of float32, before the optimiser's copies)."""


def check_rules(values: dict, rules: dict, prefix: str) -> None:
    """ConfigError naming the first key of ``values`` that its rule in ``rules`` refuses (keys
    without a rule pass); integer settings written as floats become integers in place."""
    for key, value in values.items():
        rule = rules.get(key)
        reason = None if rule is None else rule(value)
        if reason is not None:
            raise ConfigError(f"{prefix}{key} must be {reason}, got {value!r}")
        if getattr(rule, "integer", False) and isinstance(value, float):
            values[key] = int(value)


def check_hyperparams(hyperparams: dict, algo: str) -> None:
    """ConfigError naming the first hyperparameter whose value SB3 would not train with: NaN,
    infinite or out of its range (``gamma`` in [0, 1], ``learning_rate`` > 0, ...), or a
    ``policy_kwargs.net_arch`` that is not a list of positive layer widths (or one per head).
    An integer setting written as a float (``n_steps: 2e3``) becomes the integer."""
    ent_coef = _ent_coef if algo == "sac" else _number(0.0, _COEF)
    check_rules(hyperparams, dict(_HYPERPARAM_RULES, ent_coef=ent_coef), "hyperparams.")
    if algo == "ppo" and hyperparams.get("normalize_advantage", True):
        if hyperparams.get("batch_size", 64) < 2:  # SB3 asserts it: advantages of one sample
            raise ConfigError(
                "hyperparams.batch_size must be >= 2 with normalize_advantage (PPO normalises "
                "the advantages of each batch), got 1"
            )
    kwargs = hyperparams.get("policy_kwargs")
    if kwargs is None:
        return
    if not isinstance(kwargs, dict):
        raise ConfigError(f"hyperparams.policy_kwargs must be a mapping, got {kwargs!r}")
    if "net_arch" in kwargs:
        check_net_arch(kwargs["net_arch"], "hyperparams.policy_kwargs.net_arch")


def check_net_arch(arch: Any, key: str) -> None:
    """ConfigError unless ``arch`` is a list of layer widths, or a mapping of head names to such
    lists, with at most ``MAX_NET_PARAMETERS`` weights between consecutive layers."""
    heads = arch if isinstance(arch, dict) else {"": arch}
    for head, widths in heads.items():
        ok = isinstance(widths, list) and all(
            isinstance(w, int) and not isinstance(w, bool) and 1 <= w <= 2**20 for w in widths
        )
        if not ok:
            raise ConfigError(
                f"{key} must be a list of layer widths in [1, {2**20:,}] (or a mapping of heads "
                f"to such lists), got {arch!r}"
            )
        weights = sum(a * b for a, b in zip(widths, widths[1:], strict=False))
        if weights > MAX_NET_PARAMETERS:
            raise ConfigError(
                f"{key}{'.' + head if head else ''}: {widths} holds {weights:,} weights between "
                f"its layers, more than {MAX_NET_PARAMETERS:,} (4 GiB); use smaller layers"
            )


IMITATE_DEFAULTS = {
    "teacher": "probe", "iterations": 4, "rounds": 200, "epochs": 4, "learning_rate": 1e-3,
    "batch_size": 4096,
}  # fmt: skip
"""The keys of ``imitate`` and the values a missing one takes."""

_IMITATE_RULES = {
    "iterations": _integer(1, 100), "rounds": _integer(1, 100_000), "epochs": _integer(1, 1000),
    "learning_rate": _number(0.0, 1.0, low_open=True), "batch_size": _integer(1),
}  # fmt: skip


def teachers() -> list[str]:
    """Names ``imitate.teacher`` accepts: the registered baselines with ``window_requests``
    (their next request from an observation window alone; ``training.sb3.imitation``)."""
    from baselines.policies import POLICIES

    return [name for name, cls in POLICIES.items() if hasattr(cls, "window_requests")]


def imitation_memory(spec: dict, slots: int, obs_size: int, dim: int) -> int:
    """Bytes the labels of ``spec`` hold at most: ``iterations`` rollouts of ``rounds`` rounds of
    ``slots`` agents, each an observation, a target and a weight in float32, twice over while
    the newest rollout is joined to the others."""
    return 2 * spec["iterations"] * spec["rounds"] * slots * (obs_size + dim + 1) * 4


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
    if spec["teacher"] not in teachers():
        raise ConfigError(
            f"imitate.teacher must be one of {', '.join(teachers())}, got {spec['teacher']!r}"
        )
    check_rules(spec, _IMITATE_RULES, "imitate.")
    if cfg.algo not in ("ppo", "a2c"):
        raise ConfigError(f"imitate: fits the Gaussian actor of ppo or a2c, not {cfg.algo!r}")
    options = env.options
    dim = options.dim
    if options.obs_mode != "sorted" or options.history < 2 * dim:
        raise ConfigError(
            f"imitate: teacher {spec['teacher']!r} reads sorted observations with env.history "
            f">= {2 * dim} (a cycle of its probes)"
        )
    if options.action_type != "vector" or cfg.full_radius:
        raise ConfigError(
            "imitate: the teacher's probes are short requests; it needs env.action_type "
            "'vector' and full_radius false"
        )
    from swarm_env.memory import check_fits

    obs_size, _, slots = vec_env_sizes(cfg, env)
    try:
        check_fits(
            imitation_memory(spec, slots, obs_size, dim),
            f"imitate with iterations {spec['iterations']} and rounds {spec['rounds']}",
        )
    except ValueError as err:
        raise ConfigError(f"imitate: {err}") from None
    return spec


def check_evaluation(cfg, options: dict) -> None:
    """ConfigError naming ``eval_runs`` / ``eval_rounds`` if the evaluations (the policy's runs
    and ``random``'s, kept together) would not fit in the memory available, or the study
    refuses them (what ``run_logs.Evaluator`` builds, checked before any training)."""
    from baselines.study import StudyConfig, study_memory
    from swarm_env.memory import check_fits
    from swarm_env.sim.dynamics import Dynamics

    try:
        study = StudyConfig(
            n_agents=options["n_agents"], runs=cfg.eval_runs,
            rounds=cfg.eval_rounds or options["max_cycles"],
            groups=(cfg.eval_group or options["topology"],), seed=cfg.eval_seed,
            dim=options["dim"], dynamics=Dynamics.from_options(options),
        )  # fmt: skip
        check_fits(
            study_memory(study, 1, studies=2),
            f"the evaluations with eval_runs {cfg.eval_runs} and eval_rounds {study.rounds}",
        )
    except ValueError as err:
        raise ConfigError(f"eval_runs / eval_rounds: {err}") from None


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
    if cfg.env.get("obs_mode", "sorted") == "sorted" and cfg.env.get("max_neighbors") is None:
        raise ConfigError("sizes: set env.max_neighbors (one slot count for every size)")
    for n in cfg.sizes:
        try:
            RangeOnlyDispersion(**dict(cfg.env, n_agents=n))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"sizes: n_agents={n}: {err}") from None


def slot_counts(cfg: TrainConfig, n_agents: int) -> list[tuple[int, int]]:
    """``(swarms, n)`` of each part of the training vector env: ``num_swarms`` of each size."""
    return [(cfg.num_swarms, n) for n in (cfg.sizes or [n_agents])]


def vec_env_sizes(cfg: TrainConfig, env) -> tuple[int, list[tuple[int, int]], int]:
    """``(observation length, slot_counts, slots)`` of the training vector env of ``cfg``
    (``env``: the environment of ``cfg.env``)."""
    obs = math.prod(env.observation_space(env.possible_agents[0]).shape)
    parts = slot_counts(cfg, len(env.possible_agents))
    return obs, parts, sum(b * n for b, n in parts)


def check_wandb_installed() -> None:
    """ConfigError naming the wandb extra when ``wandb: true`` but wandb does not import."""
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise ConfigError(
            "wandb: true needs the wandb package (the wandb extra): "
            "pip install -c constraints.txt -e '.[wandb]'"
        ) from None


def training_memory(cfg: TrainConfig, env, params) -> int:
    """Estimated bytes a training run of ``cfg`` holds: SB3's buffer and the vector env.

    On-policy (PPO, A2C): the rollout buffer, ``n_steps x slots`` rows of the observation, the
    action and six float32 scalars. Off-policy (SAC, TD3): the replay buffer, ``buffer_size``
    rows (at least one per slot) of two observations, the action and three scalars. The vector
    env: per slot a few float32 copies of its observation and its position, per swarm a few
    ``n x n`` float64 range matrices. ``params``: the algorithm's signature parameters (defaults).
    """
    import numpy as np

    obs, parts, slots = vec_env_sizes(cfg, env)
    act = max(1, int(np.prod(env.action_space(env.possible_agents[0]).shape)))
    dim = env.options.dim

    def setting(name: str, fallback: int) -> int:
        value = cfg.hyperparams.get(name, getattr(params.get(name), "default", fallback))
        return int(value) if isinstance(value, int | float) else fallback

    from training.policy.model_file import ALGORITHMS

    if ALGORITHMS[cfg.algo].on_policy:
        buffer = setting("n_steps", 2048) * slots * (obs + act + 6) * 4
    else:
        buffer = max(setting("buffer_size", 1_000_000), slots) * (2 * obs + act + 3) * 4
    vec_env = slots * (4 * obs * 4 + 2 * dim * 8) + sum(b * n * n * 8 * 4 for b, n in parts)
    return int(buffer + vec_env)


def check_size(cfg: TrainConfig, env, params) -> None:
    """ConfigError naming ``num_swarms`` if the run would not fit in the memory available."""
    from swarm_env.memory import available_bytes, format_bytes

    needed, free = training_memory(cfg, env, params), available_bytes()
    if needed > free:
        raise ConfigError(
            f"num_swarms: {cfg.num_swarms:,} swarms of {len(env.possible_agents)} agents would "
            f"need about {format_bytes(needed)} of memory ({cfg.algo.upper()}'s buffer and the "
            f"vector env), but only {format_bytes(free)} is available; lower num_swarms"
        )


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> ``(["a", "b"], value)``, the value read as YAML."""
    import yaml

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set expects key=value, got {text!r}")
    try:
        value = yaml.load(raw, Loader=_loader())  # a SafeLoader: builds plain data only
    except ConfigError as err:
        raise ConfigError(f"--set {key}: {err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {key}: cannot read {raw!r}: {_one_line(err)}") from None
    if isinstance(value, str):  # YAML 1.1 reads 3e-4 as a string
        try:
            value = float(value)
        except ValueError:
            pass
    return key.strip().split("."), value


_FLOAT = re.compile(
    r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?"
    r"|[0-9][0-9_]*[eE][-+]?[0-9]+)$"
)
"""A float as YAML 1.2 and a person read it: ``3e-4``, ``4.8e2``, ``1E6`` as well as YAML 1.1's
``3.0e-4`` (which alone PyYAML's resolver takes for a number; ``3e-4`` would be a string)."""


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


@functools.cache
def _loader():
    """A ``yaml.SafeLoader`` (plain data only, nothing constructed or run) that reads ``3e-4``
    as a float and refuses a mapping that repeats a key, and aliases (a config needs none; an
    alias bomb expands into copies when the config is copied)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def compose_node(self, parent, index):
            if self.check_event(yaml.AliasEvent):
                mark = self.peek_event().start_mark
                raise ConfigError(f"line {mark.line + 1}: YAML aliases (*name) are not accepted")
            return super().compose_node(parent, index)

        def construct_mapping(self, node, deep=False):
            self.flatten_mapping(node)
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    repeated = key in seen
                    seen.add(key)
                except TypeError:  # an unhashable key: the constructor's own error follows
                    break
                if repeated:
                    line = key_node.start_mark.line + 1
                    raise ConfigError(f"line {line}: key {key!r} appears twice in one mapping")
            return super().construct_mapping(node, deep=deep)

        def construct_yaml_int(self, node):
            # Python turns no text of over 4300 digits into an int (a ValueError of its own, a
            # traceback); a config key takes at most 2**63 - 1, 19 digits. A longer integer is
            # refused here, before it is converted (and it is never echoed whole).
            text = str(node.value).replace("_", "").lstrip("+-")
            if len(text) > MAX_INT_CHARS:
                line = node.start_mark.line + 1
                size = f"{len(text)} {'digits' if text.isdigit() else 'characters'}"
                raise ConfigError(
                    f"line {line}: an integer of {size}; no config key takes one beyond "
                    f"{MAX_INT:,} ({len(str(MAX_INT))} digits)"
                )
            return super().construct_yaml_int(node)

    Loader.add_constructor("tag:yaml.org,2002:int", Loader.construct_yaml_int)
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, Loader.construct_mapping)
    return Loader


def read_yaml(path: Path) -> Any:
    """The YAML file ``path`` as data (``_loader``); ConfigError naming the file if it is
    missing, larger than ``MAX_CONFIG_BYTES``, not UTF-8 text or not valid YAML."""
    import yaml

    if not path.is_file():
        what = "is not a regular file" if path.exists() else "does not exist"
        raise ConfigError(f"config file {path} {what}")
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_CONFIG_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"config file {path} cannot be read: {err.strerror or err}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"config file {path} is larger than {MAX_CONFIG_BYTES // 1024} KiB; a config is a "
            "few KiB of YAML"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"config file {path} is not UTF-8 text") from None
    try:
        return yaml.load(text, Loader=_loader())
    except ConfigError as err:
        raise ConfigError(f"config file {path}: {err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path} is not valid YAML: {_one_line(err)}") from None
    except RecursionError:
        raise ConfigError(f"config file {path} nests too deeply") from None


def _settings(path: Path) -> dict[str, dict]:
    data = read_yaml(path)
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"config file {path} must hold a mapping of settings (or one config)")
    if any(key in _FIELDS for key in data):
        return {path.stem: data}
    for name, value in data.items():
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: setting {name!r} must be a mapping of config keys")
    return data


def read_setting(
    path: str | Path, setting: str | None, overrides, fields, mappings
) -> tuple[dict, str]:
    """``(raw, setting name)``: the keys of ``setting`` in the config file ``path`` (optional if
    it holds one) with the ``--set`` overrides applied, dotted keys reaching into the fields
    named in ``mappings``; ConfigError for an unknown setting or a key not in ``fields``. The
    one reader of every backend's config files (SB3 here, RLlib in ``training.rllib.config``)."""
    path = Path(path)
    settings = _settings(path)
    if setting is None:
        if len(settings) != 1:
            raise ConfigError(
                f"{path} holds settings {', '.join(settings)}; choose one with --setting"
            )
        setting = next(iter(settings))
    if setting not in settings:
        raise ConfigError(f"{path} has no setting {setting!r}; it has {', '.join(settings)}")
    raw = {k: (dict(v) if isinstance(v, dict) else v) for k, v in settings[setting].items()}
    for text in overrides:
        keys, value = parse_override(text)
        if keys[0] not in fields:
            raise ConfigError(f"unknown config key {'.'.join(keys)!r} (--set)")
        if len(keys) == 1:
            raw[keys[0]] = value
            continue
        if keys[0] not in mappings:
            raise ConfigError(f"--set {'.'.join(keys)}: {keys[0]} is not a mapping")
        node = raw.setdefault(keys[0], {}) or {}
        raw[keys[0]] = node
        for k in keys[1:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    for key in raw:
        if key not in fields:
            raise ConfigError(
                f"unknown config key {key!r} in setting {setting!r}; known: {', '.join(fields)}"
            )
    return raw, setting


def load_config(
    path: str | Path, setting: str | None = None, overrides: list[str] | tuple = ()
) -> tuple[TrainConfig, str]:
    """The validated config of ``setting`` in ``path`` (optional if it holds one) with overrides.

    Returns ``(config, setting name)``; ConfigError names the offending key.
    """
    mappings = {name for name in _FIELDS if _TYPES[name] is dict}
    raw, setting = read_setting(path, setting, overrides, _FIELDS, mappings)
    cfg = TrainConfig(**{k: v for k, v in raw.items()})
    return validate(cfg), setting
