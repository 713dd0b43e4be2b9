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

import functools
import re
from pathlib import Path
from typing import Any

from training.sb3.config import _FIELDS, _TYPES, MAX_INT, TrainConfig, validate
from training.sb3.rules import ConfigError

__all__ = ["load_config", "parse_override", "read_setting", "read_yaml"]

MAX_CONFIG_BYTES = 1 << 20
"""The largest config file read (1 MiB; ours are a few KiB): a larger one is refused unread."""
MAX_INT_CHARS = 64
"""The longest integer a config may write (digits, or ``0x``/``0b`` and their digits): every key
takes at most ``MAX_INT``, 19 digits (64 in binary); a longer one is refused as it is read."""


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
