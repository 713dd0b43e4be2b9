"""Archives that inflate without end: a model zip, its ``policy.pth``, an npz, each given a
bzip2, LZMA or deflate member whose zip directory says it holds 1,000 bytes. Only stored and
deflate members are read, each inflated a megabyte at a time against what its directory
declares and the archive's budget: every bomb is a one-line refusal, and the commands that read
them (``evaluate``, ``leaderboard --models``, ``train --resume``) stay under 300 MB of memory in
a process of their own."""

import bz2
import io
import lzma
import struct
import subprocess
import sys
import textwrap
import time
import zipfile
import zlib
from pathlib import Path

import pytest

from swarm_env import files
from training.policy import numpy_policy
from training.policy.model_policy import ModelPolicy

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "training" / "models" / "sparse-n10" / "model.zip"
INFLATED = 512 * 2**20  # what a bomb unpacks to: twice the 256 MiB bound of a whole model file
DECLARED = 1000  # what its directory says
PEAK_MB = 300


def _stream(method: str, size: int) -> tuple[bytes, int]:
    """``size`` zero bytes compressed as a zip member of ``method``: (bytes, zip method)."""
    block = bytes(2**20)
    if method == "bzip2":
        coder, kind = bz2.BZ2Compressor(9), zipfile.ZIP_BZIP2
    elif method == "deflate":
        coder, kind = zlib.compressobj(9, zlib.DEFLATED, -15), zipfile.ZIP_DEFLATED
    else:  # zipfile's LZMA member: a 4-byte version and size header, then the raw properties
        filters = [{"id": lzma.FILTER_LZMA1, "preset": 0}]
        coder, kind = lzma.LZMACompressor(lzma.FORMAT_RAW, filters=filters), zipfile.ZIP_LZMA
        props = lzma._encode_filter_properties(filters[0])
        head = struct.pack("<BBH", 9, 4, len(props)) + props
    out = b"".join(coder.compress(block) for _ in range(size // len(block))) + coder.flush()
    return (head + out if method == "lzma" else out), kind


@pytest.fixture(scope="module")
def streams():
    """Each method's bomb once (bzip2 512 MiB in a few hundred bytes; LZMA smaller: it is refused
    by its method alone, and compressing it is slow)."""
    return {
        "bzip2": _stream("bzip2", INFLATED),
        "deflate": _stream("deflate", INFLATED),
        "lzma": _stream("lzma", 32 * 2**20),
    }


def zip_with(members: dict[str, bytes], bomb: str, stream: tuple[bytes, int]) -> bytes:
    """A zip of ``members`` (stored) and ``bomb``, whose compressed bytes are ``stream`` and
    whose local header and directory both say it unpacks to ``DECLARED`` bytes."""
    data, method = stream
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, blob in members.items():
            if name != bomb:
                z.writestr(name, blob)
        info = zipfile.ZipInfo(bomb, date_time=(2026, 1, 1, 0, 0, 0))
        info.compress_type = method
        z.writestr(info, b"")  # a placeholder, patched below
    blob = bytearray(buf.getvalue())
    with zipfile.ZipFile(io.BytesIO(bytes(blob))) as z:
        local = z.getinfo(bomb).header_offset
    # The member's bytes are the last before the directory: put the stream there and patch both
    # headers (compressed size, uncompressed size, crc) and the directory's offset.
    name_len, extra_len = struct.unpack_from("<HH", blob, local + 26)
    start = local + 30 + name_len + extra_len
    with zipfile.ZipFile(io.BytesIO(bytes(blob))) as z:
        directory = z.start_dir
    old_size = directory - start
    blob[start:directory] = data
    shift = len(data) - old_size
    struct.pack_into("<III", blob, local + 14, 0x12345678, len(data), DECLARED)
    position = directory + shift
    while blob[position : position + 4] == b"PK\x01\x02":
        n, m, k = struct.unpack_from("<HHH", blob, position + 28)
        if bytes(blob[position + 46 : position + 46 + n]).decode() == bomb:
            struct.pack_into("<III", blob, position + 16, 0x12345678, len(data), DECLARED)
        position += 46 + n + m + k
    eocd = blob.rfind(b"PK\x05\x06")
    struct.pack_into("<I", blob, eocd + 16, directory + shift)
    return bytes(blob)


def members(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {name: z.read(name) for name in z.namelist()}


def model_bomb(folder: Path, where: str, stream) -> Path:
    """``folder/model.zip``: the shipped sparse-n10 with the bomb at ``where``: ``data`` (the
    options JSON), ``policy.pth`` (the whole state dict) or ``storage`` (one tensor's storage
    inside ``policy.pth``, itself stored in the model zip)."""
    folder.mkdir(parents=True, exist_ok=True)
    contents = members(SHIPPED)
    if where == "storage":
        inner = members(io.BytesIO(contents["policy.pth"]))
        storage = next(n for n in inner if "/data/" in n)
        contents["policy.pth"] = zip_with(inner, storage, stream)
        with zipfile.ZipFile(folder / "model.zip", "w") as z:
            for name, member in contents.items():
                z.writestr(name, member)
        return folder / "model.zip"
    (folder / "model.zip").write_bytes(zip_with(contents, where, stream))
    return folder / "model.zip"


def npz_bomb(folder: Path, stream) -> Path:
    """A numpy export (``policy_numpy.npz`` + ``.json``) whose first array is the bomb."""
    from tests.training.policy.test_training_numpy_policy import _export

    _export(folder)
    npz = folder / numpy_policy.NPZ_NAME
    contents = members(npz)
    npz.write_bytes(zip_with(contents, sorted(contents)[0], stream))
    return folder


@pytest.mark.parametrize("method", ["bzip2", "lzma", "deflate"])
@pytest.mark.parametrize("where", ["data", "policy.pth", "storage"])
def test_a_model_bomb_is_one_line(streams, tmp_path, method, where):
    path = model_bomb(tmp_path / "m", where, streams[method])
    start = time.monotonic()
    with pytest.raises(ValueError) as err:
        ModelPolicy.load(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message
    if method != "deflate":  # refused by its method, before a byte is inflated
        assert {"bzip2": "bzip2", "lzma": "LZMA"}[method] in message
    else:  # inflated to its declared 1,000 bytes, then found broken (its CRC)
        assert "corrupt" in message or "CRC" in message or "Bad" in message
    assert time.monotonic() - start < 10


@pytest.mark.parametrize("method", ["bzip2", "lzma", "deflate"])
def test_an_npz_bomb_is_one_line(streams, tmp_path, method):
    folder = npz_bomb(tmp_path / "export", streams[method])
    with pytest.raises(ValueError) as err:
        numpy_policy.load(folder)
    assert "\n" not in str(err.value) and numpy_policy.NPZ_NAME in str(err.value)


def test_a_member_is_inflated_a_chunk_at_a_time(monkeypatch):
    """What bounds the memory: each read asks zipfile for at most ``CHUNK`` bytes, whatever the
    member's declared size (a deflate stream hands out what it is asked for, no more)."""
    sizes = []
    real = zipfile.ZipExtFile.read

    def spy(self, n=-1):
        sizes.append(n)
        return real(self, n)

    monkeypatch.setattr(zipfile.ZipExtFile, "read", spy)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("big", bytes(5 * files.CHUNK + 3))
    with files.ZipReader(buf.getvalue(), "x.zip") as archive:
        assert len(archive.read("big")) == 5 * files.CHUNK + 3
    assert sizes and all(0 < n <= files.CHUNK for n in sizes)


def test_the_archive_budget_counts_every_member():
    """Members each within their bound whose sum passes the total are refused from the
    directory; a directory that understates them is caught by the bytes counted."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for k in range(3):
            z.writestr(f"m{k}", bytes(3000))
    limits = files.Limits(members=8, member_bytes=4000, total_bytes=8000)
    with pytest.raises(files.UnsafeFile, match="unpack to 9,000 bytes, over the bound of 8,000"):
        files.ZipReader(buf.getvalue(), "x.zip", limits)
    reader = files.ZipReader(buf.getvalue(), "x.zip", files.Limits(8, 4000, 9000))
    reader.budget = 5000  # as if the directory had declared less than the members hold
    reader.read("m0")
    with pytest.raises(files.UnsafeFile, match="unpacks past its bound"):
        reader.read("m1")


def test_a_huge_zip_directory_is_refused_before_it_is_parsed():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k in range(2000):
            z.writestr(f"member-with-a-long-name-{k:06d}" + "x" * 500, b"")
    with pytest.raises(files.UnsafeFile, match="its zip directory is 1,[0-9,]+ bytes, over"):
        files.ZipReader(buf.getvalue(), "x.zip")


# -- the commands, each in a process of its own, its peak memory measured -----------------------

_MEASURED = textwrap.dedent(
    """
    import sys
    from swarm_env.run.cli import main
    try:
        code = main(sys.argv[1:])
    finally:  # VmHWM: this process image's peak (ru_maxrss keeps the parent's across exec)
        with open("/proc/self/status") as status:
            kb = next(int(line.split()[1]) for line in status if line.startswith("VmHWM"))
        print(f"PEAK_MB={kb // 1024}", file=sys.stderr)
    sys.exit(code)
    """
)


def run_measured(*args, cwd) -> tuple[int, str, int, float]:
    """``swarm-env ARGS`` in a fresh interpreter: (rc, stderr without the peak line, peak MB,
    seconds)."""
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", _MEASURED, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    peak = int(lines[-1].removeprefix("PEAK_MB="))
    return proc.returncode, "\n".join(lines[:-1]).strip(), peak, time.monotonic() - start


def _one_line_under_the_peak(code, err, peak, seconds):
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert peak < PEAK_MB, f"{peak} MB: {err}"
    assert seconds < 60


@pytest.mark.slow
@pytest.mark.parametrize("method", ["bzip2", "deflate"])
@pytest.mark.parametrize("where", ["data", "storage"])
def test_evaluate_and_leaderboard_refuse_a_bomb_under_300_mb(streams, tmp_path, method, where):
    models = tmp_path / "models"
    model_bomb(models / "bomb", where, streams[method])
    out = tmp_path / "out"
    result = run_measured(
        "evaluate",
        "--policy",
        str(models / "bomb"),
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(out),
        "--no-progress",
        cwd=tmp_path,
    )
    _one_line_under_the_peak(*result)
    result = run_measured(
        "leaderboard",
        "--models",
        str(models),
        "--n-agents",
        "10",
        "--groups",
        "sparse",
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(out),
        "--no-progress",
        cwd=tmp_path,
    )
    _one_line_under_the_peak(*result)
    assert not out.exists() or not (out / "manifest.json").exists()


@pytest.mark.slow
def test_evaluate_refuses_an_npz_bomb_under_300_mb(streams, tmp_path):
    folder = npz_bomb(tmp_path / "export", streams["bzip2"])
    result = run_measured(
        "evaluate",
        "--policy",
        str(folder),
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(tmp_path / "out"),
        "--no-progress",
        cwd=tmp_path,
    )
    _one_line_under_the_peak(*result)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["bzip2", "deflate"])
def test_resume_refuses_a_planted_bomb_checkpoint_under_300_mb(streams, tmp_path, method):
    """An unsigned checkpoint is refused by its signature; the bomb must not cost memory before
    that refusal (the options are read to name the run's settings)."""
    pytest.importorskip("stable_baselines3")
    yaml = pytest.importorskip("yaml")
    from tests.training.sb3.test_training_resume import tiny
    from training.sb3.train import train

    run = tmp_path / "run"
    train(tiny(total_timesteps=2000), run, progress=False)
    planted = run / "checkpoints" / "step_9999999999.zip"  # the newest: what --resume takes
    planted.parent.mkdir(exist_ok=True)
    planted.write_bytes(zip_with(members(run / "model.zip"), "data", streams[method]))
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny(total_timesteps=2000).to_dict()))
    result = run_measured(
        "train",
        "--config",
        str(config),
        "--resume",
        str(run),
        "--out",
        str(run),
        "--no-progress",
        cwd=tmp_path,
    )
    _one_line_under_the_peak(*result)
