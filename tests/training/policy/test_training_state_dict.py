"""The torch-free reader of ``policy.pth`` (``training.policy.state_dict.read_state_dict``): the
shipped models' weights equal torch's bit for bit, and crafted pickles are refused without running
or importing anything they name."""

from __future__ import annotations

import io
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from baselines.policies import shipped_models
from training.policy.state_dict import read_state_dict

torch = pytest.importorskip("torch")  # the train extra: the reference the reader is checked against

SHIPPED = sorted(shipped_models().items())


# -- a small assembler of torch's format, to craft what torch.save would not write -------------


def _global(module: str, name: str) -> bytes:
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def _str(text: str) -> bytes:
    raw = text.encode()
    return b"X" + struct.pack("<I", len(raw)) + raw


def _int(value: int) -> bytes:
    return b"J" + struct.pack("<i", value)


def _ints(values) -> bytes:
    return b"(" + b"".join(_int(v) for v in values) + b"t"


def _tensor(key="0", numel=4, size=(4,), stride=(1,), offset=0, storage="FloatStorage") -> bytes:
    """``_rebuild_tensor_v2((storage ref), offset, size, stride, False, OrderedDict())``."""
    ref = b"(" + _str("storage") + _global("torch", storage) + _str(key) + _str("cpu")
    ref += _int(numel) + b"tQ"  # TUPLE, BINPERSID
    args = b"(" + ref + _int(offset) + _ints(size) + _ints(stride) + b"\x89"
    args += _global("collections", "OrderedDict") + b")Rt"  # hooks: OrderedDict()
    return _global("torch._utils", "_rebuild_tensor_v2") + args + b"R"


def _state(entries: dict[str, bytes], build: bytes = b"") -> bytes:
    body = b"".join(_str(k) + v for k, v in entries.items())
    return b"\x80\x02" + _global("collections", "OrderedDict") + b")R(" + body + b"u" + build + b"."


def _pth(pickled: bytes, storages: dict[str, bytes], byteorder: str = "little") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("archive/data.pkl", pickled)
        z.writestr("archive/byteorder", byteorder)
        for key, blob in storages.items():
            z.writestr(f"archive/data/{key}", blob)
        z.writestr("archive/version", "3\n")
    return buf.getvalue()


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, blob in members.items():
            z.writestr(name, blob)
    return buf.getvalue()


FOUR = np.arange(4, dtype="<f4").tobytes()


# -- what torch wrote ---------------------------------------------------------------------------


@pytest.mark.parametrize("name,folder", SHIPPED, ids=[n for n, _ in SHIPPED])
def test_every_shipped_model_reads_as_torch_reads_it_bit_for_bit(name, folder):
    blob = zipfile.ZipFile(folder / "model.zip").read("policy.pth")
    ours = read_state_dict(blob)
    theirs = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    assert list(ours) == list(theirs)
    for key, tensor in theirs.items():
        ref = tensor.numpy()
        assert ours[key].dtype == ref.dtype and ours[key].shape == ref.shape, key
        assert ours[key].tobytes() == ref.tobytes(), key


def test_views_offsets_and_float_types_read_as_torch_saves_them():
    base = torch.arange(24, dtype=torch.float64)
    state = {
        "transposed": torch.arange(12.0).reshape(3, 4).t(),  # a stride other than C order
        "offset": base[5:9],  # shares the storage of the next one, at an offset
        "shared": base.reshape(4, 6)[1:, ::2],
        "half": torch.linspace(-1, 1, 5, dtype=torch.float16),
        "empty": torch.zeros(0, 3),
        "scalar": torch.tensor(2.5),
    }
    buf = io.BytesIO()
    torch.save(state, buf)
    ours = read_state_dict(buf.getvalue())
    for key, tensor in state.items():
        assert ours[key].dtype == tensor.numpy().dtype, key
        assert np.array_equal(ours[key], tensor.numpy()), key


def test_the_assembler_writes_what_torch_reads():
    # The crafted files below differ from this one in one place each: torch reads this one too.
    blob = _pth(_state({"w": _tensor(size=(2, 2), stride=(2, 1))}), {"0": FOUR})
    ours = read_state_dict(blob)["w"]
    theirs = torch.load(io.BytesIO(blob), weights_only=True)["w"].numpy()
    assert np.array_equal(ours, theirs) and ours.tolist() == [[0, 1], [2, 3]]
    big = _pth(_state({"w": _tensor()}), {"0": np.arange(4, dtype=">f4").tobytes()}, "big")
    assert read_state_dict(big)["w"].tolist() == [0, 1, 2, 3]


# -- crafted files: refused, nothing run or imported ---------------------------------------------


def test_a_global_of_os_system_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    call = _global("os", "system") + b"(" + _str(f"touch {marker}") + b"tR"
    with pytest.raises(ValueError, match=r"refers to os\.system, which a state dict"):
        read_state_dict(_pth(_state({"w": call}), {}))
    assert not marker.exists()


@pytest.mark.parametrize(
    "module,name",
    [
        ("builtins", "eval"),
        ("torch._utils", "_rebuild_parameter"),
        ("torch", "load"),
        ("numpy", "frombuffer"),
        ("torch", "LongStorage"),
        ("collections", "defaultdict"),
    ],
)
def test_a_reduce_of_anything_unlisted_is_refused(module, name):
    call = _global(module, name) + b"(" + _str("1+1") + b"tR"
    with pytest.raises(ValueError, match=f"refers to {module}.{name}"):
        read_state_dict(_pth(_state({"w": call}), {}))


@pytest.mark.slow
def test_a_refused_module_is_never_imported():
    # `this` prints the Zen of Python when imported: a fresh interpreter shows it stays out.
    code = (
        "import sys, training.policy.state_dict as m\n"
        f"blob = {_pth(_state({'w': _global('this', 's')}), {})!r}\n"
        "try:\n    m.read_state_dict(blob)\nexcept ValueError as e:\n    print('refused', e)\n"
        "print('this' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[-1] == "False" and "refused" in out.stdout
    assert "Beautiful is better" not in out.stdout


@pytest.mark.parametrize(
    "tensor,storages,match",
    [
        (_tensor(numel=10**9), {"0": FOUR}, "says 1000000000 elements of 4 bytes; the file holds"),
        (_tensor(numel=5), {"0": FOUR}, "says 5 elements"),
        (_tensor(offset=1), {"0": FOUR}, "reaches past its storage of 4 elements"),
        (_tensor(offset=4, size=(1,)), {"0": FOUR}, "reaches past its storage"),
        (_tensor(size=(2, 3), stride=(3, 1)), {"0": FOUR}, "reaches past its storage"),
        (_tensor(size=(2**31 - 1, 2**31 - 1), stride=(2**31 - 1, 1)), {"0": FOUR}, "over the"),
        (_tensor(size=(2**24,), stride=(0,)), {"0": FOUR}, "repeats its storage"),
        (_tensor(key="7"), {"0": FOUR}, "storage 7 is not in the file"),
        (_tensor(key="../0"), {"0": FOUR}, "is not a storage reference"),
        (_tensor(size=(4,), stride=(1, 1)), {"0": FOUR}, "shape and stride do not match"),
    ],
)
def test_storages_and_tensors_out_of_bounds_are_refused(tensor, storages, match):
    with pytest.raises(ValueError, match=match):
        read_state_dict(_pth(_state({"w": tensor}), storages))


@pytest.mark.slow
def test_tensors_are_bounded_in_all_not_only_each():
    """Views of one storage count each time: five 64 MiB views of one stored 64 MiB storage
    would be 320 MiB out of a file of a few hundred KB (deflated zeros)."""
    numel = 2**24
    pickled = _state({f"w{i}": _tensor(numel=numel, size=(numel,)) for i in range(5)})
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("archive/data.pkl", pickled)
        z.writestr("archive/byteorder", "little")
        z.writestr("archive/data/0", bytes(4 * numel))
    assert len(buf.getvalue()) < 2**20
    with pytest.raises(ValueError, match="tensors take over 268,435,456 bytes"):
        read_state_dict(buf.getvalue())


def test_other_malformed_files_are_refused():
    one = _pth(_state({"w": _tensor()}), {"0": FOUR})
    assert read_state_dict(one)["w"].tolist() == [0, 1, 2, 3]
    cases = {
        "not in torch's zip format": b"not a zip",
        "no single <root>/data.pkl": _zip({"data.pkl": b"."}),
        "is not a named tensor": _pth(_state({"w": _int(3)}), {}),
        "does not hold a state dict": _pth(b"\x80\x02" + _int(3) + b".", {}),
        "sets the state of a tensor": _pth(_state({"w": _tensor() + b"}b"}), {"0": FOUR}),
        "sets attributes of a dict": _pth(_state({}, b"(" + _str("x") + _int(1) + b"db"), {}),
        "not a storage reference": _pth(_state({"w": _str("0") + b"Q"}), {}),
        "neither little nor big": _pth(_state({}), {}, byteorder="middle"),
    }
    for match, blob in cases.items():
        with pytest.raises(ValueError, match=match):
            read_state_dict(blob)


@pytest.mark.slow
def test_a_model_evaluates_without_torch(tmp_path):
    # The shipped any-n by name, in an interpreter where torch (and SB3) cannot be imported.
    code = (
        "import sys\nsys.modules['torch'] = None\nsys.modules['stable_baselines3'] = None\n"
        "from swarm_env.run.cli import main\n"
        "sys.exit(main(['evaluate', '--policy', 'any-n', '--n-agents', '12', '--topology', "
        f"'sparse', '--runs', '2', '--rounds', '20', '--workers', '1', '--no-progress', '--out', "
        f"{str(tmp_path / 'out')!r}]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "out" / "evaluate.json").is_file()
    assert "any-n" in (tmp_path / "out" / "evaluate.json").read_text()
