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
import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.study import PAPER_SEED
from training.model_file import env_options

__all__ = ["ConfigError", "TrainConfig", "env_options", "load_config", "parse_override"]


class ConfigError(ValueError):
    """A config key that does not exist, or a value it does not accept; names the key."""


VEC_ENVS = ("native", "supersuit")
# Keyword arguments of the SB3 algorithm that the pipeline sets itself.
_RESERVED_HYPERPARAMS = ("policy", "env", "seed", "device", "tensorboard_log", "verbose")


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
    of each, one engine per size in one vector env (``swarm_env.sb3.MixedSizeVecEnv``), all
    with the options of ``env`` but ``n_agents``. ``sorted`` observations need
    ``env.max_neighbors`` (one slot count for every size). ``env.n_agents`` stays the size the
    evaluations and the saved options use."""
    vec_env: str = "native"
    """``native`` (``swarm_env.vec_env.SwarmVecEnv``) or ``supersuit`` (the generic PettingZoo
    path: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``, one copy per swarm)."""
    total_timesteps: int = field(default=1_000_000, metadata={"min": 1})
    """Agent steps to train for (SB3's ``num_timesteps`` counts every slot)."""
    seed: int = field(default=0, metadata={"min": 0})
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
    eval_seed: int = field(default=PAPER_SEED, metadata={"min": 0})
    """Base seed of the evaluations: its starts are drawn apart from the training swarms'."""
    tensorboard: bool = False
    """Log SB3's scalars and ours (``progress/*``, ``eval/*``: ``training.tracking``) to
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
    "tensorboard": bool, "wandb": bool,
}  # fmt: skip


def _check_value(key: str, value: Any) -> Any:
    kind = _TYPES[key]
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)  # 4e6 in YAML
            else:
                raise ConfigError(f"{key} must be an integer, got {value!r}")
        low = _FIELDS[key].metadata.get("min")
        if low is not None and value < low:
            raise ConfigError(f"{key} must be an integer >= {low}, got {value!r}")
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
    from training.model_file import ALGORITHMS, algorithm_class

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
    from swarm_env.dispersion import RangeOnlyDispersion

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
        from swarm_env.topologies import TOPOLOGIES

        if cfg.eval_group not in TOPOLOGIES:
            raise ConfigError(
                f"eval_group must be one of {', '.join(TOPOLOGIES)} or empty; "
                f"got {cfg.eval_group!r}"
            )
    elif cfg.env.get("topology", "sparse") not in ("complete", "path", "sparse", "medium", "dense"):
        raise ConfigError("eval_group: set it when env.topology is not a single named group")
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
    check_size(cfg, probe, params)
    if cfg.wandb:
        check_wandb_installed()
    return cfg


def _check_sizes(cfg: TrainConfig) -> None:
    """``sizes``: the native vector env, one observation size for all, each size valid."""
    if not cfg.sizes:
        return
    from swarm_env.dispersion import RangeOnlyDispersion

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

    agent = env.possible_agents[0]
    obs = int(np.prod(env.observation_space(agent).shape))
    act = max(1, int(np.prod(env.action_space(agent).shape)))
    parts, dim = slot_counts(cfg, len(env.possible_agents)), int(getattr(env, "dim", 2))
    slots = sum(b * n for b, n in parts)

    def setting(name: str, fallback: int) -> int:
        value = cfg.hyperparams.get(name, getattr(params.get(name), "default", fallback))
        return int(value) if isinstance(value, int | float) else fallback

    from training.model_file import ALGORITHMS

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
        value = yaml.safe_load(raw)
    except yaml.YAMLError as err:
        raise ConfigError(f"--set {key}: cannot read {raw!r}: {err}") from None
    if isinstance(value, str):  # YAML 1.1 reads 3e-4 as a string
        try:
            value = float(value)
        except ValueError:
            pass
    return key.strip().split("."), value


def _settings(path: Path) -> dict[str, dict]:
    import yaml

    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"config file {path} is not valid YAML: {err}") from None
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
    one reader of every backend's config files (SB3 here, RLlib in ``training.rllib_config``)."""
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
