"""A trained Stable-Baselines3 model as a ``baselines.policies.Policy``.

``ModelPolicy.load("DIR/model.zip")`` (or ``"DIR"``) reads the model and the environment options
it was trained with (``swarm-env train`` stores them in the zip as the model attribute
``swarm_env``) and acts for a batch of swarms through the core's study runner, so
``swarm-env evaluate --policy DIR/model.zip`` compares it with the baselines on identical
starts and seeds. Loading unpickles nothing (``training.policy.model_file``): the weights come
through ``torch.load(weights_only=True)``, the options and the network's description from the zip's
JSON, every member's size is bounded (64 MiB each, 256 MiB in all) before it is read, and the
options are checked as the environment checks them. A zip that SB3's own ``load`` would run
code from evaluates without running any of it. (``load_model``, SB3's ``load``, unpickles: only
``--resume`` uses it, on checkpoints signed by this user's ``swarm-env train``;
``training.policy.signing``.)

The runner hands the policy the agents' range view (``Policy.observe``); the policy encodes it
with the model's own encoding, exactly as the environment it was trained in does (the same
``swarm_env.task.observations`` encoding, from the same ranges), and keeps the history of frames and
of its own requests in a batch ``RangeEncoder``, as the environment keeps it. Actions become
body-frame requests with the environment's action type (``swarm_env.task.actions.ACTIONS``).

The actor network is numpy (linear layers and Tanh / ReLU / LeakyReLU / ELU / SiLU / GELU
activations: SB3's MLP policies): evaluation needs no torch, the study's worker processes get
plain arrays, and a batch of thousands of agents costs a few matrix products. The
deterministic action is the Gaussian mean clipped to the action box (PPO, A2C), the squashed
mean ``tanh(mu)`` (SAC, TD3, and TorchRL's ``TanhNormal`` actors exported by
``training.policy.numpy_policy``), or the arg-max logit (discrete actions), as SB3's
``predict(deterministic=True)``; ``deterministic=False`` samples as the trained policy did.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policies import Policy
from swarm_env import memory
from swarm_env.task.actions import ACTIONS, unit_requests
from swarm_env.task.observations import RangeEncoder, make_encoding
from training.policy.actor import read_actor
from training.policy.model_file import ALGORITHMS, META_KEY, read_meta
from training.policy.model_file import algorithm_class as _algorithm_class

__all__ = [
    "ALGORITHMS",
    "META_KEY",
    "ModelPolicy",
    "describe_actor",
    "load_model",
    "read_model_meta",
]


def model_path(spec: str | Path) -> Path:
    """``spec`` itself, or ``spec/model.zip`` for a training folder."""
    path = Path(spec)
    return path / "model.zip" if path.is_dir() else path


def read_model_meta(spec: str | Path) -> dict[str, Any]:
    """The ``swarm_env`` block of a saved model (``algo``, ``env`` options), without torch and
    without unpickling anything; the options checked as the environment checks them.

    ValueError when the file is missing, not a readable SB3 zip, over the size bounds, or was
    not saved by ``swarm-env train`` (no environment options, or invalid ones).
    """
    return read_meta(model_path(spec))


def load_model(spec: str | Path, env=None, blob: bytes | None = None, **kwargs):
    """The SB3 model of a ``model.zip`` or checkpoint (``algo`` from its options), on the CPU;
    with ``blob`` (the file's bytes, read and checked before: ``--resume``), from those bytes,
    never from the file again.

    SB3's ``load`` unpickles the zip's serialised items: this runs whatever code the file holds.
    Call it only on files you trust like a script (``--resume`` checks the signature first);
    ``ModelPolicy.load`` evaluates a model without it. ValueError (one line) for any failure.
    """
    import io

    path = model_path(spec) if blob is None else Path(spec)
    meta = read_meta(path, blob)
    cls = _algorithm_class(meta["algo"])
    try:
        return cls.load(path if blob is None else io.BytesIO(blob), env=env, device="cpu", **kwargs)
    except Exception as err:  # whatever SB3 or the unpickler raise: one line, no traceback
        reason = " ".join(str(err).split())[:300] or type(err).__name__
        raise ValueError(
            f"{path} could not be loaded as a {meta['algo']} model: {type(err).__name__}: {reason}"
        ) from None


def observation_size(options: dict[str, Any], n_agents: int, dim: int) -> int:
    """The observation length of the environment ``options`` at ``n_agents`` and ``dim``."""
    encoding = make_encoding(
        options.get("obs_mode", "sorted"),
        n_agents,
        max_neighbors=options.get("max_neighbors") or None,
        bins=int(options.get("bins", 16)),
    )
    return memory.observation_size(encoding.frame_size, int(options.get("history", 0)), dim)


SOFTPLUS_MIN = 0.01
"""The floor of ``biased_softplus`` (TensorDict's ``biased_softplus_1.0``: ``min_val``)."""
SCALE_LB = 1e-4
"""The least scale TensorDict's ``NormalParamExtractor`` lets through (its ``scale_lb``)."""


def biased_softplus(x: np.ndarray) -> np.ndarray:
    """TensorDict's ``biased_softplus_1.0`` scale mapping, as ``NormalParamExtractor`` applies
    it (BenchMARL's actors): ``softplus(x + c) + 0.01`` with ``c = log(expm1(0.99))``, so 0
    maps to 1, floored at ``SCALE_LB``."""
    shift = math.log(math.expm1(1.0 - SOFTPLUS_MIN))
    return np.maximum(np.logaddexp(0.0, x + shift) + SOFTPLUS_MIN, SCALE_LB)


def _gelu(x: np.ndarray) -> np.ndarray:
    return 0.5 * x * (1.0 + np.vectorize(math.erf)(x / math.sqrt(2.0)))


# Layers hold activation names, not functions: the policy is pickled to the study's workers.
_ACTIVATIONS = {
    "Tanh": np.tanh,
    "ReLU": lambda x: np.maximum(x, 0.0),
    "ELU": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "SiLU": lambda x: x / (1.0 + np.exp(-x)),
    "GELU": _gelu,
}


def _layers(module) -> list:
    """A torch Sequential (or one Linear) as a list of ``(W, b)`` and activation names."""
    import torch.nn as nn

    mods = list(module) if isinstance(module, nn.Sequential) else [module]
    out: list = []
    for m in mods:
        if isinstance(m, nn.Linear):
            w = m.weight.detach().cpu().numpy().astype(np.float64)
            b = m.bias.detach().cpu().numpy().astype(np.float64) if m.bias is not None else 0.0
            out.append((w, b))
        elif isinstance(m, nn.LeakyReLU):
            out.append(("LeakyReLU", float(m.negative_slope)))
        elif type(m).__name__ in _ACTIVATIONS:
            out.append(type(m).__name__)
        elif isinstance(m, (nn.Identity, nn.Flatten)):
            continue
        else:
            raise ValueError(f"ModelPolicy cannot run layer {type(m).__name__} without torch")
    return out


def _forward(layers: list, x: np.ndarray) -> np.ndarray:
    for layer in layers:
        if isinstance(layer, str):
            x = _ACTIVATIONS[layer](x)
        elif isinstance(layer[0], str):  # ("LeakyReLU", slope)
            x = np.where(x > 0, x, layer[1] * x)
        else:
            x = x @ layer[0].T + layer[1]
    return x


def extract_actor(model) -> dict[str, Any]:
    """The actor of an SB3 MLP policy as numpy layers: ``{"kind", "body", "head", ...}``."""
    from gymnasium import spaces

    policy = model.policy
    discrete = isinstance(model.action_space, spaces.Discrete)
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC / TD3
        actor = policy.actor
        if getattr(actor, "use_sde", False):
            raise ValueError("ModelPolicy does not run gSDE actors")
        if hasattr(actor, "latent_pi"):  # SAC: latent, then the mean and log-std heads
            body = _layers(actor.latent_pi)
            head = _layers(actor.mu)
            log_std = _layers(actor.log_std)
        else:  # TD3: mu is the whole MLP ending in Tanh, which "squashed" applies
            body, head, log_std = [], _layers(actor.mu), None
            if head[-1:] != ["Tanh"]:
                raise ValueError("ModelPolicy expects a TD3 actor ending in Tanh")
            head = head[:-1]
        out = {"kind": "squashed", "body": body, "head": head, "log_std": log_std}
        return dict(out, features=_features(actor.features_extractor))
    if getattr(policy, "squash_output", False) or getattr(policy, "use_sde", False):
        raise ValueError("ModelPolicy does not run gSDE / squashed on-policy actors")
    body = _layers(policy.mlp_extractor.policy_net)
    head = _layers(policy.action_net)
    features = _features(getattr(policy, "pi_features_extractor", policy.features_extractor))
    if discrete:
        return {"kind": "categorical", "body": body, "head": head, "features": features}
    log_std = policy.log_std.detach().cpu().numpy().astype(np.float64)
    return {
        "kind": "gaussian",
        "body": body,
        "head": head,
        "log_std": log_std,
        "features": features,
    }


def _features(extractor) -> dict[str, Any] | None:
    """The features extractor as ``_act`` runs it (``training.policy.actor._features``' form):
    None for SB3's Flatten."""
    name = type(extractor).__name__
    if name == "FlattenExtractor":
        return None
    if name not in ("RangeChanges", "NeighbourSet"):
        raise ValueError(f"ModelPolicy cannot run the features extractor {name} without torch")
    out = {"name": name, **_extractor_kwargs(extractor)}
    if name == "NeighbourSet":
        out["phi"] = _layers(extractor.phi)
    return out


def _extractor_kwargs(extractor) -> dict[str, int]:
    names = ("frame_size", "history", "dim", "hidden", "ranked", "requests")
    return {k: getattr(extractor, k) for k in names if hasattr(extractor, k)}


FORWARDS = ("blas", "fixed")
"""How ``ModelPolicy`` runs its networks: ``"blas"`` (numpy's matrix products, float32 ``phi``
as torch runs it: the forward every committed evaluation was made with) or ``"fixed"``
(``training.policy.fixed_forward``: float64 in one order of operations, the same bits on every
CPU, for any thread count and batch, and at large swarms several times faster)."""


def check_forward(forward: str) -> str:
    """``forward`` if it is one of ``FORWARDS``, else ValueError."""
    if forward not in FORWARDS:
        raise ValueError(f"forward must be one of {', '.join(FORWARDS)}, got {forward!r}")
    return forward


_FIXED: dict = {}
"""``id(layers) -> (layers, dense_layers(layers))``: the fixed forward's float32 weights, made
once per layer list (the list kept, so the id stays its own); a few models' worth at most."""


def fixed_steps(layers: list) -> list:
    """``training.policy.fixed_forward.dense_layers(layers)``, converted once per list."""
    from training.policy.fixed_forward import dense_layers

    kept = _FIXED.get(id(layers))
    if kept is None or kept[0] is not layers:
        if len(_FIXED) >= 64:
            _FIXED.clear()
        kept = _FIXED[id(layers)] = (layers, dense_layers(layers))
    return kept[1]


def _fixed_pool(phi: list):
    """The fixed forward's ``pool`` for ``neighbour_set_features``: ``phi`` on the packed rows,
    block by block, then each agent's mean and max."""
    from training.policy.fixed_forward import BLOCK, fixed_forward, pool

    def run(rows: np.ndarray, counts: np.ndarray) -> np.ndarray:
        width = phi[-1][0].shape[1]
        out = np.empty((len(counts), 2 * width), dtype=np.float32)
        ends = np.cumsum(counts)
        first = 0
        while first < len(counts):  # whole agents, about BLOCK rows at a time (cache-sized)
            start = int(ends[first - 1]) if first else 0
            last = max(int(np.searchsorted(ends, start + BLOCK, side="right")), first + 1)
            hidden = fixed_forward(phi, rows[start : ends[last - 1]])
            pool(hidden, counts[first:last], out[first:last])
            first = last
        return out

    return run


def run_features(
    features: dict[str, Any] | None, x: np.ndarray, forward: str = "blas"
) -> np.ndarray:
    """What the actor's body reads, from observations ``x`` ``(rows, obs_dim)``, float64
    (``forward``: ``FORWARDS``)."""
    if features is None:
        return x
    from training.inputs import neighbour_set_features, range_change_features

    frame_size, history = features["frame_size"], features["history"]
    if features["name"] == "NeighbourSet" and check_forward(forward) == "fixed":
        return neighbour_set_features(
            x,
            frame_size,
            history,
            None,
            features.get("ranked", 0),
            features.get("requests", False),
            pool=_fixed_pool(fixed_steps(features["phi"])),
        )
    if features["name"] == "NeighbourSet":
        # float32, as torch runs it: the per-neighbour network is most of the actor's work.
        phi = [
            layer if isinstance(layer, str) else tuple(np.asarray(a, np.float32) for a in layer)
            for layer in features["phi"]
        ]
        return neighbour_set_features(
            x,
            frame_size,
            history,
            lambda r: _forward(phi, r),
            features.get("ranked", 0),
            features.get("requests", False),
        )
    return range_change_features(x, frame_size, history).astype(np.float64)


def describe_actor(model) -> dict[str, Any]:
    """What ``swarm-env train`` stores as ``swarm_env.actor``: the activation's class name, the
    actor's hidden layer sizes and the features extractor (so a loader needs no pickle)."""
    import torch.nn as nn

    policy = model.policy
    activation = getattr(policy, "activation_fn", nn.Tanh)
    if hasattr(policy, "actor"):
        linears = [m for m in policy.actor.modules() if isinstance(m, nn.Linear)]
        mu = policy.actor.mu
        sizes = [m.out_features for m in linears if m is not mu and m is not policy.actor.log_std]
        if not hasattr(policy.actor, "latent_pi"):  # TD3: the last layer of mu is the output
            sizes = sizes[:-1]
        extractor = policy.actor.features_extractor
    else:
        net = policy.mlp_extractor.policy_net
        sizes = [m.out_features for m in net.modules() if isinstance(m, nn.Linear)]
        extractor = getattr(policy, "pi_features_extractor", policy.features_extractor)
    name = type(extractor).__name__
    kwargs = _extractor_kwargs(extractor) if name in ("RangeChanges", "NeighbourSet") else {}
    return {
        "activation_fn": activation.__name__,
        "net_arch": sizes,
        "features_extractor": name,
        "features_extractor_kwargs": kwargs,
    }


class ModelPolicy(Policy):
    """A trained direction policy (range-only): acts with the model's actor on re-encoded ranges.

    Build with ``ModelPolicy.load(path)`` or ``ModelPolicy.from_model(model, meta)``.
    """

    name = "model"
    observes = True
    privileged = False
    isotropic = False
    trained = True

    def __init__(
        self,
        actor: dict,
        meta: dict,
        obs_size: int,
        label: str,
        deterministic=True,
        forward: str = "blas",
    ):
        self.actor = actor
        self.forward = forward
        self.meta = meta
        self.options = dict(meta["env"])
        self.obs_size = int(obs_size)
        self.label = label
        self.deterministic = bool(deterministic)
        self.body_frame = not bool(self.options.get("compass", False))
        self.action_type = self.options.get("action_type", "vector")
        self.trained_n = int(self.options.get("n_agents", 10))
        self.trained_dim = int(self.options.get("dim", 2))
        self.full_radius = bool(meta.get("full_radius", False))
        self.encoder: RangeEncoder | None = None

    @classmethod
    def load(
        cls, spec: str | Path, deterministic: bool = True, forward: str = "blas"
    ) -> ModelPolicy:
        """Load a ``model.zip`` (or a training folder holding one) saved by ``swarm-env train``,
        without unpickling anything (``training.policy.actor.read_actor``): ValueError for a
        file that is missing, corrupt, over the size bounds (64 MiB a member, 256 MiB in all), holds
        invalid options, or a network this numpy actor cannot run exactly. ``forward``: how
        the networks run (``FORWARDS``: ``"blas"``, or ``"fixed"``, the same bits on every
        CPU)."""
        actor, meta, size = read_actor(model_path(spec))
        return cls(actor, meta, size, str(spec), deterministic, forward)

    @classmethod
    def from_model(
        cls, model, meta: dict, label: str = "model", deterministic: bool = True
    ) -> ModelPolicy:
        """Wrap an in-memory SB3 model trained on the environment options ``meta["env"]``."""
        size = int(np.prod(model.observation_space.shape))
        return cls(extract_actor(model), meta, size, label, deterministic)

    @property
    def forward(self) -> str:
        """How the networks run (``FORWARDS``); setting ``"fixed"`` checks, before any work,
        that the fixed forward runs every layer (ValueError otherwise)."""
        return self._forward_kind

    @forward.setter
    def forward(self, value: str) -> None:
        check_forward(value)
        if value == "fixed":
            actor = self.actor
            features = actor.get("features") or {}
            for layers in (features.get("phi"), actor["body"], actor["head"], actor.get("log_std")):
                if isinstance(layers, list):
                    fixed_steps(layers)
        self._forward_kind = value

    def describe(self) -> str:
        return self.label if self.forward == "blas" else f"{self.label} (forward={self.forward})"

    # -- the Policy interface -------------------------------------------------------------

    @property
    def any_size(self) -> bool:
        """Whether the model reads its neighbours as a set (``NeighbourSet``): the same
        features for any number of padding slots, so it runs at every ``n_agents``."""
        return (self.actor.get("features") or {}).get("name") == "NeighbourSet"

    def check_setting(self, n_agents: int, dim: int) -> None:
        """ValueError, before any work, when ``n_agents`` and ``dim`` do not fit the model (a
        set model runs at any ``n_agents``; the others need the slots they were trained on)."""
        opts = self.options
        if dim != self.trained_dim:
            raise ValueError(
                f"model {self.label} was trained in dim {self.trained_dim}; this evaluation "
                f"has dim {dim}"
            )
        size = observation_size(opts, n_agents, dim)
        if size != self.obs_size:
            raise ValueError(
                f"model {self.label} expects observations of shape ({self.obs_size},) "
                f"(obs_mode={opts.get('obs_mode', 'sorted')!r}, "
                f"max_neighbors={opts.get('max_neighbors')}, history={opts.get('history', 0)}, "
                f"trained with n_agents={self.trained_n}); this evaluation with "
                f"n_agents={n_agents} gives shape ({size},)"
            )
        padded = opts.get("max_neighbors") and opts["max_neighbors"] > n_agents - 1
        if padded and not self.any_size:
            raise ValueError(
                f"model {self.label} uses max_neighbors={opts['max_neighbors']}, more than "
                f"n_agents - 1 = {n_agents - 1}"
            )

    def reset(self, batch: int, n: int, dim: int, rng: np.random.Generator) -> None:
        self.check_setting(n, dim)
        super().reset(batch, n, dim, rng)
        opts = self.options
        self.encoder = RangeEncoder(
            opts.get("obs_mode", "sorted"),
            n,
            dim,
            1.0,
            opts.get("max_neighbors") or n - 1,
            int(opts.get("bins", 16)),
            int(opts.get("history", 0)),
            batch=batch,
        )
        self.action = ACTIONS[self.action_type](dim, int(opts.get("n_directions", 8)))
        self._last = None

    def observe(self, view, visibility: float) -> np.ndarray:
        """The model's frames ``(batch, n, frame_size)`` of a batch's range view: its encoding."""
        return self.encoder.encoding.frames(view, visibility)

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("a trained model needs the range observation (observe(view))")
        frame = np.asarray(obs, dtype=np.float32)
        if self._last is None:
            stacked = self.encoder.reset(frame)
        else:
            stacked = self.encoder.push(frame, self._last)
        self.observation = stacked  # what the model saw, (batch, n, obs_dim) float32
        batch, n = stacked.shape[:2]
        x = stacked.reshape(batch * n, -1).astype(np.float64)
        actions = self._act(x, rng)
        if self.full_radius:
            actions = unit_requests(actions)
        requests = self.action.decode(actions).reshape(batch, n, self.shape[2])
        self._last = requests
        return requests

    def _forward_fn(self):
        """``_forward`` (BLAS) or the fixed forward on the same layer lists."""
        if self.forward == "blas":
            return _forward
        from training.policy.fixed_forward import fixed_forward

        return lambda layers, x: fixed_forward(fixed_steps(layers), x).astype(np.float64)

    def _act(self, x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        actor = self.actor
        x = run_features(actor.get("features"), x, self.forward)
        _forward = self._forward_fn()
        latent = _forward(actor["body"], x)
        head = _forward(actor["head"], latent)
        if actor["kind"] == "categorical":
            if self.deterministic:
                return head.argmax(axis=1)
            logits = head - head.max(axis=1, keepdims=True)
            p = np.exp(logits)
            p /= p.sum(axis=1, keepdims=True)
            u = rng.random((p.shape[0], 1))
            return np.minimum((p.cumsum(axis=1) < u).sum(axis=1), p.shape[1] - 1)
        if actor["kind"] == "gaussian":
            if not self.deterministic:
                log_std = actor["log_std"]
                if isinstance(log_std, list):  # state-dependent (RLlib's exported heads)
                    clip = actor["log_std_clip"]
                    log_std = np.clip(_forward(log_std, latent), -clip, clip)
                head = head + np.exp(log_std) * rng.standard_normal(head.shape)
            return np.clip(head, -1.0, 1.0)
        if not self.deterministic and actor["log_std"] is not None:
            spread = _forward(actor["log_std"], latent)
            if actor.get("std") == "biased_softplus":  # TorchRL's TanhNormal (numpy_policy)
                std = biased_softplus(spread)
            else:  # SB3's SAC: a log-std head, clipped as SB3 clips it
                std = np.exp(np.clip(spread, -20.0, 2.0))
            head = head + std * rng.standard_normal(head.shape)
        return np.tanh(head)
