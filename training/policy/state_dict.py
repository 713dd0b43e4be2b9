"""``policy.pth`` read without torch: a reader of torch's zip format written for state dicts.

Its unpickler resolves only the four names a state dict of float tensors uses, each to numpy code
of this module, and refuses every other global before looking it up; the storages' and tensors'
sizes are checked against the file and bounded as the model file's members are
(``training.policy.model_file``). No torch is needed.
"""

from __future__ import annotations

import io
import math
import pickle
import struct
import zipfile
import zlib

import numpy as np

from swarm_env import files
from training.policy.model_file import MAX_MEMBER_BYTES, MAX_TOTAL_BYTES, limits

__all__ = ["read_state_dict"]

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
        storage[offset:],
        shape=size,
        strides=[s * storage.itemsize for s in stride],
        writeable=False,
    )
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
            isinstance(pid, tuple)
            and len(pid) == 5
            and pid[0] == "storage"
            and isinstance(pid[1], _Storage)
            and isinstance(pid[2], str)
            and pid[2].isdigit()
            and isinstance(pid[4], int)
            and not isinstance(pid[4], bool)
            and pid[4] >= 0
        )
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
    except (
        pickle.UnpicklingError,
        zipfile.BadZipFile,
        EOFError,
        zlib.error,
        KeyError,
        TypeError,
        AttributeError,
        IndexError,
        OverflowError,
        RecursionError,
        UnicodeDecodeError,
        NotImplementedError,
        MemoryError,
    ) as err:
        raise ValueError(f"{where}: {type(err).__name__}: {err}") from None
    if not isinstance(state, dict):
        raise ValueError(f"{where} does not hold a state dict")
    out = {}
    for name, value in state.items():
        if not isinstance(name, str) or not isinstance(value, _Tensor):
            raise ValueError(f"{where} entry {name!r} is not a named tensor")
        out[name] = value.array
    return out
