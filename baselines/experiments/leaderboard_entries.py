"""The leaderboard's policies (``leaderboard_entries``): every baseline and every shipped model,
or a chosen subset, each checked and loaded before any work."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from baselines.policies import (
    POLICIES,
    Policy,
    load_policy,
    make_policy,
    model_folders,
    names_a_baseline,
    names_a_path,
    shipped_models,
)
from baselines.policies.registry import MODEL_FILES

__all__ = [
    "MODELS_DIR",
    "REFERENCES",
    "Entry",
    "check_model_name",
    "discover_models",
    "leaderboard_entries",
    "models_found",
]

REFERENCES = ("random", "centroid")
"""The pairing (``random``) and the far end of the gap (``centroid``): they always run."""


def _shipped_dir() -> Path | None:
    folders = {p.parent for p in shipped_models().values()}
    return folders.pop() if len(folders) == 1 else None


MODELS_DIR = _shipped_dir()
"""The folder of the shipped models in the installed package (``training/models``, found with
``importlib.resources``), or None when none is installed."""


@dataclass
class Entry:
    """One policy of the leaderboard: its name in the tables, the policy, and what it is."""

    name: str
    policy: Policy
    kind: str  # "baseline" or "model"
    path: str | None = None

    @property
    def privileged(self) -> bool:
        return bool(getattr(self.policy, "privileged", False))

    def check(self, n_agents: int, dim: int) -> str | None:
        """Why this policy cannot run at ``n_agents`` and ``dim`` (a model's
        ``check_setting``), or None when it can."""
        if not hasattr(self.policy, "check_setting"):
            return None
        try:
            self.policy.check_setting(n_agents, dim)
        except ValueError as err:
            return str(err)
        return None

    def describe(self) -> dict:
        out = {
            "name": self.name,
            "kind": self.kind,
            "privileged": self.privileged,
            "policy": self.policy.describe(),
        }
        if self.path is not None:
            out["path"] = self.path
        options = getattr(self.policy, "options", None)
        if options is not None:  # a trained model: the setting it was trained in
            from swarm_env.sim.dynamics import Dynamics

            meta = getattr(self.policy, "meta", {})
            out["trained"] = {
                "setting": meta.get("setting"),
                "algo": meta.get("algo"),
                "n_agents": meta.get("sizes") or options.get("n_agents"),
                "topology": options.get("topology"),
                "obs_mode": options.get("obs_mode"),
                "dynamics": Dynamics.from_options(options).describe(),
            }
        return out


def discover_models(folder: str | Path | None = None) -> list[Path]:
    """The folders directly under ``folder`` that hold a ``model.zip`` or ``policy_numpy.npz``,
    in name order (none when ``folder`` does not exist); ``None``: the shipped models of the
    installed packages (``shipped_models``)."""
    if folder is None:
        return sorted(shipped_models().values(), key=lambda p: p.name)
    return model_folders(folder)


def models_found(models_dir: str | Path | None = None) -> str:
    """The line the command prints on stderr: which models the leaderboard found, and where."""
    found = discover_models(models_dir)
    where = f"in {models_dir}" if models_dir is not None else "shipped with the installed package"
    if not found:
        return f"no models found {where}: the leaderboard runs the baselines only"
    folders = sorted({str(p.parent) for p in found})
    return f"{len(found)} models {where} ({', '.join(folders)}): " + ", ".join(
        p.name for p in found
    )


MODEL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}\Z")
"""What a model's name (its folder's, or its file's stem) may be: letters, digits and ``. _ + -``,
from a letter or a digit, at most 100 characters. The name is a row of ``LEADERBOARD.md`` (a
Markdown table), of ``leaderboard.csv`` and a label of the figure, so a folder named
``good | 9.999 | **best** |`` would rewrite the table's columns: such a name is refused when
the model is loaded, before any work."""


def check_model_name(name: str, where: str) -> str:
    """``name`` if it is a valid model name (``MODEL_NAME``), else ValueError naming ``where``."""
    if not MODEL_NAME.match(name):
        raise ValueError(
            f"{where}: a model's name {name!r} must be letters, digits and . _ + - (from a letter "
            "or digit, at most 100 characters): it names the model's rows in LEADERBOARD.md, "
            "leaderboard.csv and the figure; rename the folder"
        )
    return name


def _shown(path: Path) -> str:
    """``path`` as the tables show it: relative to the current folder when inside it."""
    try:
        text = str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
    return text if "/" in text else f"./{text}"  # a path, never a baseline's name


def _load_model(path: Path) -> Policy:
    try:
        return load_policy(_shown(path))
    except ValueError as err:
        raise ValueError(
            f"shipped model {path.name}: {err}; --policies runs a subset without it"
        ) from None


def leaderboard_entries(
    names: Sequence[str] | None = None, models_dir: str | Path | None = None
) -> list[Entry]:
    """The leaderboard's policies: every baseline and every model of ``models_dir`` (None: the
    shipped models, ``discover_models``), or only
    ``names`` (baselines, ``alpha=A``, names of those models, or paths of other models) with
    ``random`` and ``centroid`` added. ValueError for an unknown name, a repeated one, or a model
    that cannot be loaded (before any work)."""
    models = {p.name: p for p in discover_models(models_dir)}
    for name in models:
        if name in POLICIES:
            raise ValueError(
                f"model folder {models[name]} has the name of the baseline {name!r}; rename it"
            )
    if names is None:
        wanted = list(POLICIES) + list(models)
    else:
        wanted = list(dict.fromkeys(REFERENCES)) + [n for n in names if n not in REFERENCES]
        if len(set(names)) != len(names):
            raise ValueError(f"--policies must not repeat a name, got {','.join(names)}")
    entries = []
    for name in wanted:
        if name in models:
            path = models[name]
            check_model_name(name, f"model folder {str(path)!r}")
            entries.append(Entry(name, _load_model(path), "model", _shown(path)))
        elif names_a_path(name):
            path = Path(name)
            label = path.parent.name if path.name in MODEL_FILES else path.stem or path.name
            check_model_name(label, f"--policies {name!r}")
            entries.append(Entry(label, load_policy(name), "model", name))
        else:
            if not names_a_baseline(name):
                known = ", ".join(list(POLICIES) + list(models))
                here = (
                    f"; did you mean ./{name} (a file or folder here)?"
                    if (os.path.lexists(name))
                    else ""
                )
                raise ValueError(
                    f"unknown policy {name!r}; choose from {known}, or give a model's path (with "
                    f"a / or a .zip or .npz suffix){here}"
                )
            policy = make_policy(name)  # ValueError for a bad parameter, such as alpha=2
            entries.append(Entry(policy.describe(), policy, "baseline"))
    labels = [e.name for e in entries]
    if len(set(labels)) != len(labels):
        raise ValueError(f"two policies share a name in {', '.join(labels)}")
    return entries
