"""The policies by name (``POLICIES``, ``make_policy``), and by path or shipped name
(``load_policy``: trained models, read by the loaders of the entry-point group
``swarm_env.policy_loaders``)."""

from __future__ import annotations

import math

from baselines.policies.base import Policy
from baselines.policies.blind import Alpha, Ballistic, RandomDirection, Stay
from baselines.policies.centroid import Centroid
from baselines.policies.probe import Probe, ProbeCrowd
from baselines.policies.tumble import Tumble
from swarm_env import checks

__all__ = [
    "MODEL_FILES",
    "MODEL_SUFFIXES",
    "POLICIES",
    "POLICY_LOADERS",
    "SHIPPED_MODELS",
    "UnknownPolicyFormat",
    "load_policy",
    "make_policy",
    "model_folders",
    "names_a_baseline",
    "names_a_path",
    "policy_spec",
    "register_policy",
    "shipped_models",
]


POLICIES: dict[str, type[Policy]] = {}
"""Policies by name (``--policy NAME``, ``make_policy``); add one with ``register_policy``."""


def register_policy(cls: type[Policy]) -> type[Policy]:
    """Add a ``Policy`` subclass to ``POLICIES`` under its ``name`` (usable as a decorator).

    Args:
        cls: the ``Policy`` subclass; its class attribute ``name`` is its name on the command
            line (``--policy NAME``) and in ``make_policy``.

    Returns:
        ``cls`` itself, so that ``@register_policy`` leaves the class as it is.

    Raises:
        ValueError: if ``name`` is already registered (``swarm_env.checks.register``).
    """
    return checks.register(POLICIES, cls.name, cls, "policy")


for _cls in (RandomDirection, Alpha, Ballistic, Tumble, Probe, ProbeCrowd, Centroid, Stay):
    register_policy(_cls)


def make_policy(name: str | Policy) -> Policy:
    """A policy by name, or a ``Policy`` instance returned as it is.

    Args:
        name: a name of ``POLICIES`` (a fresh instance of the class registered under it),
            ``alpha=A`` (the ``alpha`` policy at fraction ``A`` of the radius), a name with
            keyword arguments of its class in the form its ``describe()`` writes
            (``probe(away=2, crowd=3)``; numbers only, read as numbers, never evaluated), or a
            ``Policy``.

    Returns:
        The policy.

    Raises:
        ValueError: for an unknown name (the message names the choices), a parameter given to
            a policy that takes none or does not take it, or a bad parameter (``alpha=2``).
    """
    if isinstance(name, Policy):
        return name
    if not isinstance(name, str):
        raise ValueError(f"a policy is a name or a Policy, got {name!r}")
    base, kwargs = policy_spec(name)
    if base not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    try:
        return POLICIES[base](**kwargs)
    except TypeError:
        import inspect

        takes = [p for p in inspect.signature(POLICIES[base]).parameters if p != "self"]
        said = f"takes {', '.join(takes)}" if takes else "takes no parameter"
        raise ValueError(f"bad policy {name!r}: {base!r} {said}") from None
    except ValueError as err:
        raise ValueError(f"bad policy {name!r}: {err}") from None


_NAME = r"[\w.-]+"
"""What a registered policy's name is made of in a spec (``probe``, ``probe-crowd``)."""


def policy_spec(name: str) -> tuple[str, dict[str, int | float]]:
    """``(base name, keyword arguments)`` of a policy spec: ``alpha=A`` is ``("alpha",
    {"alpha": A})``, ``probe(away=2, crowd=3)`` is ``("probe", {"away": 2, "crowd": 3})`` (an
    integer where the text is one, else a float), ``probe`` is ``("probe", {})``; ValueError for
    a spec of another shape."""
    import re

    text = name.strip()
    base, eq, arg = text.partition("=")
    if eq and "(" not in base:
        if base != "alpha":
            raise ValueError(f"policy {base!r} takes no parameter, got {name!r}")
        return "alpha", {"alpha": _number(arg, name)}
    match = re.fullmatch(rf"({_NAME})\((.*)\)", text)
    if match is None:
        return text, {}
    kwargs: dict[str, int | float] = {}
    for item in filter(None, (part.strip() for part in match[2].split(","))):
        key, eq, value = (x.strip() for x in item.partition("="))
        if not eq or not key.isidentifier() or key in kwargs:
            raise ValueError(f"bad policy {name!r}: write its parameters as key=value, once each")
        kwargs[key] = _number(value, name)
    return match[1], kwargs


def names_a_baseline(spec: str) -> bool:
    """Whether the policy spec ``spec`` starts with a registered name, bare or followed by its
    parameters (``alpha=0.5``, ``probe(away=2)``): ``make_policy`` makes it, or says what is
    wrong with its parameters."""
    import re

    base = re.match(f"(?:{_NAME})?", spec.strip())[0]
    return base in POLICIES and spec.strip()[len(base) : len(base) + 1] in ("", "=", "(")


def _number(text: str, name: str) -> int | float:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        number = float(text)
    except ValueError:
        number = math.nan
    if not math.isfinite(number):
        raise ValueError(f"bad policy {name!r}: {text!r} is not a finite number")
    return number


POLICY_LOADERS = "swarm_env.policy_loaders"
"""The entry-point group of loaders of trained policies: ``loader(path) -> Policy``."""
SHIPPED_MODELS = "swarm_env.shipped_models"
"""The entry-point group of the folders of shipped models: ``folder() -> Path | None``, each
folder holding one folder per model (``training`` registers ``training/models``)."""
MODEL_FILES = ("model.zip", "policy_numpy.npz")
"""What makes a folder a model's: one of these files in it."""
MODEL_SUFFIXES = (".zip", ".npz")
"""The suffixes that make a policy spec a path by themselves (``model.zip``,
``policy_numpy.npz``)."""


def names_a_path(spec: str) -> bool:
    """Whether the policy spec ``spec`` is a model's path: one with a ``/`` (``./run``,
    ``runs/ppo``) or a model file's suffix (``model.zip``, ``policy_numpy.npz``). Any other spec
    is a name: a registered baseline (``random``, ``alpha=0.5``) or a shipped model (``any-n``),
    never looked up in the working folder (a folder there named ``any-n`` does not replace the
    shipped model)."""
    import os

    return "/" in spec or os.sep in spec or spec.endswith(MODEL_SUFFIXES)


def _did_you_mean(spec: str) -> str:
    """``; did you mean ./spec`` where the working folder holds a file or folder ``spec``."""
    import os

    return f"; did you mean ./{spec} (a file or folder here)?" if os.path.lexists(spec) else ""


class UnknownPolicyFormat(ValueError):
    """What a loader of ``POLICY_LOADERS`` raises for a path that is not its kind of file:
    ``load_policy`` then tries the next loader (any other error is the answer)."""


def model_folders(folder) -> list:
    """The folders directly under ``folder`` that hold a name ``model.zip`` or
    ``policy_numpy.npz``, whatever it is, in name order (none when ``folder`` does not exist):
    a FIFO or a link under a model's name is then refused as the model loads, not passed over."""
    import os
    from pathlib import Path

    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(
        p
        for p in folder.iterdir()
        if p.is_dir() and any(os.path.lexists(p / f) for f in MODEL_FILES)
    )


def shipped_models() -> dict:
    """The models the installed packages ship, by name: ``{name: folder}``, from the folders
    of the entry-point group ``SHIPPED_MODELS`` (the installed package's own files, found with
    ``importlib.resources``: the same in a wheel and in a checkout). A name two packages ship
    is the first one's, in the order of the entry points' names."""
    from importlib.metadata import entry_points

    found: dict = {}
    for ep in sorted(entry_points(group=SHIPPED_MODELS), key=lambda ep: ep.name):
        try:
            folder = ep.load()()
        except ImportError:
            continue
        for path in model_folders(folder) if folder is not None else []:
            found.setdefault(path.name, path)
    return found


def _train_hint() -> str:
    from swarm_env.install import extra_hint

    return extra_hint("train")


def load_policy(spec: str | Policy) -> Policy:
    """A baseline by name, a shipped model by name, a trained model from a path, or a
    ``Policy`` instance (returned as it is).

    A bare name is never a file of the working folder: ``./NAME`` is. A model goes to the
    loaders registered under the entry-point group ``POLICY_LOADERS`` (``training`` registers
    ``ModelPolicy.load``, which unpickles nothing: weights and options only, sizes bounded, so
    evaluating a zip never runs code from it, and the numpy export of an RLlib run); so
    ``baselines`` needs no import of ``training``. The loaders are tried in the order of their
    names; one that raises ``UnknownPolicyFormat`` passes the path on.

    Args:
        spec: a registered baseline (``random``, ``alpha=0.5``: ``make_policy``), a shipped
            model's name (``any-n``, ``sparse-n10``: ``shipped_models``), a model's path
            (``names_a_path``: one with a ``/`` or a ``.zip`` / ``.npz`` suffix, a file or a
            folder), or a ``Policy``.

    Returns:
        The policy; a shipped model labelled with its name.

    Raises:
        ValueError: for an unknown name, when no loader is installed, when none can read the
            path, or when the model needs the train extra and it is not installed.
    """
    if isinstance(spec, Policy) or not isinstance(spec, str):
        return make_policy(spec)
    label = None
    if not names_a_path(spec):  # a name: the registry's or a shipped model's, nothing else
        if names_a_baseline(spec):
            return make_policy(spec)
        shipped = shipped_models()
        if spec not in shipped:
            names = ", ".join(shipped) or "none installed"
            raise ValueError(
                f"unknown policy {spec!r}; choose one of {', '.join(POLICIES)}, a shipped model "
                f"({names}), or give a model's path (with a / or a .zip or .npz suffix)"
                + _did_you_mean(spec)
            )
        label, spec = spec, str(shipped[spec])
    from importlib.metadata import entry_points

    loaders = sorted(entry_points(group=POLICY_LOADERS), key=lambda ep: ep.name)
    errors, declined = [], []
    for ep in loaders:
        try:
            policy = ep.load()(spec)
        except UnknownPolicyFormat as err:  # not this loader's kind of file: the next one
            declined.append(f"{ep.name}: {err}")
            continue
        except ImportError as err:  # e.g. the train extra (torch) is not installed
            errors.append(f"{ep.name}: {err}")
            continue
        if label is not None and hasattr(policy, "label"):
            policy.label = label  # tables and records name a shipped model by its name
        return policy
    if not loaders:
        raise ValueError(f"{spec}: no loader of trained policies is installed (reinstall it)")
    if not errors:
        raise ValueError(f"{spec}: no installed loader reads it: " + "; ".join(declined))
    raise ValueError(
        f"{spec}: this model needs the train extra ({_train_hint()}): " + "; ".join(errors)
    )
