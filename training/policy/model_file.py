"""A saved model's zip read without running any of it: its members, bounded, and its options.

A Stable-Baselines3 zip holds ``data`` (JSON: every item JSON cannot hold is cloudpickled into
base64 under ``":serialized:"``, beside a readable copy of its plain attributes), ``policy.pth``
(the policy's state dict, torch's zip format), the optimiser's state and a few text members.
SB3's ``load`` unpickles every serialised item, so a crafted zip runs code on load. Here nothing
is unpickled: ``data`` is parsed as JSON; only plain values are read (the ``swarm_env`` block that
``swarm-env train`` writes, ``use_sde``, the observation shape, and the readable attributes of
``policy_kwargs``: net arch, activation, features extractor); no ``":serialized:"`` item is
decoded. The environment options are checked as the environment checks them (the environment
is constructed from them; ValueError otherwise). ``policy.pth`` is read by
``training.policy.state_dict``, the actor rebuilt by ``training.policy.actor``.

Size bounds (``swarm_env.files``): the file is read once, never through a link and never
waiting on a FIFO, at most ``MAX_TOTAL_BYTES`` (256 MiB); its zip directory is checked before any
member is read: at most ``MAX_MEMBERS`` (64) members, stored or deflate only (a bzip2 or LZMA
member is refused: their decoders inflate without a bound), each at most ``MAX_MEMBER_BYTES``
(64 MiB) uncompressed, together at most ``MAX_TOTAL_BYTES``. Members are then inflated 1 MiB at a
time, every byte counted against those bounds, so a directory that lies about a size costs no
more memory than one that tells the truth. The same holds for the members of ``policy.pth``
and of an npz. The shipped model is 244 KB.
"""

from __future__ import annotations

import importlib
import json
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_env import checks, files

__all__ = [
    "ALGORITHMS",
    "algorithm_class",
    "register_algorithm",
    "Algorithm",
    "env_options",
    "MAX_MEMBERS",
    "MAX_MEMBER_BYTES",
    "MAX_TOTAL_BYTES",
    "META_KEY",
    "check_meta",
    "limits",
    "open_zip",
    "read_bytes",
    "read_data",
    "read_meta",
]


@dataclass(frozen=True)
class Algorithm:
    """What the pipeline needs to know of an ``algo``.

    Attributes:
        target: ``"module:Class"`` of an SB3 ``BaseAlgorithm`` subclass, imported on use (so
            reading a model file needs no torch).
        actor: the layout of its policy's actor, which the numpy ``ModelPolicy`` reads:
            ``"on_policy"`` (``mlp_extractor.policy_net`` + ``action_net``, Gaussian or
            categorical: PPO, A2C), ``"sac"`` (``actor.latent_pi`` + ``actor.mu``, squashed)
            or ``"td3"`` (``actor.mu`` then tanh).
        activation, net_arch: the actor SB3's ``MlpPolicy`` builds by default.
        continuous_only: refuses discrete actions (the off-policy actors).
    """

    target: str
    actor: str
    activation: str
    net_arch: tuple[int, ...]
    continuous_only: bool = False

    @property
    def on_policy(self) -> bool:
        return self.actor == "on_policy"


ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm("stable_baselines3:PPO", "on_policy", "Tanh", (64, 64)),
    "a2c": Algorithm("stable_baselines3:A2C", "on_policy", "Tanh", (64, 64)),
    "sac": Algorithm("stable_baselines3:SAC", "sac", "ReLU", (256, 256), continuous_only=True),
    "td3": Algorithm("stable_baselines3:TD3", "td3", "ReLU", (400, 300), continuous_only=True),
}
"""Algorithms by ``algo`` name; add one with ``register_algorithm``."""
META_KEY = "swarm_env"
MAX_MEMBERS = 64
MAX_MEMBER_BYTES = 64 * 2**20
MAX_TOTAL_BYTES = 256 * 2**20


def register_algorithm(name: str, algorithm: Algorithm) -> Algorithm:
    """Make ``algo: name`` train (and evaluate) with ``algorithm``; ValueError if the name is
    taken or the description is not one the pipeline can run."""
    if not isinstance(algorithm, Algorithm) or algorithm.target.count(":") != 1:
        raise ValueError(
            f"register_algorithm takes an Algorithm('module:Class', ...), got {algorithm!r}"
        )
    if algorithm.actor not in ("on_policy", "sac", "td3"):
        raise ValueError(f"actor must be 'on_policy', 'sac' or 'td3', got {algorithm.actor!r}")
    return checks.register(ALGORITHMS, name, algorithm, "algorithm")


def algorithm_class(name: str):
    """The class of ``algo`` ``name`` (imported now); ValueError for an unknown name."""
    if name not in ALGORITHMS:
        raise ValueError(f"algo must be one of {', '.join(ALGORITHMS)}; got {name!r}")
    module, attr = ALGORITHMS[name].target.split(":")
    return getattr(importlib.import_module(module), attr)


def env_options(env: dict) -> dict[str, Any]:
    """The environment options of ``env`` with every default filled in (what a model saves):
    the keys of a config's ``env:`` block are the options declared in ``EnvOptions``."""
    from swarm_env.options import EnvOptions

    resolved = {name: EnvOptions.default(name) for name in EnvOptions.keywords()}
    resolved.update(env)
    return resolved


# -- the zip ------------------------------------------------------------------------------------


def _unreadable(path, err) -> ValueError:
    return ValueError(
        f"{path} is not a readable Stable-Baselines3 model (corrupt or truncated?): {err}"
    )


def limits() -> files.Limits:
    """The bounds of a model file and of each zip inside it (``policy.pth``, an npz)."""
    return files.Limits(MAX_MEMBERS, MAX_MEMBER_BYTES, MAX_TOTAL_BYTES)


def read_bytes(path: str | Path) -> bytes:
    """The whole file ``path`` (a model or checkpoint zip), read once under ``MAX_TOTAL_BYTES``
    (``swarm_env.files.read_bytes``: never through a link, never waiting on a FIFO):
    ValueError when it is missing, not a plain file or too large. The caller checks and loads
    these bytes, never the file again (it may have changed since)."""
    try:
        return files.read_bytes(path, MAX_TOTAL_BYTES, what="a model file")
    except OSError as err:
        raise ValueError(f"no model or checkpoint at {path} ({err.strerror or err})") from None


def open_zip(blob: bytes, where: str) -> files.ZipReader:
    """The zip ``blob`` with its directory checked against ``limits()`` and its members read
    with bounded output; ValueError naming ``where`` (a bomb is refused, not inflated)."""
    try:
        return files.ZipReader(blob, where, limits())
    except (zipfile.BadZipFile, zipfile.LargeZipFile, struct.error) as err:
        raise _unreadable(where, err) from None


def _read_members(
    path: Path, names: tuple[str, ...], blob: bytes | None = None
) -> dict[str, bytes]:
    """The members ``names`` of the zip ``path`` (or of its bytes ``blob``, read before), the
    directory and every byte inflated checked against the bounds."""
    blob = read_bytes(path) if blob is None else blob
    try:
        with open_zip(blob, str(path)) as archive:
            return {name: archive.read(name) for name in names}
    except (
        zipfile.BadZipFile,
        KeyError,
        OSError,
        EOFError,
        zlib.error,
        NotImplementedError,
        RuntimeError,
    ) as err:
        raise _unreadable(path, err) from None


def read_data(path: str | Path, blob: bytes | None = None) -> dict[str, Any]:
    """The ``data`` JSON of a saved model (the file ``path``, or its bytes ``blob``), parsed
    (nothing in it decoded or unpickled)."""
    path = Path(path)
    blob = _read_members(path, ("data",), blob)["data"]
    try:
        data = json.loads(blob)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as err:
        raise _unreadable(path, err) from None
    if not isinstance(data, dict):
        raise _unreadable(path, "its data is not a JSON object")
    return data


# -- the options --------------------------------------------------------------------------------


def check_meta(meta: Any, where: str) -> tuple[dict[str, Any], Any]:
    """``(meta, env)``: the ``swarm_env`` block checked, and the environment built from its
    options (so they pass every check the environment makes). ValueError naming ``where``."""
    if not isinstance(meta, dict) or "algo" not in meta or "env" not in meta:
        raise ValueError(
            f"{where} holds no swarm-env options (model attribute {META_KEY!r}); "
            "it was not saved by `swarm-env train`"
        )
    algo, options = meta["algo"], meta["env"]
    if algo not in ALGORITHMS:
        raise ValueError(f"{where}: algo must be one of {', '.join(ALGORITHMS)}; got {algo!r}")
    if not isinstance(options, dict):
        raise ValueError(f"{where}: the stored environment options are not a mapping")
    if not isinstance(meta.get("full_radius", False), bool):
        raise ValueError(f"{where}: full_radius must be true or false")
    from swarm_env.envs.pettingzoo import RangeOnlyDispersion

    known = env_options({})
    unknown = [k for k in options if k not in known or str(k).startswith("render")]
    if unknown:
        raise ValueError(f"{where}: unknown environment options {unknown} in the stored options")
    try:
        env = RangeOnlyDispersion(**options)
    except (TypeError, ValueError, OverflowError, MemoryError) as err:
        raise ValueError(f"{where}: the stored environment options are invalid: {err}") from None
    action = env.engine.action
    if meta.get("full_radius") and not action.takes_length:
        raise ValueError(f"{where}: full_radius applies to action_type 'vector' only")
    if ALGORITHMS[algo].continuous_only and not action.continuous:
        raise ValueError(
            f"{where}: {algo} needs continuous actions, the options say {action.name!r}"
        )
    return meta, env


def read_meta(path: str | Path, blob: bytes | None = None) -> dict[str, Any]:
    """The checked ``swarm_env`` block of a saved model (or of its bytes ``blob``); ValueError
    as ``check_meta``."""
    path = Path(path)
    return check_meta(read_data(path, blob).get(META_KEY), str(path))[0]
