"""A saved model read without running any of it: its options and its actor's weights.

A Stable-Baselines3 zip holds ``data`` (JSON: every item JSON cannot hold is cloudpickled into
base64 under ``":serialized:"``, beside a readable copy of its plain attributes), ``policy.pth``
(the policy's state dict, torch's zip format), the optimiser's state and a few text members.
SB3's ``load`` unpickles every serialised item, so a crafted zip runs code on load. Here nothing
is unpickled:

- ``data`` is parsed as JSON; only plain values are read (the ``swarm_env`` block that
  ``swarm-env train`` writes, ``use_sde``, the observation shape, and the readable attributes of
  ``policy_kwargs``: net arch, activation, features extractor); no ``":serialized:"`` item is
  decoded;
- ``policy.pth`` goes through ``read_state_dict``, a reader of torch's zip format written for
  state dicts: its unpickler resolves only the four names a state dict of float tensors uses,
  each to numpy code of this module, and refuses every other global before looking it up; the
  storages' and tensors' sizes are checked against the file. No torch is needed;
- the environment options are checked as the environment checks them (the environment is
  constructed from them; ValueError otherwise), and the actor is rebuilt as numpy layers from the
  state dict, every shape checked against the environment's spaces.

The activation and net arch come from the ``swarm_env`` block (``actor``: written by
``swarm-env train`` since this loader), else from ``policy_kwargs``' readable attributes (e.g.
``"<class 'torch.nn.modules.activation.ReLU'>"``, matched against the activations ``ModelPolicy``
runs), else SB3's defaults (Tanh and 64-64 for PPO / A2C, ReLU and 256-256 for SAC, ReLU and
400-300 for TD3). A model that needs anything else (another features extractor, gSDE, other
layers) is a ValueError naming it, never a guess.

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
import io
import json
import math
import pickle
import re
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import checks, files

__all__ = [
    "ACTIVATIONS",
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
    "read_actor",
    "read_policy_weights",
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
    "net_arch", "activation_fn", "features_extractor_class", "features_extractor_kwargs",
    "ortho_init", "log_std_init", "optimizer_class", "optimizer_kwargs", "n_critics",
    "share_features_extractor", "normalize_images", "full_std", "use_expln", "clip_mean",
    "use_sde", "squash_output",
}  # fmt: skip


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
    except (zipfile.BadZipFile, KeyError, OSError, EOFError, zlib.error,
            NotImplementedError, RuntimeError) as err:  # fmt: skip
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
    action_type = options.get("action_type", "vector")
    if meta.get("full_radius") and action_type != "vector":
        raise ValueError(f"{where}: full_radius applies to action_type 'vector' only")
    if ALGORITHMS[algo].continuous_only and action_type == "discrete":
        raise ValueError(f"{where}: {algo} needs continuous actions, the options say 'discrete'")
    return meta, env


def read_meta(path: str | Path, blob: bytes | None = None) -> dict[str, Any]:
    """The checked ``swarm_env`` block of a saved model (or of its bytes ``blob``); ValueError
    as ``check_meta``."""
    path = Path(path)
    return check_meta(read_data(path, blob).get(META_KEY), str(path))[0]


# -- the actor ----------------------------------------------------------------------------------


# -- policy.pth without torch ------------------------------------------------------------------
#
# torch's zip format: ``<root>/data.pkl`` (a pickle of the state dict), ``<root>/data/<key>`` (one
# raw storage per key), ``<root>/byteorder`` ("little" or "big"; absent in old files: little).
# The pickle is read by ``_StateDictUnpickler``: its ``find_class`` resolves only the four names
# a state dict of float tensors uses, each to a function of this module (never to torch or to
# the named object), and its ``persistent_load`` hands out the storages read from the zip, their
# sizes checked. Any other global (os.system, builtins.eval, ...) is refused before it is looked
# up, so nothing the file names is ever imported or called.

_STORAGE_DTYPES = {"FloatStorage": "f4", "DoubleStorage": "f8", "HalfStorage": "f2"}
"""The storages of float tensors numpy holds exactly, by their name in ``torch``."""


class _Storage:
    """A storage class named by the pickle (``torch.FloatStorage``...): its numpy dtype."""

    __slots__ = ("name", "dtype")

    def __init__(self, name: str, dtype: str):
        self.name, self.dtype = name, dtype

    def __setstate__(self, state):
        raise pickle.UnpicklingError("policy.pth sets the state of a storage class")


class _Tensor:
    """A tensor rebuilt from a storage: a read-only numpy array (BUILD on it is refused)."""

    __slots__ = ("array",)

    def __init__(self, array: np.ndarray):
        self.array = array

    def __setstate__(self, state):
        raise pickle.UnpicklingError("policy.pth sets the state of a tensor")


class _StateDict(dict):
    """What ``collections.OrderedDict()`` gives in the pickle: a plain dict. The ``BUILD`` that
    torch writes after it (the ``_metadata`` attribute: module versions) is accepted and dropped;
    any other state is refused."""

    def __setstate__(self, state):
        if not isinstance(state, dict) or set(state) - {"_metadata"}:
            raise pickle.UnpicklingError("policy.pth sets attributes of a dict (not _metadata)")


def _ordered_dict(*args):
    if args:
        raise pickle.UnpicklingError("policy.pth builds an OrderedDict from arguments")
    return _StateDict()


def _index(value, what: str) -> tuple[int, ...]:
    ok = isinstance(value, tuple) and all(
        isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**62 for x in value
    )
    if not ok:
        raise pickle.UnpicklingError(f"policy.pth: a tensor's {what} is not a tuple of sizes")
    return value


def _rebuild_tensor(storage, offset, size, stride, requires_grad, hooks, metadata=None):
    """``torch._utils._rebuild_tensor_v2`` in numpy: the view of ``storage`` at ``offset`` with
    ``size`` and ``stride`` (in elements), bounds checked, copied out."""
    if not isinstance(storage, np.ndarray):
        raise pickle.UnpicklingError("policy.pth: a tensor is not built on a storage")
    if not isinstance(offset, int) or isinstance(offset, bool) or offset < 0:
        raise pickle.UnpicklingError("policy.pth: a tensor's storage offset is not a size")
    size, stride = _index(size, "shape"), _index(stride, "stride")
    if len(size) != len(stride) or len(size) > 8:
        raise pickle.UnpicklingError("policy.pth: a tensor's shape and stride do not match")
    if not isinstance(requires_grad, bool) or not isinstance(hooks, dict) or hooks:
        raise pickle.UnpicklingError("policy.pth: a tensor has gradient hooks")
    if metadata is not None and not (isinstance(metadata, dict) and not metadata):
        raise pickle.UnpicklingError("policy.pth: a tensor carries metadata")
    if any(s == 0 and n > 1 for n, s in zip(size, stride, strict=True)):
        raise pickle.UnpicklingError(
            "policy.pth: a tensor repeats its storage (a zero stride), which no saved state "
            "dict holds"
        )
    count = math.prod(size)
    if count * storage.itemsize > MAX_MEMBER_BYTES:
        raise pickle.UnpicklingError(
            f"policy.pth: a tensor of shape {size} is over the bound of {MAX_MEMBER_BYTES:,} bytes"
        )
    if count == 0:
        return _Tensor(np.zeros(size, dtype=storage.dtype.newbyteorder("=")))
    last = offset + sum((n - 1) * s for n, s in zip(size, stride, strict=True))
    if last >= storage.size:
        raise pickle.UnpicklingError(
            f"policy.pth: a tensor of shape {size} at offset {offset} reaches past its storage "
            f"of {storage.size} elements"
        )
    view = np.lib.stride_tricks.as_strided(
        storage[offset:], shape=size, strides=[s * storage.itemsize for s in stride],
        writeable=False,
    )  # fmt: skip
    return _Tensor(view.astype(storage.dtype.newbyteorder("="), copy=True))


class _StateDictUnpickler(pickle.Unpickler):
    """The unpickler of a state dict's ``data.pkl``: four names, storages from ``storages``."""

    ALLOWED = {
        ("collections", "OrderedDict"): _ordered_dict,
        ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor,
    }

    def __init__(self, data: bytes, storages, order: str):
        super().__init__(io.BytesIO(data))
        self.storages, self.order, self.loaded = storages, order, {}
        self.total = 0  # bytes of the tensors made so far: views of one storage count each time

    def _rebuild_counted(self, *args):
        tensor = _rebuild_tensor(*args)
        self.total += tensor.array.nbytes
        if self.total > MAX_TOTAL_BYTES:
            raise pickle.UnpicklingError(
                f"policy.pth: its tensors take over {MAX_TOTAL_BYTES:,} bytes (256 MiB) in all"
            )
        return tensor

    def find_class(self, module, name):
        if (module, name) == ("torch._utils", "_rebuild_tensor_v2"):
            return self._rebuild_counted
        if (module, name) in self.ALLOWED:
            return self.ALLOWED[module, name]
        if module == "torch" and name in _STORAGE_DTYPES:
            return _Storage(name, _STORAGE_DTYPES[name])
        raise pickle.UnpicklingError(
            f"policy.pth refers to {module}.{name}, which a state dict of float tensors does not "
            "hold (only collections.OrderedDict, torch._utils._rebuild_tensor_v2 and "
            f"torch.{'/'.join(_STORAGE_DTYPES)}); refused without importing it"
        )

    def persistent_load(self, pid):
        ok = (
            isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"
            and isinstance(pid[1], _Storage) and isinstance(pid[2], str) and pid[2].isdigit()
            and isinstance(pid[4], int) and not isinstance(pid[4], bool) and pid[4] >= 0
        )  # fmt: skip
        if not ok:
            raise pickle.UnpicklingError(f"policy.pth: {pid!r} is not a storage reference")
        _, kind, key, _, numel = pid
        dtype = np.dtype(kind.dtype).newbyteorder("<" if self.order == "little" else ">")
        if key in self.loaded:
            array = self.loaded[key]
            if array.dtype != dtype or array.size != numel:
                raise pickle.UnpicklingError(f"policy.pth: storage {key} is read as two types")
            return array
        blob = self.storages(key)
        if blob is None:
            raise pickle.UnpicklingError(f"policy.pth: storage {key} is not in the file")
        if len(blob) != numel * dtype.itemsize:
            raise pickle.UnpicklingError(
                f"policy.pth: storage {key} says {numel} elements of {dtype.itemsize} bytes; "
                f"the file holds {len(blob)} bytes"
            )
        array = np.frombuffer(blob, dtype=dtype)
        self.loaded[key] = array
        return array


def read_state_dict(blob: bytes, where: str = "policy.pth") -> dict[str, np.ndarray]:
    """The float tensors of a torch state dict (``torch.save`` of ``module.state_dict()``, the
    ``policy.pth`` of an SB3 zip) as numpy arrays, read without torch and without a general
    unpickler. ValueError naming ``where`` for anything else: a global other than the four a
    state dict uses, a storage that is missing, sized unlike its reference or over the size
    bounds (``MAX_MEMBER_BYTES`` each, ``MAX_TOTAL_BYTES`` in all), a tensor reaching past its
    storage, an entry that is not a named float tensor."""
    try:
        inner = files.ZipReader(blob, where, limits())
    except (zipfile.BadZipFile, zipfile.LargeZipFile, struct.error):
        raise ValueError(f"{where} is not in torch's zip format") from None
    try:
        with inner:
            names = inner.names()
            pickles = [n for n in names if n.endswith("/data.pkl") and n.count("/") == 1]
            if len(pickles) != 1:
                raise ValueError(f"{where} holds no single <root>/data.pkl (torch's zip format)")
            root = pickles[0][: -len("data.pkl")]
            order = "little"
            if f"{root}byteorder" in inner:
                order = inner.read(f"{root}byteorder").decode("ascii", "replace").strip()
                if order not in ("little", "big"):
                    raise ValueError(f"{where}: byteorder {order!r} is neither little nor big")

            def storages(key: str) -> bytes | None:
                name = f"{root}data/{key}"
                return inner.read(name) if name in inner else None

            unpickler = _StateDictUnpickler(inner.read(pickles[0]), storages, order)
            state = unpickler.load()
    except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, zlib.error, KeyError,
            TypeError, AttributeError, IndexError, OverflowError, RecursionError,
            UnicodeDecodeError, NotImplementedError, MemoryError) as err:  # fmt: skip
        raise ValueError(f"{where}: {type(err).__name__}: {err}") from None
    if not isinstance(state, dict):
        raise ValueError(f"{where} does not hold a state dict")
    out = {}
    for name, value in state.items():
        if not isinstance(name, str) or not isinstance(value, _Tensor):
            raise ValueError(f"{where} entry {name!r} is not a named tensor")
        out[name] = value.array
    return out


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
        raise ValueError(f"{where}: policy_kwargs {other} change the actor in ways ModelPolicy "
                         "does not run")  # fmt: skip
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
    return {"activation": activation, "arch": arch, "extractor": _EXTRACTORS[extractor],
            "extractor_kwargs": extractor_kwargs}  # fmt: skip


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
    from training.features import check_requests, neighbour_set_size, range_change_size, row_size

    slots = options.get("max_neighbors") or options["n_agents"] - 1
    expected = {"frame_size": slots + 1, "history": options.get("history", 0),
                "dim": options.get("dim", 2)}  # fmt: skip
    if options.get("obs_mode", "sorted") != "sorted" or expected["history"] < 1:
        raise ValueError(f"{where}: {name} needs sorted observations with history >= 1")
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
            raise ValueError(f"{where}: NeighbourSet's phi is not two layers over its {width} "
                             "row inputs")  # fmt: skip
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
        size = neighbour_set_size(expected["hidden"], expected["history"], expected["dim"],
                                  expected["ranked"])  # fmt: skip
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
    arrays = [a for layer in actor["body"] + actor["head"] + phi if isinstance(layer, tuple)
              for a in layer if isinstance(a, np.ndarray)]  # fmt: skip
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
            actor = {"kind": "gaussian", "body": body, "head": head, "log_std": log_std,
                     "features": features}  # fmt: skip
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
        actor = {"kind": "squashed", "body": body, "head": head, "log_std": log_std,
                 "features": features}  # fmt: skip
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
