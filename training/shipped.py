"""The models and configs this package ships, found in the installed package (a wheel, a
checkout): ``training/models/<name>/`` and ``training/configs/<name>.yaml``.

They are package data (``pyproject.toml``), located with ``importlib.resources``, never by a
path relative to the source tree, so ``swarm-env evaluate --policy any-n`` and ``swarm-env train
--config ppo`` work from any folder once the package is installed. ``models_folder`` is the
entry point of ``swarm_env.shipped_models`` through which ``baselines`` finds the models
(``baselines.policies.shipped_models``) without importing this layer. Importing this module
needs no torch.
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

__all__ = [
    "config_names",
    "config_used",
    "configs_folder",
    "models_folder",
    "names_a_file",
    "resolve_config",
]

CONFIG_SUFFIXES = (".yaml", ".yml")


def _folder(name: str) -> Path | None:
    """The package's data folder ``name`` as a path on disk, or None when it is not there (or
    the package is imported from a zip, where no folder of files exists)."""
    found = files("training") / name
    if not isinstance(found, Path):
        return None
    return found if found.is_dir() else None


def models_folder() -> Path | None:
    """The folder of the shipped models (``training/models``), or None."""
    return _folder("models")


def configs_folder() -> Path | None:
    """The folder of the shipped configs (``training/configs``), or None."""
    return _folder("configs")


def config_names() -> list[str]:
    """The names of the shipped configs (``ppo``, ``rllib_ppo``, ``sac``), sorted."""
    folder = configs_folder()
    if folder is None:
        return []
    return sorted(p.stem for p in folder.iterdir() if p.suffix in CONFIG_SUFFIXES and p.is_file())


def names_a_file(spec: str) -> bool:
    """Whether ``--config``'s value is a file's path: one with a ``/`` (``./ppo``,
    ``configs/ppo``) or a YAML suffix (``ppo.yaml``, ``ppo.yml``). Any other value is the name of
    a shipped config, never looked up in the working folder."""
    return "/" in spec or os.sep in spec or spec.endswith(CONFIG_SUFFIXES)


def resolve_config(spec: str) -> str:
    """``--config``'s value as a file: a path (``names_a_file``) as it is, else the shipped
    config of that name (``ppo`` is ``training/configs/ppo.yaml`` of the installed package),
    whatever the working folder holds. ValueError for a bare name that is not a shipped
    config, saying ``did you mean ./NAME`` where the working folder has a file of that name; a
    missing path is left to the config loader (which says so)."""
    if names_a_file(spec):
        return spec
    folder = configs_folder()
    for suffix in CONFIG_SUFFIXES:
        if folder is not None and (folder / f"{spec}{suffix}").is_file():
            return str(folder / f"{spec}{suffix}")
    names = ", ".join(config_names()) or "none installed"
    here = f"; did you mean ./{spec} (a file here)?" if os.path.lexists(spec) else ""
    raise ValueError(
        f"--config {spec!r} is neither a file nor a shipped config ({names}): a bare name is a "
        f"shipped config's, a file is given by its path (./{spec}, DIR/{spec}) or with a .yaml "
        f"or .yml suffix{here}"
    )


def config_used(spec: str, path: str) -> str:
    """The line ``swarm-env train`` prints first on stdout: which config file it read
    (a shipped config by name, or the file given)."""
    if names_a_file(spec):
        return f"config file {path}"
    return f"shipped config {spec!r} ({path})"
