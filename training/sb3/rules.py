"""The rules a training config's values are checked by, shared by the SB3 and RLlib configs.

A rule takes a value and returns what is allowed (a phrase for the error), or None when the value
is allowed: ``_number``, ``_integer``, ``_optional``... ``check_rules`` applies a table of them;
``check_hyperparams`` the SB3 hyperparameters' (``_HYPERPARAM_RULES``), ``check_net_arch`` a
network's widths, ``check_threads`` the cores. Every refusal is a ``ConfigError`` (a ValueError)
that names the key.
"""

from __future__ import annotations

import math
import os
from typing import Any

__all__ = [
    "ConfigError",
    "check_hyperparams",
    "check_net_arch",
    "check_rules",
    "check_teacher",
    "check_teacher_setting",
    "check_threads",
    "check_wandb_installed",
    "usable_cores",
]


class ConfigError(ValueError):
    """A config key that does not exist, or a value it does not accept; names the key."""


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
torch's float32 overflows (``clip_range: 1e308`` would overflow once training started)."""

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


def check_wandb_installed() -> None:
    """ConfigError naming the wandb extra when ``wandb: true`` but wandb does not import."""
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise ConfigError(
            "wandb: true needs the wandb package (the wandb extra): "
            "pip install -c constraints.txt -e '.[wandb]'"
        ) from None


def check_env_use(env, full_radius: bool, eval_group: str, continuous: str | None) -> None:
    """What a config asks of its environment, asked of the environment's own components.

    Args:
        env: the config's environment (``RangeOnlyDispersion``), already built.
        full_radius: the config's ``full_radius``.
        eval_group: the config's ``eval_group`` ("" for the env's own topology).
        continuous: None, or why the learner needs continuous actions (the message's start).

    Raises:
        ConfigError: the action type is not continuous where ``continuous`` asks it, or
            ``full_radius`` is set for one that sets its own length; ``eval_group`` is not a
            registered topology, or is empty while the env's topology is not one.
    """
    from swarm_env.task.topologies import TOPOLOGIES

    action = env.engine.action
    if continuous is not None and not action.continuous:
        raise ConfigError(
            f"{continuous}: env.action_type 'vector' or 'angle' (a Box space); "
            f"{action.name!r} is not"
        )
    if full_radius and not action.takes_length:
        raise ConfigError(
            "full_radius applies to env.action_type 'vector' (or another of one number per "
            f"dimension); {action.name!r} sets its own length"
        )
    if eval_group:
        if eval_group not in TOPOLOGIES:
            raise ConfigError(
                f"eval_group must be one of {', '.join(TOPOLOGIES)} or empty; got {eval_group!r}"
            )
    elif not (isinstance(env.options.topology, str) and env.options.topology in TOPOLOGIES):
        raise ConfigError("eval_group: set it when env.topology is not a single named group")


def check_teacher(key: str, teacher: Any, names: list[str]) -> None:
    """ConfigError (naming ``key.teacher``) unless ``teacher`` is one of ``names``, bare or with
    keyword arguments of its class as ``baselines.policies.make_policy`` reads them
    (``probe(away=2, crowd=3)``), and the policy it names can be made."""
    from baselines.policies import make_policy, policy_spec

    allowed = (
        f"{key}.teacher must be one of {', '.join(names)}, or one with its parameters "
        f"(probe(away=2, crowd=3)), got {teacher!r}"
    )
    if not isinstance(teacher, str):
        raise ConfigError(allowed)
    try:
        if policy_spec(teacher)[0] not in names:
            raise ConfigError(allowed)
        make_policy(teacher)
    except ConfigError:
        raise
    except ValueError as err:
        raise ConfigError(f"{key}.teacher: {err}") from None


def check_teacher_setting(key: str, teacher: str, options: Any, full_radius: bool) -> None:
    """ConfigError (prefixed ``key:``) unless the range-only teacher can label the observations
    of ``options`` (``imitate`` and ``guide`` alike): a neighbour-set encoding with a history
    of at least one cycle of its probes (``2 dim`` rounds), and actions whose length it sets
    (its probes are short requests), so no ``full_radius``."""
    dim = options.dim
    if not options.components.encoding.neighbour_set or options.history < 2 * dim:
        raise ConfigError(
            f"{key}: teacher {teacher!r} reads sorted observations with env.history "
            f">= {2 * dim} (a cycle of its probes)"
        )
    if not options.components.action.takes_length or full_radius:
        raise ConfigError(
            f"{key}: the teacher's probes are short requests; it needs env.action_type "
            "'vector' and full_radius false"
        )
