"""A saved model's actor rebuilt as numpy layers from its file, every shape checked.

The weights come from ``policy.pth`` (``training.policy.state_dict``, nothing unpickled), the
options from the zip's JSON (``training.policy.model_file``); the actor is rebuilt from the state
dict, every shape checked against the environment's spaces.

The activation and net arch come from the ``swarm_env`` block (``actor``: written by
``swarm-env train`` since this loader), else from ``policy_kwargs``' readable attributes (e.g.
``"<class 'torch.nn.modules.activation.ReLU'>"``, matched against the activations ``ModelPolicy``
runs), else SB3's defaults (Tanh and 64-64 for PPO / A2C, ReLU and 256-256 for SAC, ReLU and
400-300 for TD3). A model that needs anything else (another features extractor, gSDE, other
layers) is a ValueError naming it, never a guess. The features extractors are named in the zip
by their class path, ``training.features.RangeChanges`` and ``training.features.NeighbourSet``
(``_EXTRACTORS``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from training.policy.model_file import (
    ALGORITHMS,
    META_KEY,
    _read_members,
    _unreadable,
    check_meta,
    read_bytes,
    read_data,
)
from training.policy.state_dict import read_state_dict

__all__ = ["ACTIVATIONS", "read_actor", "read_policy_weights"]

ACTIVATIONS = ("Tanh", "ReLU", "LeakyReLU", "ELU", "SiLU", "GELU")
"""Activation classes of ``torch.nn`` the numpy actor runs (with their default arguments)."""
_TORCH_ACTIVATION = re.compile(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>")
_EXTRACTORS = {
    "RangeChanges": "RangeChanges",
    "<class 'training.features.RangeChanges'>": "RangeChanges",
    "NeighbourSet": "NeighbourSet",
    "<class 'training.features.NeighbourSet'>": "NeighbourSet",
    "FlattenExtractor": "FlattenExtractor",
    "<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>": "FlattenExtractor",
}
# policy_kwargs that leave the deterministic and the sampled actor as this loader runs it
# (initialisation, optimiser, critics); use_sde / squash_output are accepted only when false.
_HARMLESS_KWARGS = {
    "net_arch",
    "activation_fn",
    "features_extractor_class",
    "features_extractor_kwargs",
    "ortho_init",
    "log_std_init",
    "optimizer_class",
    "optimizer_kwargs",
    "n_critics",
    "share_features_extractor",
    "normalize_images",
    "full_std",
    "use_expln",
    "clip_mean",
    "use_sde",
    "squash_output",
}


def read_policy_weights(path: str | Path, blob: bytes | None = None) -> dict[str, np.ndarray]:
    """Every weight of a saved model's ``policy.pth`` (the file ``path``, or its bytes ``blob``,
    read before), by name, in its stored dtype: no torch, nothing unpickled
    (``read_state_dict``); ValueError for a file it cannot read so."""
    path = Path(path)
    member = _read_members(path, ("policy.pth",), blob)["policy.pth"]
    try:
        return read_state_dict(member, f"{path}: policy.pth")
    except ValueError as err:
        raise _unreadable(path, str(err).removeprefix(f"{path}: ")) from None


def _state_dict(path: Path, blob: bytes) -> dict[str, np.ndarray]:
    """The actor's weights of ``policy.pth`` (of the model bytes ``blob``) as float64 arrays."""
    weights = read_policy_weights(path, blob)
    return {name: value.astype(np.float64) for name, value in weights.items()}


def _activation(spec: Any, where: str):
    name = spec
    if isinstance(spec, str) and (m := _TORCH_ACTIVATION.fullmatch(spec)):
        name = m.group(1)
    if name not in ACTIVATIONS:
        raise ValueError(
            f"{where}: activation {spec!r} is not one ModelPolicy runs ({', '.join(ACTIVATIONS)})"
        )
    return ("LeakyReLU", 0.01) if name == "LeakyReLU" else name


def _pi_arch(spec: Any, where: str) -> list[int]:
    if isinstance(spec, list) and spec and all(isinstance(x, dict) for x in spec):
        spec = spec[0]  # SB3's old net_arch=[dict(pi=..., vf=...)]
    if isinstance(spec, dict):
        spec = spec.get("pi")
    ok = isinstance(spec, list) and all(
        isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in spec
    )
    if not ok:
        raise ValueError(f"{where}: net_arch {spec!r} is not a list of layer sizes")
    return spec


def _actor_spec(data: dict, meta: dict, where: str) -> dict[str, Any]:
    """Activation, actor net arch and features extractor: the ``swarm_env`` block's ``actor``,
    else ``policy_kwargs``' readable attributes, else SB3's defaults."""
    algo = meta["algo"]
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ValueError(f"{where}: policy_kwargs is not a mapping")
    readable = {k: v for k, v in kwargs.items() if not k.startswith(":")}
    other = sorted(set(readable) - _HARMLESS_KWARGS)
    if other:
        raise ValueError(
            f"{where}: policy_kwargs {other} change the actor in ways ModelPolicy does not run"
        )
    if data.get("use_sde") is True or readable.get("use_sde") is True:
        raise ValueError(f"{where}: ModelPolicy does not run gSDE actors (use_sde)")
    if readable.get("squash_output") is True:
        raise ValueError(f"{where}: ModelPolicy does not run squashed on-policy actors")
    stored = meta.get("actor") or {}
    if not isinstance(stored, dict):
        raise ValueError(f"{where}: the stored actor description is not a mapping")
    default_act, default_arch = ALGORITHMS[algo].activation, list(ALGORITHMS[algo].net_arch)

    def pick(key, default):
        if key in stored:
            return stored[key]
        return readable[key] if readable.get(key) is not None else default

    activation = _activation(pick("activation_fn", default_act), where)
    arch = _pi_arch(pick("net_arch", default_arch), where)
    extractor = pick("features_extractor", readable.get("features_extractor_class"))
    extractor = "FlattenExtractor" if extractor is None else extractor
    if extractor not in _EXTRACTORS:
        raise ValueError(f"{where}: ModelPolicy cannot run the features extractor {extractor!r}")
    extractor_kwargs = pick("features_extractor_kwargs", {}) or {}
    if not isinstance(extractor_kwargs, dict):
        raise ValueError(f"{where}: features_extractor_kwargs is not a mapping")
    return {
        "activation": activation,
        "arch": arch,
        "extractor": _EXTRACTORS[extractor],
        "extractor_kwargs": extractor_kwargs,
    }


def _linear(state: dict, name: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    w, b = state.get(f"{name}.weight"), state.get(f"{name}.bias")
    if w is None or b is None or w.ndim != 2 or b.shape != (w.shape[0],):
        raise ValueError(f"{where}: policy.pth has no linear layer {name!r} (weight and bias)")
    return w, b


def _chain(state: dict, prefix: str, where: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The linear layers ``prefix{0,2,4,...}`` of an SB3 MLP (activations at the odd places)."""
    pattern = re.compile(re.escape(prefix) + r"(\d+)\.(weight|bias)")
    found = set()
    for key in state:
        if key.startswith(prefix):
            m = pattern.fullmatch(key)
            if m is None:
                raise ValueError(f"{where}: policy.pth has a layer ModelPolicy does not run: {key}")
            found.add(int(m.group(1)))
    index = sorted(found)
    if index != list(range(0, 2 * len(index), 2)):
        raise ValueError(f"{where}: the layers under {prefix!r} are not a plain MLP: {index}")
    return [_linear(state, f"{prefix}{i}", where) for i in index]


def _check_shapes(layers: list, size: int, where: str) -> int:
    """The output size of the linear layers in ``layers`` fed ``size`` inputs; ValueError."""
    for layer in layers:
        if isinstance(layer, tuple) and not isinstance(layer[0], str):
            if layer[0].shape[1] != size:
                raise ValueError(
                    f"{where}: a layer takes {layer[0].shape[1]} inputs where {size} arrive"
                )
            size = layer[0].shape[0]
    return size


def _mlp(linears: list, activation, last: bool) -> list:
    """Linear layers with ``activation`` after each (and after the last one if ``last``)."""
    out: list = []
    for k, layer in enumerate(linears):
        out.append(layer)
        if last or k < len(linears) - 1:
            out.append(activation)
    return out


def _features(spec: dict, options: dict, obs_size: int, state: dict, where: str):
    """``(features, size)``: the features extractor as ``ModelPolicy`` runs it (None for SB3's
    Flatten; ``{"name", "frame_size", "history", "dim"}`` for RangeChanges, with ``hidden`` and
    the ``phi`` layers for NeighbourSet) and the length of what it gives the actor's body."""
    name = spec["extractor"]
    if name == "FlattenExtractor":
        return None, obs_size
    from swarm_env.task.observations import encoding_class, make_encoding
    from training.inputs import check_requests, neighbour_set_size, range_change_size, row_size

    mode = options.get("obs_mode", "sorted")
    encoding = encoding_class(mode)
    history = options.get("history", 0)
    if encoding is None or not encoding.neighbour_set or history < 1:
        raise ValueError(
            f"{where}: {name} needs observations of one range per neighbour slot (sorted) "
            "with history >= 1"
        )
    frame = make_encoding(mode, options["n_agents"], max_neighbors=options.get("max_neighbors"))
    slots = frame.neighbour_slots()
    expected = {"frame_size": frame.frame_size, "history": history, "dim": options.get("dim", 2)}
    given = dict(spec["extractor_kwargs"])
    if name == "NeighbourSet":
        prefix = next((p for p in _SET_PREFIXES if f"{p}phi.0.weight" in state), None)
        if prefix is None:
            raise ValueError(f"{where}: policy.pth has no NeighbourSet layers (phi)")
        phi = _chain(state, f"{prefix}phi.", where)
        requests = given.get("requests", False)  # models from before these options have neither
        check_requests(requests, f"{where}: NeighbourSet")
        width = row_size(expected["history"], expected["dim"], requests)
        if len(phi) != 2 or phi[0][0].shape[1] != width:
            raise ValueError(
                f"{where}: NeighbourSet's phi is not two layers over its {width} row inputs"
            )
        expected["hidden"] = phi[-1][0].shape[0]
        ranked = given.get("ranked", 0)
        if isinstance(ranked, bool) or not isinstance(ranked, int) or not 0 <= ranked <= slots:
            raise ValueError(f"{where}: NeighbourSet's ranked must be an integer in [0, {slots}]")
        expected["ranked"], expected["requests"] = ranked, requests
        given = {"ranked": ranked, "requests": requests, **given} if given else given
    if given and given != expected:
        raise ValueError(
            f"{where}: {name} arguments {given} do not fit the stored environment options "
            f"({expected})"
        )
    if name == "NeighbourSet":
        size = neighbour_set_size(
            expected["hidden"], expected["history"], expected["dim"], expected["ranked"]
        )
        return dict(expected, name=name, phi=_mlp(phi, "Tanh", last=True)), size
    return dict(expected, name=name), range_change_size(**expected)


_SET_PREFIXES = ("pi_features_extractor.", "features_extractor.")
"""Where SB3's on-policy actor keeps its features extractor's layers (shared or its own)."""


def _extractor_key(key: str, features: dict | None) -> bool:
    """Whether ``key`` of policy.pth is a features extractor's, other than a NeighbourSet's
    ``phi`` layers (which the actor reads) or the critic's own copy of them."""
    if not key.startswith(("features_extractor.", "pi_features_extractor.", "vf_features_")):
        return False
    if features is not None and features["name"] == "NeighbourSet":
        return not re.fullmatch(r"(pi_|vf_)?features_extractor\.phi\.\d+\.(weight|bias)", key)
    return True


def _finite(actor: dict, where: str) -> None:
    phi = (actor.get("features") or {}).get("phi", [])
    arrays = [
        a
        for layer in actor["body"] + actor["head"] + phi
        if isinstance(layer, tuple)
        for a in layer
        if isinstance(a, np.ndarray)
    ]
    log_std = actor.get("log_std")
    if isinstance(log_std, np.ndarray):
        arrays.append(log_std)
    elif log_std is not None:
        arrays += [a for layer in log_std for a in layer]
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{where}: the actor's weights are not all finite")


def read_actor(path: str | Path) -> tuple[dict[str, Any], dict[str, Any], int]:
    """``(actor, meta, obs_size)`` of a saved model: ``ModelPolicy``'s numpy actor (as
    ``training.policy.model_policy.extract_actor`` gives it from a live SB3 model), the checked
    ``swarm_env`` block and the observation length. Unpickles nothing; ValueError for any file
    it cannot run exactly (see the module docstring)."""
    from gymnasium import spaces

    path = Path(path)
    where = str(path)
    blob = read_bytes(path)  # read once: the options and the weights come from the same bytes
    data = read_data(path, blob)
    meta, env = check_meta(data.get(META_KEY), where)
    agent = env.possible_agents[0]
    obs_space, action_space = env.observation_space(agent), env.action_space(agent)
    obs_size = int(np.prod(obs_space.shape))
    saved_shape = (data.get("observation_space") or {}).get("_shape")
    if saved_shape is not None and list(saved_shape) != [obs_size]:
        raise ValueError(
            f"{where}: the model observes shape {tuple(saved_shape)}, its stored environment "
            f"options give ({obs_size},)"
        )
    spec = _actor_spec(data, meta, where)
    state = _state_dict(path, blob)
    features, size = _features(spec, meta["env"], obs_size, state, where)
    act = spec["activation"]
    discrete = isinstance(action_space, spaces.Discrete)
    n_actions = int(action_space.n) if discrete else int(np.prod(action_space.shape))
    algo = meta["algo"]
    kind = ALGORITHMS[algo].actor
    if kind == "on_policy":
        for key in state:
            if _extractor_key(key, features) or key.startswith("mlp_extractor.s"):
                raise ValueError(f"{where}: policy.pth has a layer ModelPolicy does not run: {key}")
        body_linear = _chain(state, "mlp_extractor.policy_net.", where)
        arch = [w.shape[0] for w, _ in body_linear]
        body, head = _mlp(body_linear, act, last=True), [_linear(state, "action_net", where)]
        if discrete:
            actor = {"kind": "categorical", "body": body, "head": head, "features": features}
        else:
            log_std = state.get("log_std")
            if log_std is None or log_std.shape != (n_actions,):
                raise ValueError(f"{where}: policy.pth has no log_std of shape ({n_actions},)")
            actor = {
                "kind": "gaussian",
                "body": body,
                "head": head,
                "log_std": log_std,
                "features": features,
            }
    else:
        if kind == "sac":
            body_linear = _chain(state, "actor.latent_pi.", where)
            arch = [w.shape[0] for w, _ in body_linear]
            body, head = _mlp(body_linear, act, last=True), [_linear(state, "actor.mu", where)]
            log_std = [_linear(state, "actor.log_std", where)]
            expected = {f"actor.{n}.{p}" for n in ("mu", "log_std") for p in ("weight", "bias")}
            expected |= {k for k in state if k.startswith("actor.latent_pi.")}
        else:  # td3: actor.mu is the whole MLP, then tanh
            linears = _chain(state, "actor.mu.", where)
            if not linears:
                raise ValueError(f"{where}: policy.pth has no actor.mu layers")
            arch = [w.shape[0] for w, _ in linears[:-1]]
            body, head, log_std = [], _mlp(linears, act, last=False), None
            expected = {k for k in state if k.startswith("actor.mu.")}
        extra = sorted(k for k in state if k.startswith("actor.") and k not in expected)
        if extra:
            raise ValueError(f"{where}: policy.pth has layers ModelPolicy does not run: {extra}")
        actor = {
            "kind": "squashed",
            "body": body,
            "head": head,
            "log_std": log_std,
            "features": features,
        }
    if arch != spec["arch"]:
        raise ValueError(
            f"{where}: the actor's layers are {arch} wide, its stored net_arch says {spec['arch']}"
        )
    latent = _check_shapes(actor["body"], size, where)
    if _check_shapes(actor["head"], latent, where) != n_actions:
        raise ValueError(f"{where}: the actor does not output the {n_actions} action values")
    if actor["kind"] == "squashed" and actor["log_std"] is not None:
        if _check_shapes(actor["log_std"], latent, where) != n_actions:
            raise ValueError(f"{where}: the actor's log_std does not fit its action size")
    _finite(actor, where)
    return actor, meta, obs_size
