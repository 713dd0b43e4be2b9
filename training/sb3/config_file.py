"""Training configs read from YAML files keyed by setting, and ``--set key=value`` overrides.

A config file (rl-zoo style, ``training/configs/ppo.yaml``) maps setting names to configs::

    sparse-n10:            # a setting: the environment options and the algorithm's
      algo: ppo            # hyperparameters that train on it, side by side
      total_timesteps: 4000000
      env: {n_agents: 10, topology: sparse, history: 2}
      hyperparams: {n_steps: 32, learning_rate: 3.0e-4}

A file that is one config (its top level has ``algo`` or another field) is a single setting named
after the file. ``--set key=value`` overrides any field after loading; dotted keys reach into
``env`` and ``hyperparams`` (``--set env.history=1 --set hyperparams.gamma=0.99``), values are
read as YAML (``[64, 64]``, ``true``, ``3e-4``). The YAML is read safely (plain data, no aliases,
no key twice, integers bounded as they are read); the config is then checked by
``training.sb3.config.validate``. Every error is a ``ConfigError`` (a ValueError) that names the
key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from training.sb3.config import _FIELDS, _TYPES, TrainConfig, validate
from training.sb3.rules import ConfigError

__all__ = ["load_config", "parse_override", "read_setting", "read_yaml"]

MAX_CONFIG_BYTES = 1 << 20
"""The largest config file read (1 MiB; ours are a few KiB): a larger one is refused unread."""


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"a.b=value"`` -> ``(["a", "b"], value)``, the value read as YAML."""
    import yaml

    from training.sb3.yaml_loader import ConfigLoader

    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set expects key=value, got {text!r}")
    try:
        value = yaml.load(raw, Loader=ConfigLoader)  # a SafeLoader: builds plain data only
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


def read_yaml(path: Path) -> Any:
    """The YAML file ``path`` as data (``_loader``); ConfigError naming the file if it is
    missing, larger than ``MAX_CONFIG_BYTES``, not UTF-8 text or not valid YAML."""
    import yaml

    from training.sb3.yaml_loader import ConfigLoader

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
        return yaml.load(text, Loader=ConfigLoader)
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
    """The validated config of one setting of a YAML file, with overrides.

    Args:
        path: the YAML file (at most 1 MiB of plain data: no aliases, no repeated keys).
        setting: the setting to read, where the file holds several; None where it holds one.
        overrides: ``"key.sub=value"`` strings (``--set``), each value read as YAML.

    Returns:
        ``(config, setting name)``.

    Raises:
        ConfigError: a file that cannot be read, an unknown or repeated key, or a value out of
            its rule; the message names the key.
    """
    mappings = {name for name in _FIELDS if _TYPES[name] is dict}
    raw, setting = read_setting(path, setting, overrides, _FIELDS, mappings)
    cfg = TrainConfig(**{k: v for k, v in raw.items()})
    return validate(cfg), setting
