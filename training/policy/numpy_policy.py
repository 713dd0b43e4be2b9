"""A trained actor exported as plain arrays: ``policy_numpy.npz`` beside ``policy_numpy.json``.

The RLlib backend (``training.rllib.train``) writes its shared policy's actor in this form at
the end of training, and ``examples/benchmarl_recipe.py`` writes BenchMARL's shared actors, so
``swarm-env evaluate --policy DIR`` runs them with the numpy ``ModelPolicy`` and nothing of Ray
or torch: the study's worker processes get plain arrays.
Reading unpickles nothing: the arrays are parsed from their npy headers and bytes, the description
through ``json``. Both files are read once, never through a link and never waiting on a FIFO, the
JSON under 1 MiB; the npz's members are bounded from its zip directory before any is read and
inflated in chunks that count every byte (``training.policy.model_file``'s bounds: 64 members, 64
MiB each, 256 MiB in all; stored and deflate members only); each array's header must claim exactly
the bytes that follow it; and the stored environment options are checked as the environment checks
them.

The JSON (``format: swarm-env-numpy-actor``, ``version: 1``)::

    {"format": "swarm-env-numpy-actor", "version": 1, "algo": "rllib_ppo",
     "env": {...resolved environment options...}, "full_radius": false, "setting": "...",
     "body": ["linear", "Tanh", "linear", "Tanh"], "distribution": "gaussian",
     "log_std_clip": 20.0}

``body`` lists the layers from the observation to the latent: ``"linear"`` (the next
``body_<k>_weight`` / ``body_<k>_bias`` arrays, ``k`` counting linear layers from 0) or an
activation ``ModelPolicy`` runs. Then two linear heads read the latent, by ``distribution``
(``DISTRIBUTIONS``; ``"gaussian"`` when absent):

- ``"gaussian"`` (RLlib's diagonal Gaussian with a state-dependent log-std): ``mean_weight`` /
  ``mean_bias`` give the mean, ``log_std_weight`` / ``log_std_bias`` the log standard
  deviation, clipped to ``[-log_std_clip, log_std_clip]``. The deterministic action is the mean
  clipped to the action box, what RLlib's env runner sends for ``Box(-1, 1)`` with exploration
  off.
- ``"tanh_normal"`` (TorchRL's ``TanhNormal`` on ``Box(-1, 1)``, BenchMARL's continuous actors):
  ``loc_*`` give the Normal's location, ``scale_*`` its scale before TensorDict's
  ``biased_softplus_1.0`` mapping (``training.policy.model_policy.biased_softplus``). The sample is
  ``tanh(loc + scale * noise)``; the deterministic action is ``tanh(loc)``, what TorchRL's
  deterministic exploration gives.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policies import UnknownPolicyFormat
from swarm_env import files
from swarm_env.run.results import write_bytes, write_text
from training.policy.actor import ACTIVATIONS, _check_shapes, _finite
from training.policy.model_file import check_meta, open_zip, read_bytes

__all__ = [
    "DISTRIBUTIONS",
    "FORMAT",
    "JSON_NAME",
    "NPZ_NAME",
    "VERSION",
    "load",
    "read_numpy_actor",
    "write",
]

FORMAT = "swarm-env-numpy-actor"
VERSION = 1
NPZ_NAME = "policy_numpy.npz"
JSON_NAME = "policy_numpy.json"
MAX_JSON_BYTES = 2**20
_ALGOS = ("rllib_ppo", "benchmarl_mappo", "benchmarl_ippo", "benchmarl_masac", "benchmarl_isac")
DISTRIBUTIONS = {"gaussian": ("mean", "log_std"), "tanh_normal": ("loc", "scale")}
"""The action distributions an export holds, each with the names of its two heads."""


def export_paths(spec: str | Path) -> tuple[Path, Path]:
    """``(npz, json)`` of ``spec``: a folder holding ``policy_numpy.npz``, or the npz itself.

    ``UnknownPolicyFormat`` when ``spec`` is neither (another loader's file)."""
    path = Path(spec)
    if path.is_dir():
        npz = path / NPZ_NAME
        if not npz.is_file():
            raise UnknownPolicyFormat(f"{path} holds no {NPZ_NAME}")
    elif path.suffix == ".npz":
        npz = path
    else:
        raise UnknownPolicyFormat(f"{path} is not a {NPZ_NAME} export")
    return npz, npz.with_suffix(".json")


def write(
    folder: str | Path,
    body: list,
    heads: dict[str, tuple[np.ndarray, np.ndarray]],
    meta: dict[str, Any],
    distribution: str = "gaussian",
    log_std_clip: float | None = None,
) -> Path:
    """Write ``folder/policy_numpy.npz`` and ``.json``; returns the npz's path.

    ``body``: ``(W, b)`` pairs and activation names (``ModelPolicy``'s layer list); ``heads``:
    the ``(W, b)`` of the two heads ``DISTRIBUTIONS[distribution]`` names (``mean`` and
    ``log_std``, or ``loc`` and ``scale``); ``log_std_clip``: the gaussian's clip (required
    there, unused by ``tanh_normal``); ``meta``: ``algo``, ``env`` (resolved options),
    ``full_radius`` and ``setting``."""
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}")
    if set(heads) != set(DISTRIBUTIONS[distribution]):
        raise ValueError(f"a {distribution} export has the heads {DISTRIBUTIONS[distribution]}")
    if (distribution == "gaussian") != (log_std_clip is not None):
        raise ValueError("log_std_clip is the gaussian's, and it needs one")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    layers: list[str] = []
    for layer in body:
        if isinstance(layer, str):
            layers.append(layer)
        elif isinstance(layer[0], str):
            raise ValueError(f"the numpy export does not hold parametrised activations: {layer}")
        else:
            k = sum(1 for name in layers if name == "linear")
            arrays[f"body_{k}_weight"], arrays[f"body_{k}_bias"] = layer
            layers.append("linear")
    for name, (w, b) in heads.items():
        arrays[f"{name}_weight"], arrays[f"{name}_bias"] = w, b
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    description = {
        "format": FORMAT,
        "version": VERSION,
        "algo": meta["algo"],
        "env": meta["env"],
        "full_radius": bool(meta.get("full_radius", False)),
        "setting": meta.get("setting", ""),
        "body": layers,
        "distribution": distribution,
    }
    if log_std_clip is not None:
        description["log_std_clip"] = float(log_std_clip)
    npz = folder / NPZ_NAME
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    # Each by a fresh temporary name, renamed into place: a link planted in the folder is
    # replaced, never written through.
    write_text(folder / JSON_NAME, json.dumps(description, indent=1) + "\n")
    write_bytes(npz, buffer.getvalue())
    return npz


def _description(path: Path) -> dict[str, Any]:
    where = str(path)
    try:
        blob = files.read_bytes(path, MAX_JSON_BYTES, what="a numpy export's description")
    except FileNotFoundError:
        raise ValueError(f"{where} is missing (it describes the arrays of {NPZ_NAME})") from None
    except OSError as err:
        raise ValueError(f"{where} is not readable: {err.strerror or err}") from None
    try:
        data = json.loads(blob)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise ValueError(f"{where} is not readable JSON: {err}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{where} is not a {FORMAT} description")
    if data.get("version") != VERSION:
        raise ValueError(f"{where}: version {data.get('version')!r}; this loader reads {VERSION}")
    if data.get("algo") not in _ALGOS:
        raise ValueError(f"{where}: algo must be one of {', '.join(_ALGOS)}")
    layers = data.get("body")
    if not isinstance(layers, list) or not all(
        x == "linear" or (x in ACTIVATIONS and x != "LeakyReLU") for x in layers
    ):
        raise ValueError(f"{where}: body {layers!r} holds a layer ModelPolicy does not run")
    distribution = data.setdefault("distribution", "gaussian")
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"{where}: distribution must be one of {', '.join(DISTRIBUTIONS)}")
    if distribution == "gaussian":
        clip = data.get("log_std_clip")
        if isinstance(clip, bool) or not isinstance(clip, int | float) or not clip > 0:
            raise ValueError(f"{where}: log_std_clip must be a positive number")
    return data


def _arrays(path: Path, names: set[str]) -> dict[str, np.ndarray]:
    """The float arrays ``names`` of the npz ``path``, read once under the model file's bounds:
    its members inflated with bounded output (``model_file.open_zip``), each array's header
    checked against its bytes before any array is made (``swarm_env.files.npy_array``)."""
    where = str(path)
    blob = read_bytes(path)
    try:
        with open_zip(blob, where) as archive:
            found = {name.removesuffix(".npy") for name in archive.names()}
            if found != names or len(archive.names()) != len(names):
                raise ValueError(
                    f"{where}: arrays {sorted(found)} do not match its description "
                    f"(expected {sorted(names)})"
                )
            out = {}
            for name in sorted(names):
                member = f"{name}.npy"
                try:
                    out[name] = files.npy_array(archive.read(member), f"{where}: array {member!r}")
                except files.PickledArray:
                    raise ValueError(
                        f"{where}: array {name!r} cannot be read without unpickling it (numpy's "
                        "allow_pickle); a numpy export holds float arrays only"
                    ) from None
    except (zipfile.BadZipFile, KeyError, OSError, EOFError, zlib.error) as err:
        raise ValueError(f"{where} is not a readable npz: {err}") from None
    for name, value in out.items():
        if value.dtype.kind != "f":
            raise ValueError(f"{where}: array {name!r} is not floating point")
    return {k: v.astype(np.float64) for k, v in out.items()}


def read_numpy_actor(spec: str | Path) -> tuple[dict[str, Any], dict[str, Any], int]:
    """``(actor, meta, obs_size)`` of an export: ``ModelPolicy``'s numpy actor (``kind``
    ``"gaussian"`` with a state-dependent ``log_std``, or ``"squashed"`` with TorchRL's scale
    mapping for ``tanh_normal``), the checked options and the observation
    length. Unpickles nothing; ValueError for an export it cannot run exactly, and
    ``UnknownPolicyFormat`` for a path that is no such export."""
    npz, description = export_paths(spec)
    where = str(npz)
    data = _description(description)
    meta = {
        "algo": data["algo"],
        "env": data.get("env"),
        "full_radius": data.get("full_radius", False),
        "setting": data.get("setting", ""),
    }
    # The option checks of an SB3 PPO model: the same on-policy Gaussian actor.
    _, env = check_meta(dict(meta, algo="ppo"), where)
    agent = env.possible_agents[0]
    obs_size = int(np.prod(env.observation_space(agent).shape))
    action_space = env.action_space(agent)
    if not hasattr(action_space, "low"):
        raise ValueError(f"{where}: the numpy Gaussian actor needs continuous actions")
    n_actions = int(np.prod(action_space.shape))
    n_linear = data["body"].count("linear")
    centre, spread = DISTRIBUTIONS[data["distribution"]]
    names = {f"body_{k}_{p}" for k in range(n_linear) for p in ("weight", "bias")}
    names |= {f"{h}_{p}" for h in (centre, spread) for p in ("weight", "bias")}
    arrays = _arrays(npz, names)

    def linear(prefix: str) -> tuple[np.ndarray, np.ndarray]:
        w, b = arrays[f"{prefix}_weight"], arrays[f"{prefix}_bias"]
        if w.ndim != 2 or b.shape != (w.shape[0],):
            raise ValueError(f"{where}: {prefix} is not a linear layer (weight and bias)")
        return w, b

    body, k = [], 0
    for layer in data["body"]:
        if layer == "linear":
            body.append(linear(f"body_{k}"))
            k += 1
        else:
            body.append(layer)
    if data["distribution"] == "gaussian":
        actor = {
            "kind": "gaussian",
            "body": body,
            "head": [linear("mean")],
            "log_std": [linear("log_std")],
            "log_std_clip": float(data["log_std_clip"]),
            "features": None,
        }
    else:  # tanh_normal: ModelPolicy's squashed actor with TorchRL's scale mapping
        actor = {
            "kind": "squashed",
            "body": body,
            "head": [linear("loc")],
            "log_std": [linear("scale")],
            "std": "biased_softplus",
            "features": None,
        }
    latent = _check_shapes(body, obs_size, where)
    for head in ("head", "log_std"):
        if _check_shapes(actor[head], latent, where) != n_actions:
            raise ValueError(f"{where}: the actor's {head} does not output {n_actions} values")
    _finite(actor, where)
    return actor, meta, obs_size


def load(spec: str | Path, deterministic: bool = True):
    """The export at ``spec`` (a training folder holding ``policy_numpy.npz``, or the npz) as a
    ``ModelPolicy``: the loader registered under ``swarm_env.policy_loaders`` as ``numpy-npz``.
    ``UnknownPolicyFormat`` (so the next loader is tried) for any other path."""
    from training.policy.model_policy import ModelPolicy

    actor, meta, size = read_numpy_actor(spec)
    return ModelPolicy(actor, meta, size, str(spec), deterministic)
